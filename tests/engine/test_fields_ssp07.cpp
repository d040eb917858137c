// SSP07 (Solenthaler et al. 2007, methods.md §2): the analytic Jacobian, the isolated-particle
// sphere, the lattice-interior eigenvalue, the gap regression against ZB05, and bricked ==
// monolithic through the pipeline; the row-major evaluation equals the scatter bit for bit.
#include <catch2/catch.hpp>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <random>

#include "engine/fields/solenthaler.h"
#include "engine/particle_bins.h"
#include "test_fields_harness.h"

using namespace surfstream;
using namespace surfstream::testing;

namespace {

std::vector<std::array<double, 3>> lattice_block(int n, double spacing) {
  std::vector<std::array<double, 3>> p;
  for (int k = -n; k <= n; ++k)
    for (int j = -n; j <= n; ++j)
      for (int i = -n; i <= n; ++i) p.push_back({i * spacing, j * spacing, k * spacing});
  return p;
}

// Two slabs (extent ±n in x, y; `layers` thick in z) whose facing layers are `gap` apart.
World gap_scene(double spacing, double gap, int n, int layers) {
  World w;
  for (int s = 0; s < 2; ++s)
    for (int l = 0; l < layers; ++l)
      for (int j = -n; j <= n; ++j)
        for (int i = -n; i <= n; ++i) {
          const double z = s == 0 ? -0.5 * gap - l * spacing : 0.5 * gap + l * spacing;
          w.p.push_back({i * spacing, j * spacing, z});
        }
  return w;
}

}  // namespace

TEST_CASE("ssp07: analytic J matches central differences of the mean", "[fields][ssp07]") {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double R = 2.0;
  std::vector<std::array<double, 3>> p;
  for (int i = 0; i < 40; ++i) p.push_back({1.5 * u(rng), 1.5 * u(rng), 1.5 * u(rng)});
  const double h = 1e-5;
  for (int t = 0; t < 20; ++t) {
    const std::array<double, 3> x{0.8 * u(rng), 0.8 * u(rng), 0.8 * u(rng)};
    const SspPointValue v = ssp07_reference(x, p, R);
    REQUIRE(v.S > 0);
    double err = 0, scale = 0;
    for (int b = 0; b < 3; ++b) {
      std::array<double, 3> xp = x, xm = x;
      xp[b] += h;
      xm[b] -= h;
      const SspPointValue vp = ssp07_reference(xp, p, R), vm = ssp07_reference(xm, p, R);
      for (int a = 0; a < 3; ++a) {
        const double cd = (vp.xbar[a] - vm.xbar[a]) / (2 * h);
        err = std::max(err, std::abs(cd - v.J[3 * a + b]));
        scale = std::max(scale, std::abs(v.J[3 * a + b]));
      }
    }
    INFO("point " << t << " max |J| " << scale);
    CHECK(err / scale < 1e-6);
  }
}

TEST_CASE("ssp07: an isolated particle has J = 0, f = 1 and gives the exact sphere",
          "[fields][ssp07]") {
  const double r = 1.0, dx = r / 8;
  const std::array<double, 3> c{0.3 * dx, -0.17 * dx, 0.41 * dx};
  const SspPointValue v = ssp07_reference({0.5, 0.2, -0.3}, {c}, 4 * r);
  for (double j : v.J) CHECK(std::abs(j) < 1e-12);
  CHECK(ssp07_factor(ssp07_ev_max(v.J), 0.4, 3.5) == 1.0);

  auto field = make_field(field_options("ssp07", r));
  World w;
  w.p.push_back(c);
  // Node values equal |x − x_j| − r (float sums: a few ulps of R).
  NodeBox box{{-12, -12, -12}, {12, 12, 12}};
  std::vector<float> phi = evaluate_box(*field, w, dx, box);
  double max_dev = 0;
  for (int64_t k = 0; k < box.size(2); ++k)
    for (int64_t j = 0; j < box.size(1); ++j)
      for (int64_t i = 0; i < box.size(0); ++i) {
        const double x = (box.lo[0] + i) * dx, y = (box.lo[1] + j) * dx, z = (box.lo[2] + k) * dx;
        const double d = std::sqrt((x - c[0]) * (x - c[0]) + (y - c[1]) * (y - c[1]) +
                                   (z - c[2]) * (z - c[2]));
        if (d >= 4 * r * 0.99) continue;
        max_dev = std::max(max_dev, std::abs(phi[size_t((k * box.size(1) + j) * box.size(0) + i)] -
                                             (d - r)));
      }
  CHECK(max_dev < 1e-5);

  KeyedMesh m = reconstruct_field(w, *field, dx, 16);
  double max_err = 0;
  for (auto& [k, q] : m.vertex) {
    const double d = std::sqrt(std::pow(q[0] - c[0], 2) + std::pow(q[1] - c[1], 2) +
                               std::pow(q[2] - c[2], 2));
    max_err = std::max(max_err, std::abs(d - r));
  }
  CHECK(max_err < 0.05 * dx);
  MeshReport rep = analyze_mesh(m.positions, m.indices);
  CHECK(rep.closed_manifold);
  CHECK(rep.euler == 2);
}

