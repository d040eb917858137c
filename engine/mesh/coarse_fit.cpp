// The coarse stage of the two-level mesh smoother. See coarse_fit.h.
// This work is based on:
//   G. Guennebaud, M. Gross, "Algebraic point set surfaces", SIGGRAPH 2007 (the sphere fit).
#include "engine/mesh/coarse_fit.h"

#include <algorithm>
#include <cmath>

#include "engine/particle_bins.h"

namespace surfstream {
namespace {

constexpr int kLevels = 3;
/// A fit at radius ρ reads the blocks of the largest level whose side is at most ρ/4.
constexpr double kBlocksPerRadius = 4.0;
/// Fewer contributing blocks than this: no fit (the cell keeps its position).
constexpr int kMinBlocks = 6;


int level_for(double rho, int cell) {
  int l = 0;
  while (l + 1 < kLevels && rho / double(cell << (l + 1)) >= kBlocksPerRadius) ++l;
  return l;
}

}  // namespace

int coarse_fixed_bits(int cell) {
  // Largest |moment| of one cell: area ≤ 4·(√3/2)·C³, |x| ≤ √3·C.
  const double c = double(std::max(cell, 1));
  const double area = 4.0 * 0.8660254037844386 * c * c * c;
  const double bound = area * std::max(1.0, 3.0 * c * c);
  int bits = 0;
  while (bits < 24 && bound * std::ldexp(1.0, bits + 1) < 2147483647.0) ++bits;
  return bits;
}

void coarse_cell_sums(const Lattice& lattice, const BrickMesh& mesh, int cell,
                      std::vector<CoarseCell>& out) {
  out.clear();
  if (cell <= 0 || mesh.triangles.empty()) return;
  std::unordered_map<uint64_t, size_t> at;
  const double inv = 1.0 / lattice.dx;
  const double scale = std::ldexp(1.0, coarse_fixed_bits(cell));
  // Per cell in int64 (a triangle's rounding, then exact sums), stored as int32 (in range).
  std::vector<std::array<int64_t, 9>> sum;
  auto fix = [&](double v) { return std::llround(v * scale); };
  for (size_t t = 0; t < mesh.triangles.size(); t += 3) {
    double p[3][3];
    for (int k = 0; k < 3; ++k)
      for (int a = 0; a < 3; ++a)
        p[k][a] = (double(mesh.positions[3 * size_t(mesh.triangles[t + k]) + a]) -
                   lattice.anchor[a]) * inv;
    double c[3], e1[3], e2[3];
    for (int a = 0; a < 3; ++a) {
      c[a] = (p[0][a] + p[1][a] + p[2][a]) / 3.0;
      e1[a] = p[1][a] - p[0][a];
      e2[a] = p[2][a] - p[0][a];
    }
    const double A[3] = {0.5 * (e1[1] * e2[2] - e1[2] * e2[1]),
                         0.5 * (e1[2] * e2[0] - e1[0] * e2[2]),
                         0.5 * (e1[0] * e2[1] - e1[1] * e2[0])};
    const double area = std::sqrt(A[0] * A[0] + A[1] * A[1] + A[2] * A[2]);
    if (!(area > 0.0)) continue;
    Index3 k;
    double x[3];
    for (int a = 0; a < 3; ++a) {
      k[a] = int64_t(std::floor(c[a] / cell));
      x[a] = c[a] - double(k[a] * cell);
    }
    const uint64_t key = pack_index3(k);
    auto [it, fresh] = at.try_emplace(key, out.size());
    if (fresh) {
      out.push_back({key, {}});
      sum.push_back({0, 0, 0, 0, 0, 0, 0, 0, 0});
    }
    int64_t* m = sum[it->second].data();
    m[0] += fix(area);
    for (int a = 0; a < 3; ++a) {
      m[1 + a] += fix(area * x[a]);
      m[4 + a] += fix(A[a]);
    }
    m[7] += fix(x[0] * A[0] + x[1] * A[1] + x[2] * A[2]);
    m[8] += fix(area * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]));
  }
  for (size_t i = 0; i < out.size(); ++i)
    for (int q = 0; q < 9; ++q) out[i].m[q] = int32_t(sum[i][size_t(q)]);
  std::sort(out.begin(), out.end(),
            [](const CoarseCell& a, const CoarseCell& b) { return a.key < b.key; });
}

