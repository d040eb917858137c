// SPH colour field (methods.md §10): the isolated particle (peak c = 1, sphere of radius q*·h_c),
// the lattice interior (c ≈ 1), a closed lattice ball, and bricked == monolithic.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "engine/fields/sph_color.h"
#include "engine/kernels/sph_kernel.h"
#include "test_fields_harness.h"

using namespace surfstream;
using namespace surfstream::testing;

namespace {
// q* with P(q*) = iso (P decreasing on [0, 1]).
double shape_root(double iso) {
  double lo = 0, hi = 1;
  for (int i = 0; i < 100; ++i) {
    const double m = 0.5 * (lo + hi);
    (cubic_spline_shape(m) > iso ? lo : hi) = m;
  }
  return 0.5 * (lo + hi);
}
}  // namespace

TEST_CASE("sph: an isolated particle peaks at c = 1 and gives a sphere of radius q* h_c",
          "[fields][sph]") {
  const double r = 1.0, dx = r / 8, h = 4 * r;
  auto field = make_field(field_options("sph", r));
  CHECK(field->iso() == 0.0f);
  CHECK(field->outside_value() == 0.6f);
  // Densities come from the per-particle pass: the halo is the kernel support alone.
  CHECK(field->halo().particle_reach == h);
  REQUIRE(field->particle_quantity() != nullptr);
  CHECK(field->particle_quantity()->reach() == h);
  World w;
  w.p.push_back({0, 0, 0});
  NodeBox box{{-2, -2, -2}, {2, 2, 2}};
  std::vector<float> phi = evaluate_box(*field, w, dx, box);
  CHECK(phi[size_t((2 * 5 + 2) * 5 + 2)] == 0.6f - 1.0f);  // ρ̂ = P(0) = 1, c = 1 at the centre

  // With a rest density (2r)³ instead of the actual ρ_j the peak would be 1/π < iso: vanished.
  CHECK(std::pow(2 * r, 3) * cubic_spline_norm(h) == Approx(1.0 / M_PI));

  w.p[0] = {0.3 * dx, -0.17 * dx, 0.41 * dx};
  const double radius = shape_root(0.6) * h;
  CHECK(radius == Approx(1.2444).epsilon(1e-3));
  KeyedMesh m = reconstruct_field(w, *field, dx, 16);
  REQUIRE(m.vertex.size() > 1000);
  double max_err = 0;
  for (auto& [k, q] : m.vertex) {
    const double d = std::sqrt(std::pow(q[0] - w.p[0][0], 2) + std::pow(q[1] - w.p[0][1], 2) +
                               std::pow(q[2] - w.p[0][2], 2));
    max_err = std::max(max_err, std::abs(d - radius));
  }
  INFO("max radial error / dx = " << max_err / dx);
  CHECK(max_err < 0.05 * dx);
  MeshReport rep = analyze_mesh(m.positions, m.indices);
  CHECK(rep.closed_manifold);
  CHECK(rep.euler == 2);
}

TEST_CASE("sph: the lattice interior has c = 1 within 2%", "[fields][sph]") {
  const double r = 0.5, dp = 2 * r, dx = 0.5 * r;
  World w;
  for (int k = -6; k <= 6; ++k)
    for (int j = -6; j <= 6; ++j)
      for (int i = -6; i <= 6; ++i) w.p.push_back({i * dp, j * dp, k * dp});
  auto field = make_field(field_options("sph", r));
  NodeBox box{{-4, -4, -4}, {4, 4, 4}};
  std::vector<float> phi = evaluate_box(*field, w, dx, box);
  double lo = 9, hi = -9;
  for (float v : phi) {
    lo = std::min(lo, 0.6 - v);
    hi = std::max(hi, 0.6 - v);
  }
  INFO("c in [" << lo << ", " << hi << "]");
  CHECK(lo > 0.98);
  CHECK(hi < 1.02);
}

TEST_CASE("sph: a lattice ball is a closed 2-manifold", "[fields][sph]") {
  const double r = 0.5, dx = 0.5 * r;
  World ball = from_scene_lattice(2 * r, 6.0, {0, 0, 0});
  auto field = make_field(field_options("sph", r));
  KeyedMesh m = reconstruct_field(ball, *field, dx, 16);
  MeshReport rep = analyze_mesh(m.positions, m.indices);
  CHECK(rep.closed_manifold);
  CHECK(rep.euler == 2);
  CHECK(rep.components == 1);
  CHECK(m.bricks_with_triangles > 8);
  // The iso surface of a lattice ball lies about half a spacing outside the outer centres.
  CHECK(rep.volume > 4.0 / 3.0 * M_PI * std::pow(6.0, 3));
}

TEST_CASE("sph: bricked output equals monolithic output bit for bit", "[fields][sph][bricks]") {
  check_bricked_equals_monolithic("sph", 9);
}
