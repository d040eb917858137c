// Adams–Pauly–Keiser–Guibas per-particle distance field. See adams.h.
//
// Per-particle work is in double from the float particle positions, every sum taken over the
// neighbours NeighborGrid returns (ascending index = the global order), so a particle whose
// whole neighbourhood is gathered gets the same value in every brick. The node scatter is
// ZB05's (S = Σk, D = Σk (x_j − x)) plus E = Σk d_j, in float, particle by particle in the
// global order.
#include "engine/fields/adams.h"

#include <algorithm>
#include <bit>
#include <cstdio>
#include <cstring>
#include <cmath>
#include <limits>
#include <queue>

#include <immintrin.h>

#include "engine/error.h"
#include "engine/fields/field_factory.h"
#include "engine/fields/scatter.h"
#include "engine/fields/simd_lanes.h"

namespace surfstream {
namespace {

#define SURFSTREAM_ROWS "engine/fields/adams_rows.inc"
#include "engine/fields/row_kernels.inc"

constexpr double kInf = std::numeric_limits<double>::infinity();

struct PointEval {
  double phi = 0.0;
  double grad[3] = {0, 0, 0};
  bool degenerate = true;  ///< x̄ = x or no support: no usable gradient
};

// φ at q (and ∇φ when want_grad) from n neighbours within R of q (ascending global order):
// at(k, px, py, pz, dj) gives the k-th one's position (double of its float) and value d.
template <class At>
void eval_sum(size_t n, At&& at, double R, double far, double qx, double qy, double qz,
              bool want_grad, PointEval& out) {
  const double invR2 = 1.0 / (R * R);
  double S = 0, U[3] = {0, 0, 0}, E = 0, G[3] = {0, 0, 0}, M[9] = {}, F[3] = {0, 0, 0};
  for (size_t k = 0; k < n; ++k) {
    double px, py, pz, dj;
    at(k, px, py, pz, dj);
    const double u[3] = {px - qx, py - qy, pz - qz};
    const double t = std::max(0.0, 1.0 - (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]) * invR2);
    const double kk = t * t * t;
    S += kk;
    E += kk * dj;
    for (int a = 0; a < 3; ++a) U[a] += kk * u[a];
    if (want_grad) {
      const double gw = 6.0 * t * t * invR2;
      for (int a = 0; a < 3; ++a) {
        G[a] += gw * u[a];
        F[a] += gw * u[a] * dj;
        for (int b = 0; b < 3; ++b) M[3 * a + b] += gw * u[a] * u[b];
      }
    }
  }
  out.degenerate = true;
  out.grad[0] = out.grad[1] = out.grad[2] = 0.0;
  if (!(S > 0.0)) {
    out.phi = far;
    return;
  }
  const double v[3] = {-U[0] / S, -U[1] / S, -U[2] / S};  // x − x̄
  const double len = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  const double dbar = E / S;
  out.phi = len - dbar;
  if (!want_grad || !(len > 0.0)) return;
  const double u[3] = {v[0] / len, v[1] / len, v[2] / len};
  for (int b = 0; b < 3; ++b) {
    double jt = 0.0;  // (Jᵀu)_b = Σ_a J_ab u_a, J_ab = (M_ab − U_a G_b / S) / S
    for (int a = 0; a < 3; ++a) jt += (M[3 * a + b] - U[a] * G[b] / S) / S * u[a];
    const double grad_dbar = (F[b] - dbar * G[b]) / S;
    out.grad[b] = u[b] - jt - grad_dbar;
  }
  out.degenerate = false;
}

// φ at q (and ∇φ when want_grad) from the neighbours nb (within R of q, ascending), with
// per-particle values d.
void eval_neighbors(const float* x, const float* y, const float* z,
                    std::span<const uint32_t> nb, double R, const double* d, double far, double qx, double qy, double qz,
                    bool want_grad, PointEval& out) {
  eval_sum(
      nb.size(),
      [&](size_t k, double& px, double& py, double& pz, double& dj) {
        const uint32_t j = nb[k];
        px = x[j], py = y[j], pz = z[j], dj = d[j];
      },
      R, far, qx, qy, qz, want_grad, out);
}

// φ at q (and ∇φ when want_grad) from the neighbours within R, with per-particle values d.
void eval_point(const NeighborGrid& g, double R, const double* d, double far, double qx,
                double qy, double qz, bool want_grad, std::vector<uint32_t>& nb, PointEval& out) {
  g.query(qx, qy, qz, R, nb);
  eval_neighbors(g.x(), g.y(), g.z(), nb, R, d, far, qx, qy, qz, want_grad, out);
}

bool in_zone(const LatticeParticles& p, size_t i, const DistanceZone& z, double margin) {
  if (z.all) return true;
  const double c[3] = {p.x[i], p.y[i], p.z[i]};
  for (int a = 0; a < 3; ++a)
    if (!(c[a] >= z.lo[a] - margin && c[a] <= z.hi[a] + margin)) return false;
  return true;
}

enum Kind : uint8_t { kOutside, kSource, kTentative, kInterior };

}  // namespace

double DistanceCarry::find(int64_t key) const {
  auto it = std::lower_bound(id.begin(), id.end(), key);
  if (it == id.end() || *it != key) return std::numeric_limits<double>::quiet_NaN();
  return d[size_t(it - id.begin())];
}

