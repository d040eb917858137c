// Quantization grid math: power-of-two steps, exact float grid, Draco-compatible range, and the
// 2^23-step refusal for huge domains or far anchors.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "engine/error.h"
#include "engine/mesh/marching_cubes.h"
#include "engine/quantization.h"

using namespace surfstream;

namespace {
bool is_pow2(double x) {
  int e;
  return std::frexp(x, &e) == 0.5;
}
}  // namespace

TEST_CASE("quantization: step is the largest power of two <= dx/32", "[cache][quantization]") {
  CHECK(kQuantizationCellDivisor == 32.0);
  for (double dx : {0.01, 0.1, 1.0, 0.3, 1.0 / 256, 0.0123456, 7.5}) {
    Lattice lat{{0, 0, 0}, dx};
    Quantization q = make_quantization(lat, {0, 0, 0}, {1, 1, 1});
    INFO("dx = " << dx);
    CHECK(is_pow2(q.step));
    CHECK(double(q.step) <= dx / 32);
    CHECK(double(q.step) * 2 > dx / 32);
    CHECK(quantization_step(dx) == double(q.step));
    // Raw marching-cubes vertices stay >= 1.25 steps apart (a job's clamp), >= 1 step at the
    // engine default; a clamped vertex moves < 0.04 dx.
    CHECK(min_edge_fraction_for(dx) * dx >= 1.2499 * double(q.step));
    CHECK(min_edge_fraction_for(dx) <= 1.25 / 32);
    CHECK(MeshingSettings{}.min_edge_fraction * dx >= double(q.step));
  }
}

TEST_CASE("quantization: origin on the step grid, box covered, bits minimal",
          "[cache][quantization]") {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-50, 50), w(0, 20);
  for (int it = 0; it < 200; ++it) {
    Lattice lat{{u(rng), u(rng), u(rng)}, 0.01 + w(rng) / 100};
    std::array<double, 3> lo{u(rng), u(rng), u(rng)}, hi;
    for (int a = 0; a < 3; ++a) hi[a] = lo[a] + w(rng) * (a + 1) / 3;
    Quantization q = make_quantization(lat, lo, hi);
    const double step = q.step;
    bool needs_all_bits = false;
    for (int a = 0; a < 3; ++a) {
      const double o = q.origin[a];
      CHECK(o <= lo[a]);
      CHECK(o > lo[a] - step);
      CHECK(std::floor(o / step) == o / step);  // exact multiple of step
      CHECK(o + double(q.range) >= hi[a]);
      if (o + step * (std::ldexp(1.0, q.bits - 1) - 1) < hi[a]) needs_all_bits = true;
    }
    CHECK((q.bits == 1 || needs_all_bits));
    CHECK(double(q.range) == step * (std::ldexp(1.0, q.bits) - 1));
    // Draco's dequantizer: delta = range / (2^bits - 1) (float) must be exactly step.
    const float delta = q.range / float((1u << q.bits) - 1);
    CHECK(delta == q.step);
    // Every grid value origin + n·step is exactly a float.
    std::uniform_int_distribution<uint32_t> n(0, (1u << q.bits) - 1);
    for (int k = 0; k < 20; ++k) {
      const uint32_t m = n(rng);
      const float f = float(m) * delta + q.origin[0];
      CHECK(double(f) == double(q.origin[0]) + double(m) * step);
    }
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
