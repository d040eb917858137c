// The coarse stage of the two-level mesh smoother. See coarse_fit.h.
// This work is based on:
//   G. Guennebaud, M. Gross, "Algebraic point set surfaces", SIGGRAPH 2007 (the sphere fit).
#include "engine/mesh/coarse_fit.h"

#include <algorithm>
#include <cmath>

#include "engine/particle_bins.h"

namespace surfstream {
namespace {

constexpr double kFixed = 4294967296.0;  // 2^32
constexpr double kUnfixed = 1.0 / kFixed;
constexpr int kLevels = 3;
/// A fit at radius ρ reads the blocks of the largest level whose side is at most ρ/4.
constexpr double kBlocksPerRadius = 4.0;
/// Fewer contributing blocks than this: no fit (the cell keeps its position).
constexpr int kMinBlocks = 6;

int64_t fix(double v) { return std::llround(v * kFixed); }

int level_for(double rho, int cell) {
  int l = 0;
  while (l + 1 < kLevels && rho / double(cell << (l + 1)) >= kBlocksPerRadius) ++l;
  return l;
}

}  // namespace

void coarse_cell_sums(const Lattice& lattice, const BrickMesh& mesh, int cell,
                      std::vector<CoarseCell>& out) {
  out.clear();
  if (cell <= 0 || mesh.triangles.empty()) return;
  std::unordered_map<uint64_t, size_t> at;
  const double inv = 1.0 / lattice.dx;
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
    if (fresh) out.push_back({key, {}});
    int64_t* m = out[it->second].m;
    m[0] += fix(area);
    for (int a = 0; a < 3; ++a) {
      m[1 + a] += fix(area * x[a]);
      m[4 + a] += fix(A[a]);
    }
    m[7] += fix(x[0] * A[0] + x[1] * A[1] + x[2] * A[2]);
    m[8] += fix(area * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]));
  }
  std::sort(out.begin(), out.end(),
            [](const CoarseCell& a, const CoarseCell& b) { return a.key < b.key; });
}

int64_t coarse_fit_reach_cells(const CoarseFitSettings& s) {
  if (!s.on()) return 0;
  const int64_t block = int64_t(s.cell) << (kLevels - 1);
  return 2 * int64_t(s.cell) + int64_t(std::ceil(s.rho_max)) + block + 1;
}

void CoarseFit::add(std::span<const CoarseCell> cells, const Index3& lo, const Index3& hi) {
  for (const CoarseCell& c : cells) {
    const Index3 k = unpack_index3(c.key);
    if (k[0] < lo[0] || k[1] < lo[1] || k[2] < lo[2] || k[0] > hi[0] || k[1] > hi[1] ||
        k[2] > hi[2])
      continue;
    Block& b = cells_.try_emplace(c.key, Block{{0, 0, 0, 0, 0, 0, 0, 0, 0}}).first->second;
    for (int i = 0; i < 9; ++i) b.m[i] += c.m[i];
  }
}