namespace {

// A query's result: hits [0, n) of buf (NeighborGrid::gather grows buf to the set's size
// once, so queries write without bounds checks or clearing).
struct Hits {
  std::vector<uint32_t> buf;
  size_t n = 0;
  std::span<const uint32_t> span() const { return {buf.data(), n}; }
  size_t size() const { return n; }
};

// Particle x's kind and first distance for one sweep (methods.md §3, the reference's
// per-particle step) from φ evaluations eval(q, want_grad, out), which return the number of
// neighbours within R of q: a source with its crossing distance (0 outside), an interior or
// medial particle (∞, to be propagated), or a tentative one (an isolated medial particle).
template <class Eval>
void kind_from_phi(Eval&& eval, const double xi[3], double ell, double cap, uint8_t& kind,
                   double& dist) {
  PointEval e0;
  const size_t nb0 = eval(xi[0], xi[1], xi[2], true, e0);
  const double gl = std::sqrt(e0.grad[0] * e0.grad[0] + e0.grad[1] * e0.grad[1] +
                              e0.grad[2] * e0.grad[2]);
  if (e0.degenerate || !(gl >= 1e-4)) {
    // Medial (no usable gradient: a lattice-exact interior site, a sheet's mid-plane, an
    // isolated particle): propagated like the interior; unreached, an isolated particle
    // keeps its old d, any other takes d_cap.
    kind = nb0 > 1 ? kInterior : kTentative;
    dist = kInf;
    return;
  }
  if (e0.phi == 0.0) {
    kind = kSource;
    dist = 0.0;
    return;
  }
  const double sigma = e0.phi < 0.0 ? 1.0 : -1.0;
  const double nrm[3] = {sigma * e0.grad[0] / gl, sigma * e0.grad[1] / gl,
                         sigma * e0.grad[2] / gl};
  PointEval e;
  auto f = [&](double t) {
    eval(xi[0] + t * nrm[0], xi[1] + t * nrm[1], xi[2] + t * nrm[2], false, e);
    return e.phi;
  };
  const bool in0 = e0.phi < 0.0;
  const double f1 = f(0.5 * ell);
  double a = 0.0, b = 0.0, fa = 0.0, fb = 0.0;
  bool found = false;
  if ((f1 < 0.0) != in0) {
    a = 0.0, fa = e0.phi, b = 0.5 * ell, fb = f1, found = true;
  } else {
    const double f2 = f(ell);
    if ((f2 < 0.0) != in0) a = 0.5 * ell, fa = f1, b = ell, fb = f2, found = true;
  }
  if (!found) {  // outside: farther than ℓ outside its surface, d < −ℓ, clamped to 0
    kind = in0 ? kInterior : kSource;
    dist = in0 ? kInf : 0.0;
    return;
  }
  const double m = 0.5 * (a + b), fm = f(m);  // one bisection step
  if ((fm < 0.0) != (fa < 0.0)) b = m, fb = fm;
  else a = m, fa = fm;
  const double t = a + (b - a) * (fa / (fa - fb));
  kind = kSource;
  dist = sigma > 0.0 ? std::min(t, cap) : 0.0;
}

// The k < m with |(x, y, z)_k − q|² < R2 (the grid's test: the same double expression),
// ascending, into sel (room for m); returns their number.
size_t filter_within(const double* x, const double* y, const double* z, size_t m, double qx,
                     double qy, double qz, double R2, uint32_t* sel) {
  size_t n = 0;
  for (size_t k = 0; k < m; ++k) {
    const double dx = x[k] - qx, dy = y[k] - qy, dz = z[k] - qz;
    sel[n] = uint32_t(k);
    n += size_t(dx * dx + dy * dy + dz * dz < R2);
  }
  return n;
}

// The same, four candidates per AVX2 step (m a multiple of 4): lane-wise the same IEEE
// operations, so the same set.
#pragma GCC push_options
#pragma GCC target("avx2")
size_t filter_within_avx2(const double* x, const double* y, const double* z, size_t m,
                          double qx, double qy, double qz, double R2, uint32_t* sel) {
  const __m256d vqx = _mm256_set1_pd(qx), vqy = _mm256_set1_pd(qy), vqz = _mm256_set1_pd(qz);
  const __m256d vr2 = _mm256_set1_pd(R2);
  size_t n = 0;
  for (size_t k = 0; k < m; k += 4) {
    const __m256d dx = _mm256_sub_pd(_mm256_loadu_pd(x + k), vqx);
    const __m256d dy = _mm256_sub_pd(_mm256_loadu_pd(y + k), vqy);
    const __m256d dz = _mm256_sub_pd(_mm256_loadu_pd(z + k), vqz);
    const __m256d d2 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
                                     _mm256_mul_pd(dz, dz));
    const unsigned mask = unsigned(_mm256_movemask_pd(_mm256_cmp_pd(d2, vr2, _CMP_LT_OQ)));
    sel[n] = uint32_t(k);
    n += mask & 1u;
    sel[n] = uint32_t(k + 1);
    n += (mask >> 1) & 1u;
    sel[n] = uint32_t(k + 2);
    n += (mask >> 2) & 1u;
    sel[n] = uint32_t(k + 3);
    n += mask >> 3;
  }
  return n;
}
#pragma GCC pop_options

