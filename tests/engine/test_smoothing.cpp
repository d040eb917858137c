// Node-grid stages: separable grid smoothing and FF01 PDE reinitialisation (methods.md §4).
// Direct grid tests (stencil locality, analytic convergence figures) and bricked == monolithic
// through the brick pipeline for every stage option.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <functional>
#include <random>

#include "engine/node_stages/grid_smoothing.h"
#include "engine/node_stages/pde_reinit.h"
#include "engine_helpers.h"

using namespace surfstream;
using namespace surfstream::testing;

namespace {

using Mode = GridSmoothingSettings::Mode;
using Sign = PdeReinitSettings::Sign;

struct Grid {
  Lattice lat;
  NodeBox box;
  std::vector<float> phi;
  size_t at(int64_t i, int64_t j, int64_t k) const {
    return size_t(((k - box.lo[2]) * box.size(1) + (j - box.lo[1])) * box.size(0) +
                  (i - box.lo[0]));
  }
  float& operator()(int64_t i, int64_t j, int64_t k) { return phi[at(i, j, k)]; }
  float operator()(int64_t i, int64_t j, int64_t k) const { return phi[at(i, j, k)]; }
};

Grid make_grid(double dx, Index3 lo, Index3 hi,
               const std::function<double(double, double, double)>& f) {
  Grid g;
  g.lat.dx = dx;
  g.box.lo = lo;
  g.box.hi = hi;
  g.phi.resize(size_t(g.box.count()));
  for (int64_t k = lo[2]; k <= hi[2]; ++k)
    for (int64_t j = lo[1]; j <= hi[1]; ++j)
      for (int64_t i = lo[0]; i <= hi[0]; ++i) g(i, j, k) = float(f(i * dx, j * dx, k * dx));
  return g;
}

// A rough field: a sphere distance plus hash noise (so every node differs).
double rough(double x, double y, double z) {
  double n = std::sin(12.9898 * x + 78.233 * y + 37.719 * z) * 43758.5453;
  n -= std::floor(n);
  return std::sqrt(x * x + y * y + z * z) - 0.6 + 0.05 * (n - 0.5);
}

// Applies `st` to a big box and to a sub-box of it; every node of the sub-box at least
// st.halo() nodes inside its faces must come out bit-identical (the brick contract).
// `outside` is only a number here: −5 makes every stage see the faces (upwinding and the
// keep-lower rule would hide a large positive value), so a too-small halo shows.
void check_locality(const NodeStage& st, float outside = -5.0f) {
  const double dx = 0.05;
  Grid big = make_grid(dx, {-16, -16, -16}, {16, 16, 16}, rough);
  Grid sub = make_grid(dx, {-9, -5, -12}, {7, 11, 3}, rough);
  st.apply(big.lat, big.box, big.phi, 0.0f, outside);
  st.apply(sub.lat, sub.box, sub.phi, 0.0f, outside);
  const int h = st.halo();
  size_t compared = 0, differ = 0;
  for (int64_t k = sub.box.lo[2] + h; k <= sub.box.hi[2] - h; ++k)
    for (int64_t j = sub.box.lo[1] + h; j <= sub.box.hi[1] - h; ++j)
      for (int64_t i = sub.box.lo[0] + h; i <= sub.box.hi[0] - h; ++i) {
        ++compared;
        differ += big(i, j, k) != sub(i, j, k);
      }
  INFO(st.name() << " halo " << h);
  CHECK(compared > 0);
  CHECK(differ == 0);
  // And the halo is not larger than needed: one node less must break it somewhere.
  size_t edge_differ = 0;
  for (int64_t k = sub.box.lo[2] + h - 1; k <= sub.box.hi[2] - h + 1; ++k)
    for (int64_t j = sub.box.lo[1] + h - 1; j <= sub.box.hi[1] - h + 1; ++j)
      for (int64_t i = sub.box.lo[0] + h - 1; i <= sub.box.hi[0] - h + 1; ++i)
        edge_differ += big(i, j, k) != sub(i, j, k);
  if (outside < 0) CHECK(edge_differ > 0);
}

}  // namespace