int64_t coarse_fit_reach_cells(const CoarseFitSettings& s) {
  if (!s.on()) return 0;
  const int64_t block = int64_t(s.cell) << (kLevels - 1);
  // The blend's cells lie within 2 C of a vertex, the weight's within 3 C.
  const int64_t near = (s.misfit_hi > 0.0 ? 3 : 2) * int64_t(s.cell);
  return near + int64_t(std::ceil(s.rho_max)) + block + 1;
}

void CoarseFit::Level::reset(const Index3& l, const Index3& h) {
  lo = l;
  for (int a = 0; a < 3; ++a) size[a] = std::max<int64_t>(0, h[a] - l[a] + 1);
  index.assign(size_t(size[0] * size[1] * size[2]), -1);
  at.clear();
  blocks.clear();
}

int32_t* CoarseFit::Level::slot(const Index3& k) {
  int64_t r[3];
  for (int a = 0; a < 3; ++a) {
    r[a] = k[a] - lo[a];
    if (r[a] < 0 || r[a] >= size[a]) return nullptr;
  }
  return &index[size_t((r[2] * size[1] + r[1]) * size[0] + r[0])];
}

void CoarseFit::add(std::span<const CoarseCell> cells, const Index3& lo, const Index3& hi) {
  box_lo_ = lo;
  box_hi_ = hi;
  pending_.push_back(cells);
}

void CoarseFit::build() {
  built_ = true;
  // Level 0: the cells within the box, a dense index over the bounding box of those present.
  auto inside = [&](const Index3& k) {
    for (int a = 0; a < 3; ++a)
      if (k[a] < box_lo_[a] || k[a] > box_hi_[a]) return false;
    return true;
  };
  Index3 lo{INT64_MAX, INT64_MAX, INT64_MAX}, hi{INT64_MIN, INT64_MIN, INT64_MIN};
  for (std::span<const CoarseCell> cells : pending_)
    for (const CoarseCell& c : cells) {
      const Index3 k = unpack_index3(c.key);
      if (!inside(k)) continue;
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min(lo[a], k[a]);
        hi[a] = std::max(hi[a], k[a]);
      }
    }
  if (lo[0] > hi[0]) lo = hi = {0, -1, 0};
  {
    Level& L = levels_[0];
    L.reset(lo, hi);
    for (int l = 1; l < kLevels; ++l) {
      const int64_t f = int64_t(1) << l;
      levels_[l].reset({floor_div(lo[0], f), floor_div(lo[1], f), floor_div(lo[2], f)},
                       {floor_div(hi[0], f), floor_div(hi[1], f), floor_div(hi[2], f)});
    }
    for (std::span<const CoarseCell> cells : pending_)
      for (const CoarseCell& c : cells) {
        const Index3 k = unpack_index3(c.key);
        if (!inside(k)) continue;
        int32_t* i = L.slot(k);
        if (*i < 0) {
          *i = int32_t(L.blocks.size());
          L.at.push_back(k);
          L.blocks.push_back(Block{{0, 0, 0, 0, 0, 0, 0, 0, 0}});
        }
        int64_t* m = L.blocks[size_t(*i)].m;
        for (int q = 0; q < 9; ++q) m[q] += c.m[q];
      }
    pending_.clear();
  }
  // Levels 1 and 2 from level 0 (integer sums: the order of the cells does not matter).
  const Level& L0 = levels_[0];
  for (int l = 1; l < kLevels; ++l) {
    Level& L = levels_[l];
    const int64_t f = int64_t(1) << l;
    for (size_t j = 0; j < L0.blocks.size(); ++j) {
      const Index3& k = L0.at[j];
      const Index3 K{floor_div(k[0], f), floor_div(k[1], f), floor_div(k[2], f)};
      int32_t* i = L.slot(K);
      if (*i < 0) {
        *i = int32_t(L.blocks.size());
        L.at.push_back(K);
        L.blocks.push_back(Block{{0, 0, 0, 0, 0, 0, 0, 0, 0}});
      }
      int64_t* m = L.blocks[size_t(*i)].m;
      // The cell's moments about the block's corner (exact integer shift by t lattice cells).
      int64_t t[3];
      for (int a = 0; a < 3; ++a) t[a] = (k[a] - K[a] * f) * s_.cell;
      const int64_t* c = L0.blocks[j].m;
      m[0] += c[0];
      for (int a = 0; a < 3; ++a) {
        m[1 + a] += c[1 + a] + t[a] * c[0];
        m[4 + a] += c[4 + a];
      }
      m[7] += c[7] + t[0] * c[4] + t[1] * c[5] + t[2] * c[6];
      m[8] += c[8] + 2 * (t[0] * c[1] + t[1] * c[2] + t[2] * c[3]) +
              (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]) * c[0];
    }
  }
  memo_.assign(L0.blocks.size(), {0.0f, 0.0f, 0.0f, 1.0f});
  known_.assign(L0.blocks.size(), 0);
}