// One sweep's shared state over a gathered set: a fine NeighborGrid (cells of R/2; a query of
// R scans ≈ (R + R/2)³ instead of 27 cells of R), per-cell flags for the deep-interior test
// (cells whose particles all hold d = d_cap), the test's constants (see apkg07_distances) and
// scratch.
struct SweepContext {
  const AdamsSettings& s;
  const LatticeParticles& p;
  NeighborGrid grid;
  std::vector<uint8_t> capped;  // per cell of grid: every particle holds d_cap (empty: 1)
  double rho = 0.0, deep_margin = 0.0;
  bool deep_ok = false;
  Hits nb;
  std::vector<double> loc;   // one particle's neighbours within ρ: x, y, z, old d (SoA, padded)
  std::vector<uint32_t> sel;  // one filter's picks (indices into the superset or loc)
  std::vector<uint64_t> bits;  // sort_gathered's bitmap (all zero between calls)
  // kinds_of: the block grid over the particles whose kinds are computed, their coordinates,
  // one block's members that need φ, and its superset (SoA x, y, z, old d, padded).
  NeighborGrid blocks;
  std::vector<float> bx, by, bz;
  std::vector<uint32_t> pending;
  std::vector<double> sup;
  SweepContext(const AdamsSettings& settings, const LatticeParticles& particles)
      : s(settings), p(particles) {
    const double R = s.support_radius, ell = s.search_length;
    grid.build(p, R, 2);
    // k(ℓ'/R)·(1 − ℓ'/R) against the sums' rounding, ℓ' = ℓ(1 + 1e-9).
    rho = (R + ell) * (1.0 + 1e-9);
    const double ellp = ell * (1.0 + 1e-9), tk = 1.0 - (ellp / R) * (ellp / R);
    deep_margin = ellp < R ? tk * tk * tk * (1.0 - ellp / R) : 0.0;
    deep_ok = s.d_cap >= R && deep_margin > 0.0;
  }
  /// Sorts nb's hits ascending: through the bitmap `bits` (over the set's indices, cleared
  /// again) when their index span is narrow (a ball's gather spans a few thousand indices
  /// of the global order), else std::sort. The same result either way.
  void sort_gathered() {
    uint32_t* a = nb.buf.data();
    const size_t n = nb.n;
    if (n < 2) return;
    uint32_t lo = a[0], hi = a[0];
    for (size_t k = 1; k < n; ++k) lo = std::min(lo, a[k]), hi = std::max(hi, a[k]);
    const size_t w0 = lo >> 6, w1 = hi >> 6;
    if (w1 - w0 + 1 > 4 * n) {
      std::sort(a, a + n);
      return;
    }
    if (bits.size() < w1 + 1) bits.resize(w1 + 1, 0);
    for (size_t k = 0; k < n; ++k) bits[a[k] >> 6] |= uint64_t(1) << (a[k] & 63);
    size_t o = 0;
    for (size_t w = w0; w <= w1; ++w) {
      uint64_t v = bits[w];
      bits[w] = 0;
      while (v) {
        a[o++] = uint32_t(w * 64 + size_t(std::countr_zero(v)));
        v &= v - 1;
      }
    }
  }
  /// Flags the cells whose particles all hold d_cap in `old` (before a sweep's kinds).
  void prepare(const double* old) {
    if (!deep_ok) return;
    const std::span<const uint32_t> ord = grid.order();
    capped.assign(grid.cells(), 1);
    for (size_t c = 0; c < capped.size(); ++c)
      for (uint32_t t = grid.cell_begin(c); t < grid.cell_begin(c + 1) && capped[c]; ++t)
        capped[c] = old[ord[t]] == s.d_cap;
  }
  /// Whether every cell that can hold points within `radius` (ρ by default) of q is capped;
  /// `count` receives the points those cells hold (a bound on the points within it).
  bool all_capped(const double q[3], size_t& count, double radius = 0.0) const {
    count = 0;
    return grid.visit_cells(q[0], q[1], q[2], radius > 0.0 ? radius : rho,
                            [&](size_t c0, size_t c1) {
      for (size_t c = c0; c < c1; ++c)
        if (!capped[c]) return false;
      count += grid.cell_begin(c1) - grid.cell_begin(c0);
      return true;
    });
  }
};

// The deep-interior bound's rounding margin holds for `nc` points within ρ (see
// apkg07_distances).
bool deep_margin_holds(const SweepContext& c, size_t nc) {
  return c.deep_margin > 64.0 * double(nc) * double(nc) * std::numeric_limits<double>::epsilon();
}

// Whether particle i is deep interior (see apkg07_distances): interior without any φ
// evaluation. `capped_around`: the caller has shown that every particle within ρ of it holds
// d_cap, with the margin (a bound over a block containing it).
bool deep_interior(const SweepContext& c, size_t i, bool capped_around = false) {
  const LatticeParticles& p = c.p;
  const double xi[3] = {p.x[i], p.y[i], p.z[i]};
  size_t nc = 0;
  return c.deep_ok && (capped_around || (c.all_capped(xi, nc) && deep_margin_holds(c, nc))) &&
         c.grid.count_within(xi[0], xi[1], xi[2], c.s.support_radius, 2) > 1;
}

// Particle i's kind and first distance for one sweep (kind_from_phi) from `sup`, the
// coordinates and old values of an ascending superset of its neighbours within ρ (SoA x, y, z,
// d, each of mp entries, padded with +∞ coordinates).
//
// Every point φ is evaluated at lies within ℓ of x_i (|n| = 1 up to rounding), so its
// neighbours within R are among those within ρ = (R + ℓ)(1 + 1e-9) of x_i: they are picked
// from the superset by the grid's own test (the same double expression, so the very set a
// grid query of ρ returns, in ascending order) and held side by side; each evaluation keeps
// those within R of its point by that test again, so it sees the set a query would return, in
// the same ascending order: the same value bit for bit.
void kind_from_superset(SweepContext& c, size_t i, const double* sup, size_t mp,
                        uint8_t& kind, double& dist) {
  using Filter = size_t (*)(const double*, const double*, const double*, size_t, double, double,
                            double, double, uint32_t*);
  static const Filter filter = simd::use_avx2() ? filter_within_avx2 : filter_within;
  const LatticeParticles& p = c.p;
  const double R = c.s.support_radius, far = c.s.far_value;
  const double xi[3] = {p.x[i], p.y[i], p.z[i]};
  const double *sx = sup, *sy = sx + mp, *sz = sy + mp, *sd = sz + mp;
  if (c.sel.size() < mp + 1) c.sel.resize(mp + 1);
  uint32_t* sel = c.sel.data();
  const size_t m = filter(sx, sy, sz, mp, xi[0], xi[1], xi[2], c.rho * c.rho, sel);
  const size_t lp = (m + 3) & ~size_t(3);  // padded to whole AVX2 steps
  if (c.loc.size() < 4 * lp) c.loc.resize(4 * lp);
  double* lx = c.loc.data();
  double *ly = lx + lp, *lz = ly + lp, *ld = lz + lp;
  for (size_t k = 0; k < m; ++k) {
    const uint32_t j = sel[k];
    lx[k] = sx[j], ly[k] = sy[j], lz[k] = sz[j], ld[k] = sd[j];
  }
  for (size_t k = m; k < lp; ++k) lx[k] = ly[k] = lz[k] = kInf, ld[k] = 0.0;  // never within R
  const double R2 = R * R;
  kind_from_phi(
      [&](double qx, double qy, double qz, bool want_grad, PointEval& out) {
        const size_t n = filter(lx, ly, lz, lp, qx, qy, qz, R2, sel);
        eval_sum(
            n,
            [&](size_t t, double& px, double& py, double& pz, double& dj) {
              const size_t k = sel[t];
              px = lx[k], py = ly[k], pz = lz[k], dj = ld[k];
            },
            R, far, qx, qy, qz, want_grad, out);
        return n;
      },
      xi, c.s.search_length, c.s.d_cap, kind, dist);
}

