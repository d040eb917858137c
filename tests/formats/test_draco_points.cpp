// Spray point chunks: Draco decodes them to the exact quantized positions (Draco's quantizer
// on the frame's grid, within a step of the input), radius / velocity bit-exact, 64-bit ids
// intact, in order; an empty set is refused.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "engine/error.h"
#include "formats/draco_chunk.h"

using namespace surfstream;

TEST_CASE("draco points: exact quantized positions and attributes", "[draco][spray]") {
  const Quantization q = make_quantization(Lattice{{0.25, -1, 0}, 0.005}, {-1, -2, -1}, {1, 1, 2});
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-0.9f, 0.9f);
  for (bool extras : {false, true}) {
    PointSet p;
    for (int i = 0; i < 500; ++i) {
      p.positions.insert(p.positions.end(), {u(rng), u(rng) - 0.5f, u(rng) + 0.5f});
      p.radius.push_back(0.0025f);
      if (extras) {
        p.velocity.insert(p.velocity.end(), {u(rng) * 7, u(rng), -u(rng) * 1e-3f});
        p.id.push_back(i % 3 == 0 ? -int64_t(i) * 1234567891011LL : int64_t(i) << 40 | 0xffffffffLL);
      }
    }
    const std::vector<uint8_t> drc = encode_draco_points(p, q);
    CHECK(encode_draco_points(p, q) == drc);  // deterministic
    const PointSet d = decode_draco_points(drc);
    REQUIRE(d.size() == p.size());
    // Draco's AttributeQuantizationTransform in float: q = floor((v − origin)·maxq/range + ½),
    // decoded origin + q·(range/maxq); the grid step is exactly range/maxq.
    const float maxq = float((1u << q.bits) - 1), inv = maxq / q.range, delta = q.range / maxq;
    REQUIRE(delta == q.step);
    size_t off_grid = 0, wrong = 0, far = 0;
    for (size_t i = 0; i < 3 * p.size(); ++i) {
      const int a = int(i % 3);
      const int32_t k = int32_t(std::floor((p.positions[i] - q.origin[a]) * inv + 0.5f));
      wrong += d.positions[i] != float(k) * delta + q.origin[a];
      const double g = (double(d.positions[i]) - double(q.origin[a])) / double(q.step);
      // The Δx/80 step is not a power of two: a decoded value is its grid value up to float
      // rounding of q·delta + origin (about one ulp of each).
      const auto ulp = [](float x) { return double(std::nextafter(std::fabs(x), INFINITY)) - std::fabs(x); };
      off_grid += std::fabs(g - std::round(g)) * double(q.step) >
                  2.0 * (ulp(d.positions[i]) + ulp(q.origin[a]));
      far += std::abs(double(d.positions[i]) - double(p.positions[i])) > q.step;
    }
    CHECK(wrong == 0);
    CHECK(off_grid == 0);
    CHECK(far == 0);
    CHECK(d.radius == p.radius);
    CHECK(d.velocity == p.velocity);
    CHECK(d.id == p.id);
    CHECK_THROWS_AS(decode_draco_chunk(drc), Error);  // not a mesh
  }
  CHECK_THROWS_AS(encode_draco_points(PointSet{}, q), Error);
}