TEST_CASE("ssp07: lattice interior EVmax is about 1.05 at R = 2 spacings", "[fields][ssp07]") {
  const double dp = 1.0, R = 2 * dp, r = 0.5 * dp;
  const auto p = lattice_block(5, dp);
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int t = 0; t < 20; ++t) {
    const std::array<double, 3> x{u(rng) * dp, u(rng) * dp, u(rng) * dp};
    const SspPointValue v = ssp07_reference(x, p, R);
    const double ev = ssp07_ev_max(v.J);
    INFO("x = " << x[0] << " " << x[1] << " " << x[2] << " EVmax " << ev);
    CHECK(std::abs(ev - 1.05) < 0.1);
    CHECK(ssp07_factor(ev, 0.4, 3.5) > 0.98);
  }
  // The float field agrees with the double reference on interior nodes.
  World w;
  w.p = p;
  const double dx = 0.25 * dp;
  auto field = make_field(field_options("ssp07", r, R / r));
  NodeBox box{{-2, -2, -2}, {6, 6, 6}};
  std::vector<float> phi = evaluate_box(*field, w, dx, box);
  double max_dev = 0;
  for (int64_t k = 0; k < box.size(2); ++k)
    for (int64_t j = 0; j < box.size(1); ++j)
      for (int64_t i = 0; i < box.size(0); ++i) {
        const std::array<double, 3> x{(box.lo[0] + i) * dx, (box.lo[1] + j) * dx,
                                      (box.lo[2] + k) * dx};
        const SspPointValue v = ssp07_reference(x, p, R);
        const double len = std::sqrt(std::pow(v.xbar[0] - x[0], 2) +
                                     std::pow(v.xbar[1] - x[1], 2) + std::pow(v.xbar[2] - x[2], 2));
        const double ref = len - r * ssp07_factor(ssp07_ev_max(v.J), 0.4, 3.5);
        max_dev =
            std::max(max_dev, std::abs(phi[size_t((k * box.size(1) + j) * box.size(0) + i)] - ref));
      }
  CHECK(max_dev < 1e-4 * dp);
}

TEST_CASE("ssp07: a 3-spacing gap between slabs stays open (ZB05 bridges it)",
          "[fields][ssp07]") {
  const double dp = 1.0, r = 0.5 * dp, dx = 0.25 * dp, K = 4.0;  // R = 2 dp
  World w = gap_scene(dp, 3 * dp, 6, 3);
  // The webbing of methods.md §1 at mid-gap, and its removal.
  {
    std::vector<std::array<double, 3>> p = w.p;
    const SspPointValue v = ssp07_reference({0.25, -0.1, 0.0}, p, K * r);
    const double len = std::sqrt(std::pow(v.xbar[0] - 0.25, 2) + std::pow(v.xbar[1] + 0.1, 2) +
                                 std::pow(v.xbar[2], 2));
    INFO("EVmax at mid-gap " << ssp07_ev_max(v.J));
    CHECK(len - r < 0);                                       // ZB05: inside (a bridge)
    CHECK(ssp07_factor(ssp07_ev_max(v.J), 0.4, 3.5) == 0.0);  // SSP07: f = 0, outside
  }
  auto ssp = make_field(field_options("ssp07", r, K));
  {
    // The float field (polynomial eigenvalue) agrees with the double reference where f varies.
    const double fine = 0.0371 * dp;  // fine nodes resolve the steep EVmax rise in the gap
    NodeBox box{{-10, -3, -64}, {10, 3, 64}};
    std::vector<float> phi = evaluate_box(*ssp, w, fine, box);
    double max_dev = 0;
    int partial = 0;
    for (int64_t k = 0; k < box.size(2); ++k)
      for (int64_t j = 0; j < box.size(1); ++j)
        for (int64_t i = 0; i < box.size(0); ++i) {
          const std::array<double, 3> x{(box.lo[0] + i) * fine, (box.lo[1] + j) * fine,
                                        (box.lo[2] + k) * fine};
          const SspPointValue v = ssp07_reference(x, w.p, K * r);
          if (v.S < 0.05) continue;  // the support rim: float sums are noisy there
          const double f = ssp07_factor(ssp07_ev_max(v.J), 0.4, 3.5);
          partial += f > 0.0 && f < 0.9;
          const double len = std::sqrt(std::pow(v.xbar[0] - x[0], 2) +
                                       std::pow(v.xbar[1] - x[1], 2) +
                                       std::pow(v.xbar[2] - x[2], 2));
          max_dev = std::max(max_dev,
                             std::abs(phi[size_t((k * box.size(1) + j) * box.size(0) + i)] -
                                      (len - r * f)));
        }
    INFO("nodes with 0 < f < 0.9: " << partial);
    CHECK(partial > 100);
    CHECK(max_dev < 1e-4 * dp);
  }
  auto zb = make_field(field_options("zb05", r, K));
  KeyedMesh mz = reconstruct_field(w, *zb, dx, 16);
  MeshReport rz = analyze_mesh(mz.positions, mz.indices);
  KeyedMesh ms = reconstruct_field(w, *ssp, dx, 16);
  MeshReport rs = analyze_mesh(ms.positions, ms.indices);
  INFO("zb05 components " << rz.components << ", ssp07 components " << rs.components);
  CHECK(rz.components != 2);
  CHECK(rs.components == 2);
  CHECK(rs.closed_manifold);
  CHECK(rs.euler == 4);
}