TEST_CASE("grid smoothing: stencil locality, halo = passes", "[smoothing]") {
  for (Mode m : {Mode::box, Mode::gaussian, Mode::min})
    for (int n : {1, 2, 3}) check_locality(GridSmoothing({n, m}));
  check_locality(GridSmoothing({2, Mode::box}), 0.8f);
}

TEST_CASE("grid smoothing: linear fields are kept, min mode never raises", "[smoothing]") {
  const double dx = 0.1;
  auto lin = [](double x, double y, double z) { return 0.3 * x - 0.7 * y + 0.2 * z + 0.1; };
  for (Mode m : {Mode::box, Mode::gaussian}) {
    Grid g = make_grid(dx, {-10, -10, -10}, {10, 10, 10}, lin);
    GridSmoothing({3, m}).apply(g.lat, g.box, g.phi, 0.0f, 5.0f);
    double err = 0;
    for (int64_t k = -7; k <= 7; ++k)
      for (int64_t j = -7; j <= 7; ++j)
        for (int64_t i = -7; i <= 7; ++i)
          err = std::max(err, std::abs(g(i, j, k) - lin(i * dx, j * dx, k * dx)));
    CHECK(err < 1e-5);
  }
  Grid g0 = make_grid(dx, {-10, -10, -10}, {10, 10, 10}, rough);
  Grid g = g0;
  GridSmoothing({2, Mode::min}).apply(g.lat, g.box, g.phi, 0.0f, 5.0f);
  size_t lowered = 0;
  for (size_t m = 0; m < g.phi.size(); ++m) {
    REQUIRE(g.phi[m] <= g0.phi[m]);
    lowered += g.phi[m] < g0.phi[m];
  }
  CHECK(lowered > g.phi.size() / 4);
}

TEST_CASE("pde reinit: stencil locality, halo = iterations", "[smoothing]") {
  for (Sign s : {Sign::classic, Sign::peng})
    for (bool fix : {true, false})
      for (int n : {1, 2, 3}) check_locality(PdeReinit({n, s, fix}));
  check_locality(PdeReinit({3, Sign::peng, true}), 0.8f);
}