// The kinds and first distances of the particles idx[u] (any order, distinct) for one sweep
// from the values `old`, into kind[u], dist[u]: deep-interior particles without any φ
// evaluation, the others (kind_from_superset) in blocks of neighbours — the cells of a grid
// over them, kBlock·ρ wide — that share one gather of the superset within ρ + h of their box's
// centre (h: the box's half diagonal; every neighbour within ρ of a member lies within it,
// with a margin far above rounding), sorted and copied once. Each value is the same as from
// the member's own gather: blocks only change how the superset is found.
constexpr double kBlock = 1.0;
void kinds_of(SweepContext& c, const double* old, std::span<const uint32_t> idx, uint8_t* kind,
              double* dist, DistanceCounts& cnt) {
  const LatticeParticles& p = c.p;
  const size_t m = idx.size();
  if (m == 0) return;
  c.bx.resize(m), c.by.resize(m), c.bz.resize(m);
  for (size_t u = 0; u < m; ++u) {
    const uint32_t i = idx[u];
    c.bx[u] = p.x[i], c.by[u] = p.y[i], c.bz[u] = p.z[i];
  }
  c.blocks.build(c.bx.data(), c.by.data(), c.bz.data(), m, kBlock * c.rho);
  const std::span<const uint32_t> ord = c.blocks.order();
  // The box of the particles idx[ord[t]], t in [t0, t1), its centre and half diagonal h.
  auto box_of = [&](auto&& member, size_t count, double centre[3], double& h) {
    double lo[3] = {kInf, kInf, kInf}, hi[3] = {-kInf, -kInf, -kInf};
    for (size_t k = 0; k < count; ++k) {
      const uint32_t i = idx[member(k)];
      const double q[3] = {p.x[i], p.y[i], p.z[i]};
      for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], q[a]), hi[a] = std::max(hi[a], q[a]);
    }
    const double e[3] = {hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]};
    h = 0.5 * std::sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
    for (int a = 0; a < 3; ++a) centre[a] = 0.5 * (lo[a] + hi[a]);
  };
  for (size_t b = 0; b < c.blocks.cells(); ++b) {
    c.pending.clear();
    const uint32_t t0 = c.blocks.cell_begin(b), t1 = c.blocks.cell_begin(b + 1);
    if (t0 == t1) continue;
    // Every cell within ρ + h of the block's centre capped (with the margin for the points
    // they hold): every particle within ρ of each member holds d_cap.
    bool block_capped = false;
    if (c.deep_ok) {
      double centre[3], h = 0.0;
      box_of([&](size_t k) { return ord[t0 + k]; }, t1 - t0, centre, h);
      size_t nc = 0;
      block_capped = c.all_capped(centre, nc, (c.rho + h) * (1.0 + 1e-6)) &&
                     deep_margin_holds(c, nc);
    }
    for (uint32_t t = t0; t < t1; ++t) {
      const uint32_t u = ord[t], i = idx[u];
      ++cnt.kinds;
      if (deep_interior(c, i, block_capped)) {
        ++cnt.deep_interior;
        kind[u] = kInterior;
        dist[u] = kInf;
        continue;
      }
      c.pending.push_back(u);
    }
    if (c.pending.empty()) continue;
    double centre[3], h = 0.0;
    box_of([&](size_t k) { return c.pending[k]; }, c.pending.size(), centre, h);
    c.nb.n = c.grid.gather(centre[0], centre[1], centre[2], (c.rho + h) * (1.0 + 1e-6),
                           c.nb.buf);
    c.sort_gathered();
    const size_t n = c.nb.n, mp = (n + 3) & ~size_t(3);
    if (c.sup.size() < 4 * mp) c.sup.resize(4 * mp);
    double* sx = c.sup.data();
    double *sy = sx + mp, *sz = sy + mp, *sd = sz + mp;
    for (size_t k = 0; k < n; ++k) {
      const uint32_t j = c.nb.buf[k];
      sx[k] = p.x[j], sy[k] = p.y[j], sz[k] = p.z[j], sd[k] = old[j];
    }
    for (size_t k = n; k < mp; ++k) sx[k] = sy[k] = sz[k] = kInf, sd[k] = 0.0;  // never within
    for (const uint32_t u : c.pending) kind_from_superset(c, idx[u], c.sup.data(), mp, kind[u], dist[u]);
  }
}

