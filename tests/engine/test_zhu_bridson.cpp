// Zhu–Bridson field + marching cubes through the brick pipeline: analytic sphere accuracy,
// closed 2-manifolds with the right Euler characteristic, and bricked == monolithic.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "engine_helpers.h"

using namespace surfstream;
using namespace surfstream::testing;

TEST_CASE("zb05: a single particle gives a sphere of radius r within 0.05 dx", "[zb05]") {
  const double r = 1.0, dx = r / 8, R = 4 * r;
  World w;
  w.p.push_back({0.3 * dx, -0.17 * dx, 0.41 * dx});
  KeyedMesh m = reconstruct_keyed(w, r, dx, R, 16);
  REQUIRE(m.vertex.size() > 1000);
  double max_err = 0;
  for (auto& [k, p] : m.vertex) {
    double d = std::sqrt(std::pow(p[0] - w.p[0][0], 2) + std::pow(p[1] - w.p[0][1], 2) +
                         std::pow(p[2] - w.p[0][2], 2));
    max_err = std::max(max_err, std::abs(d - r));
  }
  INFO("max radial error / dx = " << max_err / dx);
  CHECK(max_err < 0.05 * dx);
  MeshReport rep = analyze_mesh(m.positions, m.indices);
  CHECK(rep.closed_manifold);
  CHECK(rep.euler == 2);
  CHECK(rep.components == 1);
  CHECK(rep.volume == Approx(4.0 / 3.0 * M_PI).epsilon(0.01));
}

TEST_CASE("zb05: lattice ball and torus are closed 2-manifolds with chi 2 and 0", "[zb05]") {
  const double r = 0.5, spacing = 2 * r, dx = 0.5 * r, R = 4 * r;
  World ball = from_scene_lattice(spacing, 6.0, {0, 0, 0});
  KeyedMesh mb = reconstruct_keyed(ball, r, dx, R, 16);
  MeshReport rb = analyze_mesh(mb.positions, mb.indices);
  CHECK(rb.closed_manifold);
  CHECK(rb.euler == 2);
  CHECK(rb.volume > 0);
  CHECK(mb.bricks_with_triangles > 8);

  World torus;
  const double a = 7.0, b = 2.6;
  for (int k = -12; k <= 12; ++k)
    for (int j = -4; j <= 4; ++j)
      for (int i = -12; i <= 12; ++i) {
        double x = i * spacing, y = j * spacing, z = k * spacing;
        double q = std::sqrt(x * x + z * z) - a;
        if (q * q + y * y <= b * b) torus.p.push_back({x, y, z});
      }
  KeyedMesh mt = reconstruct_keyed(torus, r, dx, R, 16);
  MeshReport rt = analyze_mesh(mt.positions, mt.indices);
  CHECK(rt.closed_manifold);
  CHECK(rt.euler == 0);
  CHECK(rt.components == 1);
  CHECK(rt.volume > 0);
}

TEST_CASE("zb05: two particles farther than 2R apart give two spheres", "[zb05]") {
  const double r = 1.0, dx = 0.5, R = 4.0;
  World w;
  w.p.push_back({0, 0, 0});
  w.p.push_back({8.5, 0.2, 0});
  KeyedMesh m = reconstruct_keyed(w, r, dx, R, 8);
  MeshReport rep = analyze_mesh(m.positions, m.indices);
  CHECK(rep.closed_manifold);
  CHECK(rep.components == 2);
  CHECK(rep.euler == 4);
}

TEST_CASE("zb05: bricked output equals monolithic output bit for bit", "[zb05][bricks]") {
  const double r = 0.05, dx = 0.5 * r, R = 4 * r;
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  World w = from_scene_lattice(2 * r, 0.45, {0.11, 0.02, -0.05});
  for (auto& p : w.p)
    for (double& c : p) c += 0.2 * r * u(rng);
  // Droplets, and particles exactly on brick faces of every tested brick size.
  for (int i = 0; i < 20; ++i) w.p.push_back({0.7 + 0.02 * i, 0.3 * u(rng), 0.3 * u(rng)});
  for (int b : {8, 16, 17})
    for (int s = -3; s <= 3; ++s) w.p.push_back({b * s * dx, 0.55, b * dx});

  for (auto anchor : {std::array<double, 3>{0, 0, 0}, std::array<double, 3>{0.3711, -1.25, 5.1}}) {
    KeyedMesh mono = reconstruct_keyed(w, r, dx, R, 4096, anchor, 1);
    REQUIRE(mono.bricks_with_triangles == 1);
    REQUIRE(mono.triangles.size() > 10000);
    MeshReport rep = analyze_mesh(mono.positions, mono.indices);
    CHECK(rep.closed_manifold);
    for (int b : {8, 16, 17}) {
      INFO("brick " << b);
      KeyedMesh br = reconstruct_keyed(w, r, dx, R, b, anchor, 2);
      CHECK(br.bricks_with_triangles > 1);
      CHECK(br == mono);
    }
    // Shuffled input order, one thread.
    World sh = w;
    std::shuffle(sh.p.begin(), sh.p.end(), rng);
    CHECK(reconstruct_keyed(sh, r, dx, R, 16, anchor, 1) == mono);
  }
}