namespace {

struct ReinitFigures {
  double grad_err = 0;      // ‖|∇φ| − 1‖∞ in the band (central differences)
  double value_err = 0;     // max |φ − exact| in the band, in Δx
  double shift = 0;         // max distance of the edge zero crossings from the exact surface, Δx
  double shift_phi0 = 0;    // same for φ₀'s own linear crossings (the baseline)
  size_t band_nodes = 0;
};

// Runs the stage on φ₀ = f0 and measures against the exact signed distance `exact` in the band
// |exact| < band·Δx, skipping nodes with |x| < min_r.
ReinitFigures measure(const PdeReinit& st, double dx, int64_t n,
                      const std::function<double(double, double, double)>& f0,
                      const std::function<double(double, double, double)>& exact, double band,
                      double min_r, int64_t margin) {
  Grid g0 = make_grid(dx, {-n, -n, -n}, {n, n, n}, f0);
  Grid g = g0;
  st.apply(g.lat, g.box, g.phi, 0.0f, float(f0(n * dx, n * dx, n * dx)));
  ReinitFigures r;
  const int64_t lim = n - margin;  // stay clear of the box faces (halo)
  for (int64_t k = -lim; k <= lim; ++k)
    for (int64_t j = -lim; j <= lim; ++j)
      for (int64_t i = -lim; i <= lim; ++i) {
        const double x = i * dx, y = j * dx, z = k * dx;
        const double e = exact(x, y, z);
        if (std::abs(e) >= band * dx || std::sqrt(x * x + y * y + z * z) < min_r) continue;
        r.band_nodes++;
        double gx = (g(i + 1, j, k) - g(i - 1, j, k)) / (2 * dx);
        double gy = (g(i, j + 1, k) - g(i, j - 1, k)) / (2 * dx);
        double gz = (g(i, j, k + 1) - g(i, j, k - 1)) / (2 * dx);
        r.grad_err = std::max(r.grad_err, std::abs(std::sqrt(gx * gx + gy * gy + gz * gz) - 1));
        r.value_err = std::max(r.value_err, std::abs(g(i, j, k) - e) / dx);
        // Zero crossings on the +x, +y, +z edges from this node.
        const int64_t d[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
        for (auto& o : d) {
          const double a = g(i, j, k), b = g(i + o[0], j + o[1], k + o[2]);
          const double a0 = g0(i, j, k), b0 = g0(i + o[0], j + o[1], k + o[2]);
          if ((a < 0) == (b < 0)) continue;
          // The zero point marching cubes would place, and its distance from the exact
          // surface (the normal shift; along tangential edges t itself is ill-conditioned).
          const double t = a / (a - b);
          r.shift = std::max(r.shift, std::abs(exact(x + t * o[0] * dx, y + t * o[1] * dx,
                                                     z + t * o[2] * dx)) / dx);
          if ((a0 < 0) != (b0 < 0)) {
            const double t0 = a0 / (a0 - b0);
            r.shift_phi0 = std::max(r.shift_phi0, std::abs(exact(x + t0 * o[0] * dx,
                                                                 y + t0 * o[1] * dx,
                                                                 z + t0 * o[2] * dx)) / dx);
          }
        }
      }
  return r;
}

}  // namespace

TEST_CASE("pde reinit: plane 2(x - 0.5) converges to x - 0.5, zero fixed", "[smoothing]") {
  const double dx = 1.0 / 32;
  // The plane sits 0.3 cells off a node: φ₀ = 2(x − 0.5) with x measured from the plane.
  auto f0 = [&](double x, double, double) { return 2 * (x - 0.3 * dx); };
  auto ex = [&](double x, double, double) { return x - 0.3 * dx; };
  for (Sign s : {Sign::classic, Sign::peng}) {
    for (int iters : {10, 20, 30}) {
      ReinitFigures r = measure(PdeReinit({iters, s, true}), dx, iters + 8, f0, ex, 3.0, 0.0,
                                iters + 1);
      std::printf("[smoothing] FF01 plane, %s, %d it: band 3dx max|phi-d| %.1e dx, "
                  "max||grad|-1| %.1e, zero shift %.1e dx\n",
                  s == Sign::peng ? "peng" : "classic", iters, r.value_err, r.grad_err, r.shift);
      CHECK(r.band_nodes > 100);
      CHECK(r.shift < 1e-5);  // the zero crossing stays put from the first iteration on
      if (iters == 30) {
        CHECK(r.value_err < 1e-3);
        CHECK(r.grad_err < 1e-3);
      }
    }
  }
}

TEST_CASE("pde reinit: sphere |x|^2 - R0^2 converges to |x| - R0", "[smoothing]") {
  // |∇φ₀| = 2R₀ on the sphere. First-order Godunov has an O(Δx/R₀) steady-state error in
  // |∇φ| on a curved front, so ‖|∇φ| − 1‖∞ < 0.05 needs R₀ ≳ 15Δx: measured 0.066 at R₀ = 10Δx,
  // 0.034 at R₀ = 20Δx. The subcell fix keeps the zero set within ~0.6Δx²/R₀.
  const double dx = 0.1, band = 3.0;
  const double c[3] = {0.023, -0.041, 0.017};  // off-lattice centre
  for (double R0 : {2.0, 1.0}) {
    auto f0 = [&](double x, double y, double z) {
      x -= c[0]; y -= c[1]; z -= c[2];
      return x * x + y * y + z * z - R0 * R0;
    };
    auto ex = [&](double x, double y, double z) {
      x -= c[0]; y -= c[1]; z -= c[2];
      return std::sqrt(x * x + y * y + z * z) - R0;
    };
    const int64_t reach = int64_t(std::ceil(R0 / dx)) + int64_t(band) + 2;
    for (Sign s : {Sign::classic, Sign::peng}) {
      // Iterations needed for the targets of methods.md §4.
      int needed = -1;
      ReinitFigures at;
      for (int it = 4; it <= 30 && R0 == 2.0; it += 2) {
        ReinitFigures r = measure(PdeReinit({it, s, true}), dx, reach + it + 1, f0, ex, band,
                                  0.5 * R0, it + 1);
        if (r.grad_err < 0.05 && r.shift < 0.1 && r.value_err < 0.1 * band) {
          needed = it;
          at = r;
          break;
        }
      }
      const int n = 30;
      ReinitFigures r = measure(PdeReinit({n, s, true}), dx, reach + n + 1, f0, ex, band,
                                0.5 * R0, n + 1);
      ReinitFigures plain = measure(PdeReinit({n, s, false}), dx, reach + n + 1, f0, ex, band,
                                    0.5 * R0, n + 1);
      std::printf("[smoothing] FF01 sphere R0=%.0fdx, %s: targets met after %d it "
                  "(max||grad|-1| %.3f, shift %.4f dx); %d it: max||grad|-1| %.4f, shift %.4f dx "
                  "(phi0 crossings %.4f dx), max|phi-d| %.3f dx; plain Godunov %d it: shift "
                  "%.3f dx\n", R0 / dx, s == Sign::peng ? "peng" : "classic", needed,
                  at.grad_err, at.shift, n, r.grad_err, r.shift, r.shift_phi0, r.value_err, n,
                  plain.shift);
      CHECK(r.shift < 0.1);
      CHECK(plain.shift > 5 * r.shift);
      if (R0 == 2.0) {
        CHECK(needed > 0);
        CHECK(needed <= 20);
        CHECK(r.grad_err < 0.05);
      } else {
        CHECK(r.grad_err < 0.08);
      }
    }
  }
}

TEST_CASE("pde reinit: a colour-like field iso - c becomes a signed distance", "[smoothing]") {
  // c = logistic step across the sphere of radius R0 (width w); φ = 0.5 − c is not a distance
  // (|∇φ| = 1/(4w) on the surface, → 0 a few w away); reinitialisation makes |∇φ| ≈ 1 in the
  // band and the subcell fix keeps the zero set. For the sharp w = Δx profile the first-order
  // subcell estimate D = ψ₀/|∇ψ₀| leaves ~0.08 in |∇φ| next to the surface.
  const double dx = 0.1, R0 = 2.0;
  for (double w : {0.2, 0.1}) {
    auto f0 = [&](double x, double y, double z) {
      const double d = std::sqrt(x * x + y * y + z * z) - R0;
      return 0.5 - 1.0 / (1.0 + std::exp(d / w));
    };
    auto ex = [&](double x, double y, double z) { return std::sqrt(x * x + y * y + z * z) - R0; };
    for (int n : {5, 10, 20, 30}) {
      ReinitFigures r = measure(PdeReinit({n, Sign::peng, true}), dx, 25 + n + 1, f0, ex, 3.0,
                                0.5 * R0, n + 1);
      std::printf("[smoothing] FF01 colour-like field w=%.0fdx (|grad phi0| %.2f on surface), peng,"
                  " %d it: max||grad|-1| %.3f, zero shift %.4f dx, max|phi-d| %.3f dx\n", w / dx,
                  0.25 / w, n, r.grad_err, r.shift, r.value_err);
      if (n == 30) {
        CHECK(r.grad_err < (w > 0.15 ? 0.05 : 0.1));
        CHECK(r.shift < 0.1);
      }
    }
  }
}

// ---- bricked == monolithic through the pipeline ------------------------------------------

namespace {

World noisy_scene(double r, double dx) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  World w = from_scene_lattice(2 * r, 0.45, {0.11, 0.02, -0.05});
  for (auto& p : w.p)
    for (double& c : p) c += 0.3 * r * u(rng);
  for (int i = 0; i < 20; ++i) w.p.push_back({0.7 + 0.02 * i, 0.3 * u(rng), 0.3 * u(rng)});
  for (int b : {8, 16, 17})
    for (int s = -3; s <= 3; ++s) w.p.push_back({b * s * dx, 0.55, b * dx});
  return w;
}

void check_bricked(const World& w, double r, double dx, double R,
                   const std::vector<const NodeStage*>& st, std::initializer_list<int> bricks,
                   NormalMode normals = NormalMode::none) {
  const std::array<double, 3> anchor{0.3711, -1.25, 5.1};
  KeyedMesh mono = reconstruct_keyed(w, r, dx, R, 4096, anchor, 1, false, st, normals);
  REQUIRE(mono.bricks_with_triangles == 1);
  REQUIRE(mono.triangles.size() > 5000);
  MeshReport rep = analyze_mesh(mono.positions, mono.indices);
  CHECK(rep.closed_manifold);
  for (int b : bricks) {
    INFO("brick " << b);
    KeyedMesh br = reconstruct_keyed(w, r, dx, R, b, anchor, 2, false, st, normals);
    CHECK(br.bricks_with_triangles > 1);
    CHECK(br == mono);
  }
}

}  // namespace

