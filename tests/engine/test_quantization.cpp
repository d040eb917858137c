// Quantization grid math: the step Δx/N on the lattice-aligned grid (lattice planes quantize
// exactly), Draco-compatible range, the clamp ε, and the 2^23-step refusal for huge domains or
// far anchors.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "engine/error.h"
#include "engine/mesh/marching_cubes.h"
#include "engine/quantization.h"

using namespace surfstream;

namespace {
// Draco's quantizer (AttributeQuantizationTransform / Quantizer::QuantizeFloat), in float.
double draco_scaled(const Quantization& q, int axis, float x) {
  const float inverse_delta = float((uint32_t(1) << q.bits) - 1) / q.range;
  return double((x - q.origin[axis]) * inverse_delta);
}
}  // namespace

TEST_CASE("quantization: step is dx/80, the clamp keeps raw vertices apart",
          "[cache][quantization]") {
  CHECK(kQuantizationCellDivisor == 80.0);
  for (double dx : {0.01, 0.1, 1.0, 0.3, 1.0 / 256, 0.0123456, 7.5, 0.0045}) {
    Lattice lat{{0, 0, 0}, dx};
    Quantization q = make_quantization(lat, {0, 0, 0}, {1, 1, 1});
    INFO("dx = " << dx);
    CHECK(q.step == float(dx / 80));
    CHECK(quantization_step(dx) == dx / 80);
    // The job's clamp is the engine default, > 0.75 steps: raw vertices on distinct edges
    // differ by more than half a step where the other lies on a lattice plane.
    CHECK(kMinEdgeFraction == MeshingSettings{}.min_edge_fraction);
    CHECK(kMinEdgeFraction * dx >= 0.75 * double(q.step));
  }
}

TEST_CASE("quantization: origin on the lattice's step grid, planes exact, box covered",
          "[cache][quantization]") {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-50, 50), w(0, 20);
  for (int it = 0; it < 200; ++it) {
    Lattice lat{{u(rng), u(rng), u(rng)}, 0.01 + w(rng) / 100};
    std::array<double, 3> lo{u(rng), u(rng), u(rng)}, hi;
    for (int a = 0; a < 3; ++a) hi[a] = lo[a] + w(rng) * (a + 1) / 3;
    Quantization q = make_quantization(lat, lo, hi);
    const double step = lat.dx / kQuantizationCellDivisor;
    bool needs_all_bits = false;
    for (int a = 0; a < 3; ++a) {
      const double o = q.origin[a];
      CHECK(o <= lo[a]);
      // float origin: within float resolution (one float ulp, |o| < 64 here) of the anchor's
      // step grid.
      const double res = 4e-6;
      CHECK(o > lo[a] - step - res);
      const double m = (o - lat.anchor[a]) / step;
      CHECK(std::fabs(m - std::round(m)) * step <= res);
      CHECK(o + double(q.range) >= hi[a]);
      if (o + step * (std::ldexp(1.0, q.bits - 1) - 2) < hi[a]) needs_all_bits = true;
      // Every lattice plane inside the box quantizes (Draco's float arithmetic) to an integer
      // up to float resolution (the plane's float coordinate, the float origin and Draco's
      // float product each round): far from half a step, so it lands exactly on its grid value.
      for (int64_t i = int64_t(std::ceil((lo[a] - lat.anchor[a]) / lat.dx));
           lat.world(a, i) <= hi[a]; i += 7) {
        const double s = draco_scaled(q, a, float(lat.world(a, i)));
        CHECK(std::fabs(s - std::round(s)) < 0.25);
      }
    }
    CHECK((q.bits == 1 || needs_all_bits));
    CHECK(std::fabs(double(q.range) - step * (std::ldexp(1.0, q.bits) - 1)) <=
          1e-6 * double(q.range));
    CHECK(contains(q, lo, hi));
  }
}

TEST_CASE("quantization: refuses domains that need 2^23 float steps", "[cache][quantization]") {
  // Huge domain: 2000 units at step 2^-15.
  Lattice lat{{0, 0, 0}, 0.001};
  try {
    make_quantization(lat, {-1000, -1000, -1000}, {1000, 1000, 1000});
    FAIL("expected an error");
  } catch (const Error& e) {
    CHECK(e.stage() == Stage::lattice);
    const std::string m = e.what();
    CHECK(m.find("--clip-box") != std::string::npos);
    CHECK(m.find("--anchor") != std::string::npos);
    CHECK(m.find('\n') == std::string::npos);
  }
  // Small domain, but far from the world origin.
  Lattice far{{1e5, 1e5, 1e5}, 0.01};
  CHECK_THROWS_AS(make_quantization(far, {1e5, 1e5, 1e5}, {1e5 + 1, 1e5 + 1, 1e5 + 1}), Error);
  // The same box near the origin is fine.
  CHECK_NOTHROW(make_quantization(lat, {0, 0, 0}, {1, 1, 1}));
  // Invalid inputs.
  CHECK_THROWS_AS(make_quantization(Lattice{{0, 0, 0}, 0.0}, {0, 0, 0}, {1, 1, 1}), Error);
  CHECK_THROWS_AS(make_quantization(lat, {1, 0, 0}, {0, 1, 1}), Error);
}

TEST_CASE("quantization: same and contains", "[cache][quantization]") {
  Lattice lat{{0, 0, 0}, 0.1};
  Quantization a = make_quantization(lat, {0, 0, 0}, {1, 1, 1});
  Quantization b = make_quantization(lat, {0, 0, 0}, {1, 1, 1});
  Quantization c = make_quantization(lat, {-1, 0, 0}, {1, 1, 1});
  CHECK(same(a, b));
  CHECK_FALSE(same(a, c));
  CHECK(contains(a, {0, 0, 0}, {1, 1, 1}));
  CHECK_FALSE(contains(a, {-0.5, 0, 0}, {1, 1, 1}));
  CHECK_FALSE(contains(a, {0, 0, 0}, {1, 1, 1e6}));
  // -0 and +0 lower bounds give the same grid.
  CHECK(same(make_quantization(lat, {-0.0, 0, 0}, {1, 1, 1}), a));
}