const CoarseFit::Block* CoarseFit::find(int level, const Index3& k) const {
  const Level& L = levels_[level];
  int64_t r[3];
  for (int a = 0; a < 3; ++a) {
    r[a] = k[a] - L.lo[a];
    if (r[a] < 0 || r[a] >= L.size[a]) return nullptr;
  }
  const int32_t i = L.index[size_t((r[2] * L.size[1] + r[1]) * L.size[0] + r[0])];
  return i < 0 ? nullptr : &L.blocks[size_t(i)];
}

bool CoarseFit::fit(const Index3& k, const double* mc, const double* nc, double rho, double* d,
                    double* kappa, double* misfit) {
  const int l = level_for(rho, s_.cell);
  const double kUnfixed = unfix_;
  const int64_t side = int64_t(s_.cell) << l;
  // x_c = k·C + mc (lattice cells); every block's corner relative to it.
  Index3 lo, hi;
  for (int a = 0; a < 3; ++a) {
    const double xc = double(k[a] * s_.cell) + mc[a];
    lo[a] = int64_t(std::floor((xc - rho) / double(side)));
    hi[a] = int64_t(std::floor((xc + rho) / double(side)));
  }
  const double rho2 = rho * rho;
  double W = 0, P[3] = {0, 0, 0}, N[3] = {0, 0, 0}, PN = 0, PP = 0, Q = 0;
  int used = 0;
  // Only the blocks whose box meets the ball of radius ρ about x_c (a block's mean lies in its
  // box up to the sums' rounding; the 0.01-cell margin keeps every block the mean test below
  // could accept): rows of the level's
  // dense index, clipped to the ball and to the index.
  const Level& L = levels_[l];
  const double sd = double(side), reach2 = (rho + 0.01) * (rho + 0.01);
  double xc[3];
  for (int a = 0; a < 3; ++a) xc[a] = double(k[a] * s_.cell) + mc[a];
  auto gap = [&](int a, int64_t K) {  // distance from x_c to block K's interval along a
    const double b0 = double(K) * sd, b1 = b0 + sd;
    return xc[a] < b0 ? b0 - xc[a] : (xc[a] > b1 ? xc[a] - b1 : 0.0);
  };
  for (int64_t z = std::max(lo[2], L.lo[2]); z <= std::min(hi[2], L.lo[2] + L.size[2] - 1); ++z) {
    const double gz = gap(2, z), rz = reach2 - gz * gz;
    if (rz < 0.0) continue;
    for (int64_t y = std::max(lo[1], L.lo[1]); y <= std::min(hi[1], L.lo[1] + L.size[1] - 1);
         ++y) {
      const double gy = gap(1, y), ry = rz - gy * gy;
      if (ry < 0.0) continue;
      const double half = std::sqrt(ry);
      const int64_t x0 = std::max({lo[0], L.lo[0], int64_t(std::floor((xc[0] - half) / sd))});
      const int64_t x1 = std::min({hi[0], L.lo[0] + L.size[0] - 1,
                                   int64_t(std::floor((xc[0] + half) / sd))});
      if (x0 > x1) continue;
      const int32_t* row =
          L.index.data() + size_t(((z - L.lo[2]) * L.size[1] + (y - L.lo[1])) * L.size[0]);
      for (int64_t x = x0; x <= x1; ++x) {
        const int32_t bi = row[x - L.lo[0]];
        if (bi < 0) continue;
        const Block* b = &L.blocks[size_t(bi)];
        const double a = double(b->m[0]) * kUnfixed;
        if (!(a > 0.0)) continue;
        const int64_t K[3] = {x, y, z};
        double t[3], p[3], n[3], mean2 = 0.0, dot = 0.0;
        for (int c = 0; c < 3; ++c) {
          t[c] = double(K[c] * side - k[c] * s_.cell) - mc[c];
          p[c] = double(b->m[1 + c]) * kUnfixed;
          n[c] = double(b->m[4 + c]) * kUnfixed;
          const double mean = t[c] + p[c] / a;
          mean2 += mean * mean;
          dot += nc[c] * n[c];
        }
        if (mean2 >= rho2 || dot <= 0.0) continue;
        const double fall = 1.0 - mean2 / rho2;
        double g = dot / a;  // ñ_c·ñ_b
        double gate = 1.0;
        for (int i = 0; i < s_.power; ++i) gate *= g;
        const double w = fall * fall * gate;
        if (!(w > 0.0)) continue;
        ++used;
        const double pn = double(b->m[7]) * kUnfixed, pp = double(b->m[8]) * kUnfixed;
        W += w * a;
        Q += w * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) / a;
        PN += w * (pn + t[0] * n[0] + t[1] * n[1] + t[2] * n[2]);
        PP += w * (pp + 2.0 * (t[0] * p[0] + t[1] * p[1] + t[2] * p[2]) +
                   (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]) * a);
        for (int c = 0; c < 3; ++c) {
          P[c] += w * (p[c] + t[c] * a);
          N[c] += w * n[c];
        }
      }
    }
  }
  if (used < kMinBlocks || !(W > 0.0)) return false;
  double pb[3], nb[3], pdn = 0.0, pdp = 0.0;
  for (int c = 0; c < 3; ++c) {
    pb[c] = P[c] / W;
    nb[c] = N[c] / W;
    pdn += pb[c] * nb[c];
    pdp += pb[c] * pb[c];
  }
  const double var = PP / W - pdp;
  if (!(var > 1e-12)) return false;
  // APSS (β = 1): s(x) = u0 + u·x + u4|x|², x relative to x_c.
  const double u4 = 0.5 * (PN / W - pdn) / var;
  double u[3], uu = 0.0, up = 0.0;
  for (int c = 0; c < 3; ++c) {
    u[c] = nb[c] - 2.0 * u4 * pb[c];
    uu += u[c] * u[c];
    up += u[c] * pb[c];
  }
  const double u0 = -up - u4 * PP / W;
  const double un = std::sqrt(uu);
  if (!(un > 1e-12)) return false;
  // x_c's projection: along ∇s(0) = u, through the sphere's centre; the root nearest 0.
  const double disc = uu - 4.0 * u4 * u0;
  const double tau = disc >= 0.0 ? -2.0 * u0 / (un + std::sqrt(disc)) : -u0 / un;
  for (int c = 0; c < 3; ++c) d[c] = tau * u[c] / un;
  *kappa = 2.0 * std::fabs(u4) / un;
  // The fit's residual: the weighted mean over the blocks of |∇s − n|² (area-weighted, with the
  // blocks' mean normals: the normals' scatter within a block is the bumps', not the shape's).
  double un_b = 0.0;
  for (int c = 0; c < 3; ++c) un_b += u[c] * nb[c];
  *misfit = uu + 4.0 * u4 * up + 4.0 * u4 * u4 * PP / W - 2.0 * un_b - 4.0 * u4 * PN / W + Q / W;
  return true;
}