TEST_CASE("ssp07: bricked output equals monolithic output bit for bit", "[fields][ssp07][bricks]") {
  check_bricked_equals_monolithic("ssp07", 7);
}

TEST_CASE("ssp07: the row-major evaluation equals the particle-major scatter bit for bit",
          "[fields][ssp07]") {
  // A jittered ball straddling the lattice origin (negative and positive cells), in the global
  // order; boxes inside it, across its surface, thin and off to one side.
  const double r = 0.01;
  Lattice lat;
  lat.dx = 0.5 * r;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> jit(-0.3, 0.3);
  LatticeParticles p;
  for (int k = -9; k <= 9; ++k)
    for (int j = -9; j <= 9; ++j)
      for (int i = -9; i <= 9; ++i) {
        if (i * i + j * j + k * k > 81) continue;
        p.x.push_back(float(2 * r * (i + jit(rng)) + 0.013));
        p.y.push_back(float(2 * r * (j + jit(rng)) - 0.007));
        p.z.push_back(float(2 * r * (k + jit(rng)) + 0.002));
      }
  sort_global_order(lat, p);
  SolenthalerSettings s;
  s.particle_radius = r;
  s.support_radius = 4 * r;
  SolenthalerSettings ref = s;
  ref.row_major = false;
  const SolenthalerField rows(s), scatter(ref);
  const NodeBox boxes[] = {{{-20, -20, -20}, {20, 20, 20}},  // interior and surface
                           {{10, -45, -3}, {45, 2, 30}},     // across the surface
                           {{-50, -50, 0}, {50, 50, 0}},     // one plane
                           {{60, 60, 60}, {70, 66, 71}},     // no particle reaches it
                           {{-5, 3, -40}, {-5, 3, 40}}};     // one column
  size_t crossings = 0;
  for (const NodeBox& box : boxes) {
    std::vector<float> a(size_t(box.count())), b(size_t(box.count()), -1.0f);
    FieldWorkspace wa, wb;
    rows.evaluate(lat, box, p, a, wa);
    scatter.evaluate(lat, box, p, b, wb);
    for (size_t i = 0; i < a.size(); ++i) {
      REQUIRE(std::bit_cast<uint32_t>(a[i]) == std::bit_cast<uint32_t>(b[i]));
      crossings += i > 0 && (a[i] < 0) != (a[i - 1] < 0);
    }
  }
  CHECK(crossings > 100);  // the boxes cut the surface
  // Particles not in the global order: the row-major path falls back to the scatter (whose
  // sums then follow the given order), so the values still equal the scatter's.
  LatticeParticles shuffled = p;
  std::reverse(shuffled.x.begin(), shuffled.x.end());
  std::reverse(shuffled.y.begin(), shuffled.y.end());
  std::reverse(shuffled.z.begin(), shuffled.z.end());
  const NodeBox& box = boxes[0];
  std::vector<float> a(size_t(box.count())), b(size_t(box.count()));
  FieldWorkspace wa, wb;
  rows.evaluate(lat, box, shuffled, a, wa);
  scatter.evaluate(lat, box, shuffled, b, wb);
  CHECK(std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}