// The interior propagation of one sweep: Dijkstra from the sources (dist < d_cap) through the
// interior and tentative particles, hops within R, up to d_cap (the reference's loop), with
// neighbours(i) the particles within R of particle i (in any order: the minimum does not
// depend on it).
template <class Neighbours>
void dijkstra(const LatticeParticles& p, double cap, const std::vector<uint8_t>& kind,
              std::vector<double>& dist, Neighbours&& neighbours) {
  using Item = std::pair<double, uint32_t>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> heap;
  for (size_t i = 0; i < p.size(); ++i)
    if (kind[i] == kSource && dist[i] < cap) heap.push({dist[i], uint32_t(i)});
  while (!heap.empty()) {
    const auto [di, i] = heap.top();
    heap.pop();
    if (di != dist[i]) continue;  // stale
    for (uint32_t j : neighbours(i)) {
      if (kind[j] != kInterior && kind[j] != kTentative) continue;
      const double dx = double(p.x[j]) - p.x[i], dy = double(p.y[j]) - p.y[i],
                   dz = double(p.z[j]) - p.z[i];
      const double cj = di + std::sqrt(dx * dx + dy * dy + dz * dz);
      if (cj < dist[j]) {
        dist[j] = cj;
        if (cj < cap) heap.push({cj, j});
      }
    }
  }
}

void propagate(SweepContext& c, const std::vector<uint8_t>& kind, std::vector<double>& dist) {
  const LatticeParticles& p = c.p;
  const double R = c.s.support_radius;
  dijkstra(p, c.s.d_cap, kind, dist, [&](uint32_t i) {
    c.nb.n = c.grid.gather(p.x[i], p.y[i], p.z[i], R, c.nb.buf);
    return c.nb.span();
  });
}

// A sweep's new values: d_i from its propagated distance, an unreached tentative particle
// keeping its old value, clamped to [0, d_cap]; outside particles unchanged.
void finish_sweep(const std::vector<uint8_t>& kind, const std::vector<double>& dist,
                  const std::vector<double>& old, double cap, std::vector<double>& d) {
  for (size_t i = 0; i < d.size(); ++i) {
    if (kind[i] == kOutside) continue;
    const double v = kind[i] == kTentative && dist[i] == kInf ? old[i] : dist[i];
    d[i] = std::clamp(v, 0.0, cap);
  }
}

}  // namespace

// The sweeps as in apkg07_distances_reference (the straightforward form, kept for the tests),
// with two changes that leave every value bit-identical:
//  - neighbours from a fine NeighborGrid (cells of R/2): for φ the set within R + ℓ of each
//    particle, picked from one sorted gather shared by a block of neighbouring particles
//    (kinds_of), which each evaluation filters to R: the same sets, the same order; the
//    propagation takes them unsorted (its minimum does not depend on the order);
//  - deep interior: when d_cap ≥ R and every particle within R + ℓ of x_i holds exactly
//    d_cap, φ < 0 at every point q of the search segment: x̄(q) is a weighted mean of points
//    within R of q in which x_i (|x_i − q| ≤ ℓ) weighs at least w = k(ℓ/R)/n (n ≥ the points
//    within R of q), so |q − x̄| ≤ R − w (R − ℓ) < d_cap = d̄, by a margin far above the
//    rounding of the sums (checked per particle). Such a particle with another neighbour
//    within R is interior (or medial: propagated alike) whatever its gradient, and skips its
//    φ evaluations.
void apkg07_distances(const AdamsSettings& s, const LatticeParticles& p,
                      std::span<const double> init, const DistanceZone& zone,
                      std::vector<double>& d, DistanceCounts* counts) {
  const size_t n = p.size();
  const double R = s.support_radius, r = s.particle_radius, cap = s.d_cap;
  const double L = R + s.search_length + cap;
  const int S = s.sweeps;
  d.assign(n, cap);
  if (n == 0) return;
  DistanceCounts local;
  DistanceCounts& cnt = counts ? *counts : local;

  // 1. Initialisation on T_0 = box + R + S·L: the carried value, else r.
  const double m0 = R + S * L;
  for (size_t i = 0; i < n; ++i) {
    if (!in_zone(p, i, zone, m0)) continue;
    const double v = init.empty() || std::isnan(init[i]) ? r : init[i];
    d[i] = std::clamp(v, 0.0, cap);
  }
  if (S == 0) return;

  // 2. Sweeps: sweep k recomputes C_k = box + R + (S − k)·L + d_cap.
  SweepContext ctx(s, p);
  std::vector<double> old, dist(n), mdist;
  std::vector<uint8_t> kind(n), mkind;
  std::vector<uint32_t> members;
  for (int sweep = 1; sweep <= S; ++sweep) {
    old = d;
    ctx.prepare(old.data());
    const double mc = R + (S - sweep) * L + cap;
    members.clear();
    for (size_t i = 0; i < n; ++i) {
      kind[i] = kOutside;
      dist[i] = old[i];
      if (in_zone(p, i, zone, mc)) members.push_back(uint32_t(i));
    }
    mkind.resize(members.size());
    mdist.resize(members.size());
    kinds_of(ctx, old.data(), members, mkind.data(), mdist.data(), cnt);
    for (size_t u = 0; u < members.size(); ++u)
      kind[members[u]] = mkind[u], dist[members[u]] = mdist[u];
    propagate(ctx, kind, dist);
    finish_sweep(kind, dist, old, cap, d);
  }
}