bool CoarseOffsetMemo::find(uint64_t key, CoarseOffset& out) const {
  const Shard& sh = shards_[(key * 0x9E3779B97F4A7C15ull) >> 58];
  std::lock_guard<std::mutex> lock(sh.m);
  auto it = sh.map.find(key);
  if (it == sh.map.end()) return false;
  out = it->second;
  return true;
}

void CoarseOffsetMemo::put(uint64_t key, const CoarseOffset& d) {
  Shard& sh = shards_[(key * 0x9E3779B97F4A7C15ull) >> 58];
  std::lock_guard<std::mutex> lock(sh.m);
  sh.map.emplace(key, d);
}

void CoarseOffsetMemo::erase(std::span<const CoarseCell> cells) {
  for (const CoarseCell& c : cells) {
    Shard& sh = shards_[(c.key * 0x9E3779B97F4A7C15ull) >> 58];
    std::lock_guard<std::mutex> lock(sh.m);
    sh.map.erase(c.key);
  }
}

size_t CoarseOffsetMemo::size() const {
  size_t n = 0;
  for (const Shard& sh : shards_) {
    std::lock_guard<std::mutex> lock(sh.m);
    n += sh.map.size();
  }
  return n;
}

CoarseOffset CoarseFit::cell_offset(const Index3& k) {
  const Block* b = find(0, k);
  const size_t j = size_t(b - levels_[0].blocks.data());
  if (known_[j]) return memo_[j];
  const double kUnfixed = unfix_;
  known_[j] = 1;
  const uint64_t key = pack_index3(k);
  CoarseOffset& out = memo_[j];
  if (shared_ && shared_->find(key, out)) return out;
  if (b && b->m[0] > 0) {
    const double a = double(b->m[0]) * kUnfixed;
    double mc[3], nc[3], nn = 0.0;
    for (int c = 0; c < 3; ++c) {
      mc[c] = double(b->m[1 + c]) * kUnfixed / a;
      nc[c] = double(b->m[4 + c]) * kUnfixed / a;
      nn += nc[c] * nc[c];
    }
    // |ñ_c| < 0.5: the two sides of a sheet (or a crease) share the cell: no fit.
    if (nn >= 0.25) {
      const double inv = 1.0 / std::sqrt(nn);
      for (double& v : nc) v *= inv;
      // ρ from the curvature κ of a first fit: min(α·√(2h/κ), β/κ) within [ρ_min, ρ_max].
      auto radius = [&](double kappa) {
        double rho = s_.rho_max;
        if (kappa > 0.0)
          rho = std::min({rho, s_.alpha * std::sqrt(2.0 * s_.layer / kappa), s_.beta / kappa});
        return std::clamp(rho, s_.rho_min, s_.rho_max);
      };
      double d[3], kappa = 0.0, misfit = 0.0;
      bool ok = false;
      if (s_.first == CoarseFitSettings::First::largest) {
        // The first fit at ρ_max: where its curvature allows ρ_max (flat and large surfaces)
        // it is the fit; else one more at the curvature's radius.
        if (fit(k, mc, nc, s_.rho_max, d, &kappa, &misfit)) {
          const double rho = radius(kappa);
          ok = rho >= s_.rho_max || fit(k, mc, nc, rho, d, &kappa, &misfit);
        }
      }
      if (!ok && fit(k, mc, nc, s_.rho0, d, &kappa, &misfit))
        ok = fit(k, mc, nc, radius(kappa), d, &kappa, &misfit);
      if (ok) {
        // A shape a sphere does not fit (an edge, a rim, a crease): less or no offset and
        // fine steps.
        double weight = 1.0;
        if (s_.misfit_hi > 0.0)
          weight = std::clamp((s_.misfit_hi - misfit) / (s_.misfit_hi - s_.misfit_lo), 0.0, 1.0);
        const double along = weight * (d[0] * nc[0] + d[1] * nc[1] + d[2] * nc[2]);
        for (int c = 0; c < 3; ++c) out[size_t(c)] = float(along * nc[c]);
        out[3] = float(weight);
      }
    }
  }
  if (shared_) shared_->put(key, out);
  return out;
}