void CoarseFit::build() {
  built_ = true;
  // Level 0: the cells, ascending by key (the fixed order every later sum follows).
  std::vector<std::pair<uint64_t, Block>> sorted(cells_.begin(), cells_.end());
  std::sort(sorted.begin(), sorted.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  cells_.clear();
  for (int l = 0; l < kLevels; ++l) {
    Level& L = levels_[l];
    std::unordered_map<uint64_t, size_t> at;
    const int64_t f = int64_t(1) << l;
    for (const auto& [key, cb] : sorted) {
      const Index3 k = unpack_index3(key);
      const Index3 K{floor_div(k[0], f), floor_div(k[1], f), floor_div(k[2], f)};
      const uint64_t bk = pack_index3(K);
      auto [it, fresh] = at.try_emplace(bk, L.blocks.size());
      if (fresh) {
        L.keys.push_back(bk);
        L.blocks.push_back(Block{{0, 0, 0, 0, 0, 0, 0, 0, 0}});
      }
      int64_t* m = L.blocks[it->second].m;
      // The cell's moments about the block's corner (exact integer shift by t lattice cells).
      int64_t t[3];
      for (int a = 0; a < 3; ++a) t[a] = (k[a] - K[a] * f) * s_.cell;
      const int64_t* c = cb.m;
      m[0] += c[0];
      for (int a = 0; a < 3; ++a) {
        m[1 + a] += c[1 + a] + t[a] * c[0];
        m[4 + a] += c[4 + a];
      }
      m[7] += c[7] + t[0] * c[4] + t[1] * c[5] + t[2] * c[6];
      m[8] += c[8] + 2 * (t[0] * c[1] + t[1] * c[2] + t[2] * c[3]) +
              (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]) * c[0];
    }
    if (L.keys.empty()) continue;
    Index3 lo = unpack_index3(L.keys[0]), hi = lo;
    for (uint64_t key : L.keys) {
      const Index3 k = unpack_index3(key);
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min(lo[a], k[a]);
        hi[a] = std::max(hi[a], k[a]);
      }
    }
    L.lo = lo;
    for (int a = 0; a < 3; ++a) L.size[a] = hi[a] - lo[a] + 1;
    L.index.assign(size_t(L.size[0] * L.size[1] * L.size[2]), -1);
    for (size_t i = 0; i < L.keys.size(); ++i) {
      const Index3 k = unpack_index3(L.keys[i]);
      L.index[size_t(((k[2] - lo[2]) * L.size[1] + (k[1] - lo[1])) * L.size[0] + (k[0] - lo[0]))] =
          int32_t(i);
    }
  }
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
                    double* kappa) {
  const int l = level_for(rho, s_.cell);
  const int64_t side = int64_t(s_.cell) << l;
  // x_c = k·C + mc (lattice cells); every block's corner relative to it.
  Index3 lo, hi;
  for (int a = 0; a < 3; ++a) {
    const double xc = double(k[a] * s_.cell) + mc[a];
    lo[a] = int64_t(std::floor((xc - rho) / double(side)));
    hi[a] = int64_t(std::floor((xc + rho) / double(side)));
  }
  const double rho2 = rho * rho;
  double W = 0, P[3] = {0, 0, 0}, N[3] = {0, 0, 0}, PN = 0, PP = 0;
  int used = 0;
  for (int64_t z = lo[2]; z <= hi[2]; ++z)
    for (int64_t y = lo[1]; y <= hi[1]; ++y)
      for (int64_t x = lo[0]; x <= hi[0]; ++x) {
        const Block* b = find(l, {x, y, z});
        if (!b) continue;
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
        PN += w * (pn + t[0] * n[0] + t[1] * n[1] + t[2] * n[2]);
        PP += w * (pp + 2.0 * (t[0] * p[0] + t[1] * p[1] + t[2] * p[2]) +
                   (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]) * a);
        for (int c = 0; c < 3; ++c) {
          P[c] += w * (p[c] + t[c] * a);
          N[c] += w * n[c];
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
  return true;
}

bool CoarseOffsetMemo::find(uint64_t key, std::array<float, 3>& out) const {
  const Shard& sh = shards_[(key * 0x9E3779B97F4A7C15ull) >> 58];
  std::lock_guard<std::mutex> lock(sh.m);
  auto it = sh.map.find(key);
  if (it == sh.map.end()) return false;
  out = it->second;
  return true;
}

void CoarseOffsetMemo::put(uint64_t key, const std::array<float, 3>& d) {
  Shard& sh = shards_[(key * 0x9E3779B97F4A7C15ull) >> 58];
  std::lock_guard<std::mutex> lock(sh.m);
  sh.map.emplace(key, d);
}

size_t CoarseOffsetMemo::size() const {
  size_t n = 0;
  for (const Shard& sh : shards_) {
    std::lock_guard<std::mutex> lock(sh.m);
    n += sh.map.size();
  }
  return n;
}

std::array<float, 3> CoarseFit::cell_offset(const Index3& k) {
  const uint64_t key = pack_index3(k);
  if (auto it = memo_.find(key); it != memo_.end()) return it->second;
  std::array<float, 3> out{0.0f, 0.0f, 0.0f};
  if (shared_ && shared_->find(key, out)) {
    memo_.emplace(key, out);
    return out;
  }
  const Block* b = find(0, k);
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
      double d[3], kappa = 0.0;
      bool ok = false;
      if (s_.first == CoarseFitSettings::First::largest) {
        // The first fit at ρ_max: where its curvature allows ρ_max (flat and large surfaces)
        // it is the fit; else one more at the curvature's radius.
        if (fit(k, mc, nc, s_.rho_max, d, &kappa)) {
          const double rho = radius(kappa);
          ok = rho >= s_.rho_max || fit(k, mc, nc, rho, d, &kappa);
        }
      }
      if (!ok && fit(k, mc, nc, s_.rho0, d, &kappa)) ok = fit(k, mc, nc, radius(kappa), d, &kappa);
      if (ok) {
        const double along = d[0] * nc[0] + d[1] * nc[1] + d[2] * nc[2];
        for (int c = 0; c < 3; ++c) out[size_t(c)] = float(along * nc[c]);
      }
    }
  }
  memo_.emplace(key, out);
  if (shared_) shared_->put(key, out);
  return out;
}

std::array<double, 3> CoarseFit::offset(const std::array<double, 3>& x) {
  if (!built_) build();
  double f[3], t[3];
  int64_t b[3];
  for (int a = 0; a < 3; ++a) {
    f[a] = x[size_t(a)] / double(s_.cell) - 0.5;
    b[a] = int64_t(std::floor(f[a]));
    t[a] = f[a] - double(b[a]);
  }
  double acc[3] = {0.0, 0.0, 0.0}, ws = 0.0;
  for (int o = 0; o < 8; ++o) {
    const Index3 k{b[0] + (o & 1), b[1] + ((o >> 1) & 1), b[2] + ((o >> 2) & 1)};
    const Block* c = find(0, k);
    if (!c || c->m[0] <= 0) continue;
    const double w = ((o & 1) ? t[0] : 1.0 - t[0]) * ((o & 2) ? t[1] : 1.0 - t[1]) *
                     ((o & 4) ? t[2] : 1.0 - t[2]);
    const std::array<float, 3> d = cell_offset(k);
    for (int a = 0; a < 3; ++a) acc[a] += w * d[size_t(a)];
    ws += w;
  }
  if (!(ws > 0.0)) return {0.0, 0.0, 0.0};
  return {acc[0] / ws, acc[1] / ws, acc[2] / ws};
}

}  // namespace surfstream