void apkg07_distances_reference(const AdamsSettings& s, const LatticeParticles& p,
                                const NeighborGrid& grid, std::span<const double> init,
                                const DistanceZone& zone, std::vector<double>& d) {
  const size_t n = p.size();
  const double R = s.support_radius, r = s.particle_radius, cap = s.d_cap;
  const double ell = s.search_length;
  const double L = R + ell + cap;
  const int S = s.sweeps;
  const double far = s.far_value;
  d.assign(n, cap);
  std::vector<uint32_t> nb;

  // 1. Initialisation on T_0 = box + R + S·L: the carried value, else r — with d ≡ r the field
  // is exactly ZB05's, so the first sweep measures each particle's distance to the ZB05
  // surface along ∇φ_ZB.
  const double m0 = R + S * L;
  for (size_t i = 0; i < n; ++i) {
    if (!in_zone(p, i, zone, m0)) continue;
    const double v = init.empty() || std::isnan(init[i]) ? r : init[i];
    d[i] = std::clamp(v, 0.0, cap);
  }

  // 2. Sweeps: sweep k recomputes C_k = box + R + (S − k)·L + d_cap.
  std::vector<double> old, dist(n);
  std::vector<uint8_t> kind(n);
  for (int sweep = 1; sweep <= S; ++sweep) {
    old = d;
    const double mc = R + (S - sweep) * L + cap;
    for (size_t i = 0; i < n; ++i) {
      kind[i] = kOutside;
      dist[i] = old[i];
      if (!in_zone(p, i, zone, mc)) continue;
      const double xi[3] = {p.x[i], p.y[i], p.z[i]};
      kind_from_phi(
          [&](double qx, double qy, double qz, bool want_grad, PointEval& out) {
            eval_point(grid, R, old.data(), far, qx, qy, qz, want_grad, nb, out);
            return nb.size();
          },
          xi, ell, cap, kind[i], dist[i]);
    }
    // Interior: Dijkstra from the sources and tentative values, hops within R, up to d_cap.
    dijkstra(p, cap, kind, dist, [&](uint32_t i) -> const std::vector<uint32_t>& {
      grid.neighbors(i, R, nb);
      return nb;
    });
    finish_sweep(kind, dist, old, cap, d);
  }
}

AdamsField::AdamsField(const AdamsSettings& s) : settings_(s) {
  if (!(s.particle_radius > 0.0) || !std::isfinite(s.particle_radius))
    throw Error(Stage::settings, "particle radius must be positive and finite");
  if (!(s.support_radius > 0.0) || !std::isfinite(s.support_radius))
    throw Error(Stage::settings, "kernel support radius must be positive and finite");
  if (!(s.carry_weight >= 0.0 && s.carry_weight < 1.0))
    throw Error(Stage::settings, "apkg07: the carry weight must lie in [0, 1)");
  if (s.sweeps < 0 || s.sweeps > 16)
    throw Error(Stage::settings, "--apkg-sweeps must be between 0 and 16");
  if (!(s.d_cap >= 0.0) || !std::isfinite(s.d_cap))
    throw Error(Stage::settings, "--apkg-d-cap must be positive and finite");
  if (settings_.d_cap <= 0.0) settings_.d_cap = settings_.support_radius;
  if (settings_.d_cap > 64.0 * settings_.particle_radius)
    throw Error(Stage::settings, "--apkg-d-cap above 64 r is absurd");
  if (settings_.far_value <= 0.0) settings_.far_value = settings_.support_radius;
  if (settings_.search_length <= 0.0) settings_.search_length = 2.0 * settings_.particle_radius;
}

double AdamsField::sweep_reach() const {
  const AdamsSettings& s = settings_;
  return s.support_radius + s.search_length + s.d_cap;
}

double AdamsField::particle_reach() const {
  return settings_.support_radius + settings_.sweeps * sweep_reach();
}

std::string AdamsDistances::signature() const {
  const AdamsSettings& s = field_.settings_;
  char buf[256];
  std::snprintf(buf, sizeof buf, "apkg07_distances R=%.17g sweeps=%d cap=%.17g ell=%.17g "
                "carry=%llu", s.support_radius, s.sweeps, s.d_cap, s.search_length,
                (unsigned long long)(field_.carry_ ? field_.carry_generation_ : 0));
  return buf;
}

double AdamsDistances::reach() const { return field_.sweep_reach(); }
bool AdamsDistances::init_pass() const { return field_.settings_.sweeps == 0; }
AdamsDistances::Role AdamsDistances::role(int pass) const {
  const int k = pass - (init_pass() ? 1 : 0);
  return k < 0 ? Role::init : k % 2 == 0 ? Role::kinds : Role::propagation;
}
int AdamsDistances::passes() const {
  return 2 * field_.settings_.sweeps + (init_pass() ? 1 : 0);
}
double AdamsDistances::pass_reach(int pass) const {
  const AdamsSettings& s = field_.settings_;
  switch (role(pass)) {
    case Role::init: return s.particle_radius;
    case Role::kinds: return s.support_radius + s.search_length;
    default: return s.d_cap;
  }
}

double AdamsDistances::distance(const LatticeParticles& p, size_t i) {
  uint32_t w[2];
  std::memcpy(w, p.quantities.data() + 2 * i, sizeof w);
  const uint64_t bits = uint64_t(w[0]) | (uint64_t(w[1]) << 32);
  return std::bit_cast<double>(bits);
}

namespace {
void put_distance(double d, float* out) {
  const uint64_t bits = std::bit_cast<uint64_t>(d);
  const uint32_t w[2] = {uint32_t(bits), uint32_t(bits >> 32)};
  std::memcpy(out, w, sizeof w);
}
}  // namespace