std::array<double, 4> CoarseFit::offset(const std::array<double, 3>& x, bool weight) {
  if (!built_) build();
  double f[3], t[3];
  Index3 b;
  for (int a = 0; a < 3; ++a) {
    f[a] = x[size_t(a)] / double(s_.cell) - 0.5;
    b[a] = int64_t(std::floor(f[a]));
    t[a] = f[a] - double(b[a]);
  }
  if (b != last_) {
    last_ = b;
    for (int o = 0; o < 8; ++o) {
      const Index3 k{b[0] + (o & 1), b[1] + ((o >> 1) & 1), b[2] + ((o >> 2) & 1)};
      const Block* c = find(0, k);
      near_in_[o] = c && c->m[0] > 0;
      if (near_in_[o]) near_[o] = cell_offset(k);
    }
    weight_known_ = false;
  }
  // The weight: the least of the 4³ cells around (one more ring than the blend's), so that
  // the fine steps, which spread over a few cells, are held back near an edge too.
  if (weight && !weight_known_) {
    weight_known_ = true;
    weight_ = 1.0;
    if (s_.misfit_hi > 0.0)
      for (int64_t oz = -1; oz <= 2; ++oz)
        for (int64_t oy = -1; oy <= 2; ++oy)
          for (int64_t ox = -1; ox <= 2; ++ox) {
            const Index3 k{b[0] + ox, b[1] + oy, b[2] + oz};
            const Block* c = find(0, k);
            if (c && c->m[0] > 0) weight_ = std::min(weight_, double(cell_offset(k)[3]));
          }
  }
  double acc[3] = {0.0, 0.0, 0.0}, ws = 0.0;
  for (int o = 0; o < 8; ++o) {
    if (!near_in_[o]) continue;
    const double w = ((o & 1) ? t[0] : 1.0 - t[0]) * ((o & 2) ? t[1] : 1.0 - t[1]) *
                     ((o & 4) ? t[2] : 1.0 - t[2]);
    const CoarseOffset& d = near_[o];
    for (int a = 0; a < 3; ++a) acc[a] += w * d[size_t(a)];
    ws += w;
  }
  if (!(ws > 0.0)) return {0.0, 0.0, 0.0, weight_};
  return {acc[0] / ws, acc[1] / ws, acc[2] / ws, weight_};
}

}  // namespace surfstream