TEST_CASE("grid smoothing: bricked equals monolithic", "[smoothing][bricks]") {
  const double r = 0.05, dx = 0.5 * r, R = 4 * r;
  World w = noisy_scene(r, dx);
  KeyedMesh plain = reconstruct_keyed(w, r, dx, R, 4096, {0.3711, -1.25, 5.1}, 1);
  for (Mode m : {Mode::box, Mode::gaussian, Mode::min})
    for (int n : {1, 3}) {
      GridSmoothing gs({n, m});
      INFO(gs.name() << " passes " << n);
      check_bricked(w, r, dx, R, {&gs}, {8, 16, 17});
      CHECK(!(reconstruct_keyed(w, r, dx, R, 4096, {0.3711, -1.25, 5.1}, 1, false, {&gs}) ==
              plain));
    }
  GridSmoothing big({8, Mode::gaussian});
  check_bricked(w, r, dx, R, {&big}, {64});
}

TEST_CASE("pde reinit: bricked equals monolithic", "[smoothing][bricks]") {
  const double r = 0.05, dx = 0.5 * r, R = 4 * r;
  World w = noisy_scene(r, dx);
  for (Sign s : {Sign::classic, Sign::peng})
    for (bool fix : {true, false}) {
      PdeReinit pr({3, s, fix});
      INFO((s == Sign::peng ? "peng" : "classic") << " subcell " << fix);
      check_bricked(w, r, dx, R, {&pr}, {8, 16, 17});
    }
  PdeReinit pr2({2, Sign::peng, true});
  check_bricked(w, r, dx, R, {&pr2}, {8});
  PdeReinit big({12, Sign::peng, true});
  check_bricked(w, r, dx, R, {&big}, {64});
}

TEST_CASE("grid smoothing then pde reinit: bricked equals monolithic", "[smoothing][bricks]") {
  const double r = 0.05, dx = 0.5 * r, R = 4 * r;
  World w = noisy_scene(r, dx);
  // A sampled set of pairs (every mode and sign once, not the full product).
  GridSmoothing g1({2, Mode::gaussian}), g2({1, Mode::min}), g3({1, Mode::box});
  PdeReinit p1({2, Sign::peng, true}), p2({3, Sign::classic, true}), p3({1, Sign::peng, false});
  check_bricked(w, r, dx, R, {&g1, &p1}, {8, 16, 17});
  check_bricked(w, r, dx, R, {&g2, &p2}, {8, 17});
  check_bricked(w, r, dx, R, {&g3, &p3}, {16});
  check_bricked(w, r, dx, R, {&p1, &g1}, {17});
  GridSmoothing gb({4, Mode::gaussian});
  PdeReinit pb({8, Sign::peng, true});
  check_bricked(w, r, dx, R, {&gb, &pb}, {64});
}