void AdamsDistances::compute(int pass, const Lattice&, const LatticeParticles& p,
                             std::span<const uint32_t> targets, std::span<float> out) const {
  const AdamsSettings& s = field_.settings_;
  const double r0 = std::clamp(s.particle_radius, 0.0, s.d_cap);  // d_i⁰ without a carry
  std::vector<double> d(targets.size());
  // The targets' box (lattice-relative world coordinates).
  DistanceZone zone;
  zone.all = false;
  for (int a = 0; a < 3; ++a) {
    zone.lo[a] = INFINITY;
    zone.hi[a] = -INFINITY;
  }
  for (uint32_t i : targets) {
    const double c[3] = {p.x[i], p.y[i], p.z[i]};
    for (int a = 0; a < 3; ++a) {
      zone.lo[a] = std::min(zone.lo[a], c[a]);
      zone.hi[a] = std::max(zone.hi[a], c[a]);
    }
  }
  auto previous = [&](std::vector<double>& v) {
    if (p.quantity_channels != 2)
      throw Error(Stage::field, "apkg07: a pass without the previous pass's values");
    v.resize(p.size());
    for (size_t i = 0; i < p.size(); ++i) v[i] = distance(p, i);
  };
  const Role ro = role(pass);
  if (ro == Role::init) {
    for (size_t t = 0; t < targets.size(); ++t) d[t] = r0;  // d_i⁰ = r (no sweep)
  } else if (ro == Role::kinds) {
    // The sweep's kinds for the targets alone (each particle's kind computed once, instead
    // of in every bin within d_cap of it), from the previous values (the first sweep without
    // a carry: d ≡ d_i⁰ = r): a source's crossing distance (≥ +0), +∞ for an interior or
    // medial particle, −old for a tentative one (sign bit set; its fallback value).
    std::vector<double> old;
    if (pass == 0) old.assign(p.size(), r0);
    else previous(old);
    SweepContext ctx(s, p);
    ctx.prepare(old.data());
    DistanceCounts cnt;
    std::vector<uint8_t> kind(targets.size(), kOutside);
    kinds_of(ctx, old.data(), targets, kind.data(), d.data(), cnt);
    for (size_t t = 0; t < targets.size(); ++t) {
      const uint8_t k = kind[t];
      d[t] = k == kTentative ? -old[targets[t]] : k == kInterior ? kInf : d[t];
    }
  } else {
    // The sweep's propagation from the kinds of the particles within d_cap of the targets
    // (the only ones a target's propagation passes through). The zone test is written as
    // apkg07_distances writes it for one sweep on the targets' box shrunk by R (margin
    // R + 0·L + d_cap), so exactly the same particles take part as in that computation.
    std::vector<double> kv;
    previous(kv);
    DistanceZone inner = zone;
    for (int a = 0; a < 3; ++a) {
      inner.lo[a] += s.support_radius;
      inner.hi[a] -= s.support_radius;
    }
    const double margin = s.support_radius + 0.0 * field_.sweep_reach() + s.d_cap;
    std::vector<double> dist(p.size());
    std::vector<uint8_t> kind(p.size(), kOutside);
    for (size_t i = 0; i < p.size(); ++i) {
      dist[i] = 0.0;
      if (!in_zone(p, i, inner, margin)) continue;
      const double v = kv[i];
      kind[i] = std::signbit(v) ? kTentative : v == kInf ? kInterior : kSource;
      dist[i] = kind[i] == kSource ? v : kInf;
    }
    SweepContext ctx(s, p);
    propagate(ctx, kind, dist);
    for (size_t t = 0; t < targets.size(); ++t) {
      const uint32_t i = targets[t];
      const double v = kind[i] == kTentative && dist[i] == kInf ? -kv[i] : dist[i];
      d[t] = std::clamp(v, 0.0, s.d_cap);
    }
  }
  if (pass + 1 == passes()) {
    // The temporal carry relaxes towards this frame's cold-start value (see adams.h):
    // d_i = d_cold + α (d_prev − d_cold), clamped to [0, d_cap].
    const DistanceCarry* carry = field_.carry_.get();
    const double aw = s.carry_weight;
    if (carry && !p.id.empty() && aw > 0.0)
      for (size_t t = 0; t < targets.size(); ++t) {
        const double c = carry->find(p.id[targets[t]]);
        if (!std::isnan(c)) d[t] = std::clamp(d[t] + aw * (c - d[t]), 0.0, s.d_cap);
      }
    field_.record(p, targets, d);
  }
  for (size_t t = 0; t < targets.size(); ++t) put_distance(d[t], out.data() + 2 * t);
}

void AdamsField::record(const LatticeParticles& p, std::span<const uint32_t> targets,
                        std::span<const double> d) const {
  std::lock_guard<std::mutex> lock(record_mutex_);
  if (!recording_ || p.id.empty()) return;
  for (size_t t = 0; t < targets.size(); ++t) recorded_.push_back({p.id[targets[t]], d[t]});
}

size_t AdamsField::workspace_bytes(const NodeBox& box) const {
  return size_t(simd::padded_row(box.size(0)) * box.size(1) * box.size(2)) * 5 * sizeof(float);
}

void AdamsField::set_recording(bool on) {
  std::lock_guard<std::mutex> lock(record_mutex_);
  recording_ = on;
  if (!on) recorded_.clear();
}

size_t AdamsField::recorded_bytes() const {
  std::lock_guard<std::mutex> lock(record_mutex_);
  return recorded_.capacity() * sizeof(recorded_[0]);
}

DistanceCarry AdamsField::take_recorded() {
  std::vector<std::pair<int64_t, double>> v;
  {
    std::lock_guard<std::mutex> lock(record_mutex_);
    v.swap(recorded_);
    recording_ = false;
  }
  std::sort(v.begin(), v.end());
  DistanceCarry c;
  for (const auto& [id, d] : v)
    if (c.id.empty() || c.id.back() != id) {
      c.id.push_back(id);
      c.d.push_back(d);
    }
  return c;
}

void AdamsField::evaluate(const Lattice& lattice, const NodeBox& box, const LatticeParticles& p,
                          std::span<float> phi, FieldWorkspace& ws) const {
  if (p.size() > 0 && (p.quantity_channels != 2 || p.quantities.size() != 2 * p.size()))
    throw Error(Stage::field, "apkg07: the gathered particles carry no distances (the "
                              "per-particle pass did not run)");
  scatter(lattice, box, p, [&](size_t i) { return AdamsDistances::distance(p, i); }, phi, ws);
}

void AdamsField::evaluate_with_init(const Lattice& lattice, const NodeBox& box,
                                    const LatticeParticles& p, std::span<const double> init,
                                    std::span<float> phi, FieldWorkspace& ws) const {
  if (!init.empty() && init.size() != p.size())
    throw Error(Stage::settings, "apkg07: one initial distance per particle expected");
  std::vector<double> d;
  if (p.size() > 0) {
    DistanceZone zone;
    zone.all = false;
    for (int a = 0; a < 3; ++a) {
      zone.lo[a] = double(lattice.rel(box.lo[a]));
      zone.hi[a] = double(lattice.rel(box.hi[a]));
    }
    apkg07_distances(settings_, p, init, zone, d);
  }
  scatter(lattice, box, p, [&](size_t i) { return d[i]; }, phi, ws);
}

void AdamsField::scatter(const Lattice& lattice, const NodeBox& box, const LatticeParticles& p,
                         const std::function<double(size_t)>& d, std::span<float> phi,
                         FieldWorkspace& ws) const {
  scatter::NodeAxes nodes;
  scatter::node_axes(lattice, box, nodes);
  const size_t n = nodes.padded_count();
  ws.acc.assign(5 * n, 0.0f);
  float* S = ws.acc.data();
  float* Dx = S + n;
  float* Dy = Dx + n;
  float* Dz = Dy + n;
  float* E = Dz + n;
  const double R = settings_.support_radius;

  std::vector<uint32_t> active;
  scatter::active_particles(lattice, box, p, R, active);
  if (!active.empty()) {
    const float R2 = float(R * R);
    const float invR2 = 1.0f / R2;
    const float Rn = float(R / lattice.dx);
    const float* nx = nodes.x.data();
    static const auto row_kernel = simd::use_avx2() ? k_avx2::adams_row : k_sse::adams_row;
    for (uint32_t q : active) {
      const float px = p.x[q], py = p.y[q], pz = p.z[q];
      const float dq = float(d(q));
      scatter::for_each_sphere_row(
          nodes, px, py, pz, R2, Rn, [&](size_t row, int i0, int i1, float dy, float dz, float a) {
            row_kernel(S + row, Dx + row, Dy + row, Dz + row, E + row, nx, i0, i1, px, dy, dz, a,
                       invR2, dq);
          });
    }
  }
  const float far = float(settings_.far_value);
  for (int64_t row = 0; row < nodes.ny * nodes.nz; ++row)
    for (int64_t i = 0; i < nodes.nx; ++i) {
      const size_t m = size_t(row) * size_t(nodes.sx) + size_t(i);
      const float sm = S[m];
      float v = far;
      if (sm > 0.0f) {
        const float len = std::sqrt(Dx[m] * Dx[m] + Dy[m] * Dy[m] + Dz[m] * Dz[m]);
        v = std::min(len / sm - E[m] / sm, far);
      }
      phi[size_t(row * nodes.nx + i)] = v;
    }
}

uint64_t AdamsField::frame_state_bytes(uint64_t particles, bool has_ids) const {
  // The previous table plus the recording (≤ 16 B per particle, ×2 for the duplicates at
  // brick faces and vector growth) must fit beside the bricks in flight.
  if (!settings_.carry || !has_ids) return 0;
  return (held_ ? held_->bytes() : 0) + particles * 16 * 2;
}

FrameState AdamsField::begin_frame(const FrameStart& start) {
  FrameState st;
  st.stat_key = "apkg07_carry";
  if (!settings_.carry) st.label = "off: --apkg-no-carry";
  else if (!start.has_ids) st.label = "off: no particle ids";
  else if (start.out_of_core) st.label = "off: out of core";
  else st.label = held_ ? "on" : "on: first frame";
  carrying_ = st.label.rfind("on", 0) == 0;
  st.carried = carrying_;
  set_carry(carrying_ ? held_ : nullptr);
  set_recording(carrying_);
  if (!carrying_) held_.reset();
  if (!carrying_ && start.has_ids && settings_.carry)
    st.note = "apkg07 distance carry is off (out of core); d_i start from the Zhu-Bridson "
              "initialisation";
  st.no_mid_frame_resume =
      "of an apkg07 sequence mid-frame: its bricks used distances carried from the previous "
      "frame; remove the partial frame's chunks or rerun (or use --apkg-no-carry from the "
      "start)";
  return st;
}

void AdamsField::end_frame(bool partial) {
  DistanceCarry next = take_recorded();  // skipped bricks recorded nothing
  set_carry(nullptr);
  if (carrying_ && !partial)
    held_ = std::make_shared<const DistanceCarry>(std::move(next));
  else
    held_.reset();
}

std::unique_ptr<FieldMethod> make_apkg07_field(const FieldOptions& o, const FieldScale& s) {
  if (o.iso && *o.iso != 0.0)
    throw Error(Stage::settings, "apkg07 is a distance field: its iso value is 0");
  const double cap = o.apkg_d_cap.value_or(o.kernel_radius);
  if (!(cap > 0.0) || !std::isfinite(cap))
    throw Error(Stage::settings, "--apkg-d-cap must be positive and finite");
  AdamsSettings a;
  a.particle_radius = s.particle_radius;
  a.support_radius = s.support_radius;
  a.sweeps = o.apkg_sweeps;
  a.d_cap = cap * s.particle_radius;
  a.carry = o.apkg_carry;
  auto f = std::make_unique<AdamsField>(a);
  f->set_parameters({{"apkg_sweeps", {int64_t(o.apkg_sweeps)}},
                    {"apkg_d_cap_r", {cap}},
                    {"apkg_carry", {o.apkg_carry}}});
  return f;
}

}  // namespace surfstream
