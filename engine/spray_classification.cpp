// Spray classification. See spray_classification.h.
#include "engine/spray_classification.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <memory>
#include <numeric>
#include <unordered_set>

#include "engine/error.h"

namespace surfstream {
namespace {

struct Cell {
  int64_t c[3];
  uint32_t i;
  bool operator<(const Cell& o) const {
    if (c[2] != o.c[2]) return c[2] < o.c[2];
    if (c[1] != o.c[1]) return c[1] < o.c[1];
    if (c[0] != o.c[0]) return c[0] < o.c[0];
    return i < o.i;
  }
  bool same_cell(const Cell& o) const { return c[0] == o.c[0] && c[1] == o.c[1] && c[2] == o.c[2]; }
};

/// Particles sorted by grid cell of size h, with the cell runs and, when the occupied cell box
/// is small (it is a bin's: about (brick edge / h)³), a dense cell → run table.
struct CellGrid {
  std::vector<Cell> p;          // sorted
  std::vector<uint32_t> begin;  // run starts, + p.size()
  int64_t lo[3] = {0, 0, 0}, dim[3] = {0, 0, 0};
  std::vector<uint32_t> dense;  // run index or UINT32_MAX; empty: binary search
  template <class Pos>
  void build(size_t n, double h, Pos&& pos) {
    p.resize(n);
    for (size_t i = 0; i < n; ++i) {
      const std::array<float, 3> x = pos(i);
      for (int a = 0; a < 3; ++a) p[i].c[a] = int64_t(std::floor(double(x[a]) / h));
      p[i].i = uint32_t(i);
    }
    std::sort(p.begin(), p.end());
    begin.clear();
    for (size_t k = 0; k < n; ++k)
      if (k == 0 || !p[k].same_cell(p[k - 1])) begin.push_back(uint32_t(k));
    begin.push_back(uint32_t(n));
    dense.clear();
    if (n == 0) return;
    int64_t hi[3];
    for (int a = 0; a < 3; ++a) lo[a] = hi[a] = p[0].c[a];
    for (const Cell& c : p)
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min(lo[a], c.c[a]);
        hi[a] = std::max(hi[a], c.c[a]);
      }
    uint64_t total = 1;
    for (int a = 0; a < 3; ++a) {
      dim[a] = hi[a] - lo[a] + 1;
      total = total * uint64_t(std::min<int64_t>(dim[a], 1 << 22));
      if (total > (uint64_t(1) << 22)) return;  // too sparse: binary search
    }
    dense.assign(total, UINT32_MAX);
    for (size_t r = 0; r + 1 < begin.size(); ++r) {
      const Cell& c = p[begin[r]];
      dense[size_t(((c.c[2] - lo[2]) * dim[1] + (c.c[1] - lo[1])) * dim[0] + (c.c[0] - lo[0]))] =
          uint32_t(r);
    }
  }
  size_t cells() const { return begin.size() - 1; }
  /// Run index of the cell (c0,c1,c2), or SIZE_MAX.
  size_t find(int64_t x, int64_t y, int64_t z) const {
    if (!dense.empty()) {
      x -= lo[0];
      y -= lo[1];
      z -= lo[2];
      if (x < 0 || y < 0 || z < 0 || x >= dim[0] || y >= dim[1] || z >= dim[2]) return SIZE_MAX;
      const uint32_t r = dense[size_t((z * dim[1] + y) * dim[0] + x)];
      return r == UINT32_MAX ? SIZE_MAX : r;
    }
    Cell key{{x, y, z}, 0};
    size_t lo = 0, hi = cells();
    while (lo < hi) {
      const size_t mid = (lo + hi) / 2;
      if (p[begin[mid]] < key) lo = mid + 1;
      else hi = mid;
    }
    if (lo < cells() && p[begin[lo]].same_cell(key)) return lo;
    return SIZE_MAX;
  }
};

uint32_t find_root(std::vector<uint32_t>& parent, uint32_t a) {
  while (parent[a] != a) {
    parent[a] = parent[parent[a]];
    a = parent[a];
  }
  return a;
}

/// Joins a and b (the smaller root stays); true when they were apart.
bool unite(std::vector<uint32_t>& parent, uint32_t a, uint32_t b) {
  a = find_root(parent, a);
  b = find_root(parent, b);
  if (a == b) return false;
  if (a > b) std::swap(a, b);
  parent[b] = a;
  return true;
}

inline double dist2(const ParticleSpan& s, uint32_t i, uint32_t j) {
  const double dx = double(s.x[i]) - double(s.x[j]), dy = double(s.y[i]) - double(s.y[j]),
               dz = double(s.z[i]) - double(s.z[j]);
  return dx * dx + dy * dy + dz * dz;
}

ClusterKey key_of(const ParticleSpan& s, size_t i) {
  return {s.z[i], s.y[i], s.x[i], s.id ? s.id[i] : 0};
}

/// One bin's components: label per particle (storage order), sizes and keys per label.
struct LocalComponents {
  std::vector<uint32_t> label;
  std::vector<uint32_t> size;
  std::vector<ClusterKey> key;
};

LocalComponents local_components(const ParticleSpan& s, double L) {
  LocalComponents out;
  const size_t n = s.size;
  if (n == 0) return out;
  const double h = L / 2;  // a cell's diagonal (√3/2·L) < L: one cell's particles are linked
  const double L2 = L * L;
  CellGrid g;
  g.build(n, h, [&](size_t i) { return std::array<float, 3>{s.x[i], s.y[i], s.z[i]}; });
  const size_t nc = g.cells();
  std::vector<uint32_t> parent(nc);
  std::iota(parent.begin(), parent.end(), 0u);
  for (size_t a = 0; a < nc; ++a) {
    const Cell& ca = g.p[g.begin[a]];
    for (int dz = 0; dz <= 2; ++dz)
      for (int dy = -2; dy <= 2; ++dy)
        for (int dx = -2; dx <= 2; ++dx) {
          if (dz == 0 && (dy < 0 || (dy == 0 && dx <= 0))) continue;  // forward half only
          const size_t b = g.find(ca.c[0] + dx, ca.c[1] + dy, ca.c[2] + dz);
          if (b == SIZE_MAX || find_root(parent, uint32_t(a)) == find_root(parent, uint32_t(b)))
            continue;
          bool linked = false;
          for (uint32_t u = g.begin[a]; u < g.begin[a + 1] && !linked; ++u)
            for (uint32_t v = g.begin[b]; v < g.begin[b + 1]; ++v)
              if (dist2(s, g.p[u].i, g.p[v].i) <= L2) {
                linked = true;
                break;
              }
          if (linked) unite(parent, uint32_t(a), uint32_t(b));
        }
  }
  std::vector<uint32_t> cell_label(nc, UINT32_MAX);
  out.label.resize(n);
  for (size_t a = 0; a < nc; ++a) {
    const uint32_t r = find_root(parent, uint32_t(a));
    if (cell_label[r] == UINT32_MAX) {
      cell_label[r] = uint32_t(out.size.size());
      out.size.push_back(0);
      out.key.push_back(key_of(s, g.p[g.begin[a]].i));
    }
    const uint32_t l = cell_label[r];
    for (uint32_t u = g.begin[a]; u < g.begin[a + 1]; ++u) {
      const uint32_t i = g.p[u].i;
      out.label[i] = l;
      ++out.size[l];
      out.key[l] = std::min(out.key[l], key_of(s, i));
    }
  }
  return out;
}

struct BoundaryParticle {
  float x, y, z;
  uint32_t label;  // local
};

struct BinSummary {
  uint32_t components = 0;
  std::vector<uint32_t> size;
  std::vector<ClusterKey> key;
  std::vector<BoundaryParticle> boundary;
  /// (particle, local label) of the particles in local components smaller than N: the only
  /// ones that can be spray (a cluster smaller than N has only smaller pieces), ascending.
  std::vector<std::pair<uint32_t, uint32_t>> small;
};

void check_cancel(const std::function<bool()>& cancelled) {
  if (cancelled && cancelled()) throw Error(Stage::field, "spray classification cancelled");
}

}  // namespace

SprayClassification classify_spray(const BrickSource& src, const SpraySettings& st,
                                   const std::function<bool()>& cancelled) {
  if (!(st.link_distance > 0) || !std::isfinite(st.link_distance) || st.min_cluster < 1)
    throw Error(Stage::settings, "spray: link distance must be > 0 and the cluster size >= 1");
  const double L = st.link_distance, L2 = L * L;
  const BrickPlan& plan = src.plan();
  const std::vector<uint64_t>& keys = src.bin_keys();
  const size_t nb = keys.size();
  const double edge = plan.brick_cells * plan.lattice.dx;
  const double margin = L * 1e-6 + plan.lattice.dx * 1e-3;  // float rounding of home bricks

  // Pass 1: per bin, its components and the particles within L of its faces.
  std::vector<BinSummary> bins(nb);
  tbb::parallel_for(size_t(0), nb, [&](size_t i) {
    check_cancel(cancelled);
    BinHold hold;
    const ParticleSpan s = src.bin(i, hold);
    LocalComponents lc = local_components(s, L);
    BinSummary& b = bins[i];
    b.components = uint32_t(lc.size.size());
    b.size = std::move(lc.size);
    b.key = std::move(lc.key);
    const Index3 c0 = plan.first_cell(unpack_index3(keys[i]));
    double lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      lo[a] = double(c0[a]) * plan.lattice.dx + L + margin;
      hi[a] = double(c0[a] + plan.brick_cells) * plan.lattice.dx - L - margin;
    }
    for (size_t k = 0; k < s.size; ++k) {
      const double x = s.x[k], y = s.y[k], z = s.z[k];
      if (x <= lo[0] || y <= lo[1] || z <= lo[2] || x >= hi[0] || y >= hi[1] || z >= hi[2])
        b.boundary.push_back({s.x[k], s.y[k], s.z[k], lc.label[k]});
      if (b.size[lc.label[k]] < st.min_cluster) b.small.push_back({uint32_t(k), lc.label[k]});
    }
  });

  SprayClassification out;
  std::vector<uint64_t> offset(nb + 1, 0);
  for (size_t i = 0; i < nb; ++i) {
    offset[i + 1] = offset[i] + bins[i].components;
    out.boundary_particles += bins[i].boundary.size();
  }
  out.local_components = offset[nb];
  if (offset[nb] >= UINT32_MAX) throw Error(Stage::field, "spray: too many components");

  // Pass 2: links between the boundary particles of neighbouring bins (bin i with every bin j
  // > i within reach), as label pairs; then one union–find over the labels.
  const int64_t reach = int64_t(std::floor(L / edge)) + 1;
  std::vector<std::vector<std::pair<uint32_t, uint32_t>>> edges(nb);
  tbb::parallel_for(size_t(0), nb, [&](size_t i) {
    check_cancel(cancelled);
    const std::vector<BoundaryParticle>& bi = bins[i].boundary;
    if (bi.empty()) return;
    CellGrid g;
    g.build(bi.size(), L, [&](size_t k) { return std::array<float, 3>{bi[k].x, bi[k].y, bi[k].z}; });
    const Index3 b = unpack_index3(keys[i]);
    const Index3 c0 = plan.first_cell(b);
    double box_lo[3], box_hi[3];
    for (int a = 0; a < 3; ++a) {
      box_lo[a] = double(c0[a]) * plan.lattice.dx - L - margin;
      box_hi[a] = double(c0[a] + plan.brick_cells) * plan.lattice.dx + L + margin;
    }
    std::unordered_set<uint64_t> seen;
    for (int64_t dz = -reach; dz <= reach; ++dz)
      for (int64_t dy = -reach; dy <= reach; ++dy)
        for (int64_t dx = -reach; dx <= reach; ++dx) {
          if (dx == 0 && dy == 0 && dz == 0) continue;
          const uint64_t kj = pack_index3({b[0] + dx, b[1] + dy, b[2] + dz});
          if (kj <= keys[i]) continue;  // each pair once, from its lower key
          auto it = std::lower_bound(keys.begin(), keys.end(), kj);
          if (it == keys.end() || *it != kj) continue;
          const size_t j = size_t(it - keys.begin());
          seen.clear();
          uint64_t last = UINT64_MAX;
          for (const BoundaryParticle& q : bins[j].boundary) {
            // Only particles within L of bin i's box can link into it.
            if (!(q.x >= box_lo[0] && q.x <= box_hi[0] && q.y >= box_lo[1] && q.y <= box_hi[1] &&
                  q.z >= box_lo[2] && q.z <= box_hi[2]))
              continue;
            // Bin i in one piece already joined to q's: nothing more to find for q.
            if (bins[i].components == 1 && seen.count(uint64_t(q.label))) continue;
            const int64_t cx = int64_t(std::floor(double(q.x) / L)),
                          cy = int64_t(std::floor(double(q.y) / L)),
                          cz = int64_t(std::floor(double(q.z) / L));
            for (int ez = -1; ez <= 1; ++ez)
              for (int ey = -1; ey <= 1; ++ey)
                for (int ex = -1; ex <= 1; ++ex) {
                  const size_t c = g.find(cx + ex, cy + ey, cz + ez);
                  if (c == SIZE_MAX) continue;
                  for (uint32_t u = g.begin[c]; u < g.begin[c + 1]; ++u) {
                    const BoundaryParticle& p = bi[g.p[u].i];
                    const uint64_t e = (uint64_t(p.label) << 32) | q.label;
                    if (e == last || seen.count(e)) continue;
                    const double ddx = double(p.x) - double(q.x), ddy = double(p.y) - double(q.y),
                                 ddz = double(p.z) - double(q.z);
                    if (ddx * ddx + ddy * ddy + ddz * ddz > L2) continue;
                    seen.insert(e);
                    last = e;
                    edges[i].push_back({uint32_t(offset[i] + p.label), uint32_t(offset[j] + q.label)});
                  }
                }
          }
        }
  });
  std::vector<uint32_t> parent(offset[nb]);
  std::iota(parent.begin(), parent.end(), 0u);
  for (size_t i = 0; i < nb; ++i) {
    for (const auto& [a, b] : edges[i]) out.merged += unite(parent, a, b) ? 1 : 0;
    std::vector<std::pair<uint32_t, uint32_t>>().swap(edges[i]);
  }
  // Cluster sizes and keys at the roots.
  std::vector<uint64_t> size(offset[nb], 0);
  std::vector<ClusterKey> key(offset[nb]);
  for (size_t i = 0; i < nb; ++i)
    for (uint32_t l = 0; l < bins[i].components; ++l) {
      const uint32_t g = uint32_t(offset[i] + l), r = find_root(parent, g);
      if (size[r] == 0 || bins[i].key[l] < key[r]) key[r] = bins[i].key[l];
      size[r] += bins[i].size[l];
    }
  for (uint32_t g = 0; g < offset[nb]; ++g) parent[g] = find_root(parent, g);  // flat: read-only
  std::vector<uint8_t> bin_has_spray(nb, 0);
  std::vector<std::vector<std::pair<uint32_t, uint32_t>>> small(nb);
  for (uint32_t g = 0; g < offset[nb]; ++g)
    if (parent[g] == g) {
      ++out.clusters;
      if (size[g] < st.min_cluster) ++out.spray_clusters;
    }
  for (size_t i = 0; i < nb; ++i) {
    for (uint32_t l = 0; l < bins[i].components && !bin_has_spray[i]; ++l)
      bin_has_spray[i] = size[parent[offset[i] + l]] < st.min_cluster;
    small[i] = std::move(bins[i].small);
    bins[i] = BinSummary();
  }

  // Pass 3: the bins holding spray are labelled again (the same labels) to list it.
  out.spray.resize(nb);
  if (st.keep_labels) {
    out.cluster_key.resize(nb);
    out.cluster_size.resize(nb);
  }
  tbb::parallel_for(size_t(0), nb, [&](size_t i) {
    if (bin_has_spray[i])
      for (const auto& [k, l] : small[i])
        if (size[parent[offset[i] + l]] < st.min_cluster) out.spray[i].push_back(k);
    if (!st.keep_labels) return;
    BinHold hold;  // tests: every particle's cluster (the bin labelled again, the same labels)
    const ParticleSpan s = src.bin(i, hold);
    const LocalComponents lc = local_components(s, L);
    for (size_t k = 0; k < s.size; ++k) {
      const uint32_t r = parent[offset[i] + lc.label[k]];
      out.cluster_key[i].push_back(key[r]);
      out.cluster_size[i].push_back(uint32_t(size[r]));
    }
  });
  for (const auto& v : out.spray) out.spray_particles += v.size();
  return out;
}

ParticleSpan SprayFilteredSource::bin(size_t i, BinHold& hold) const {
  ParticleSpan s = inner_.bin(i, hold);
  const std::vector<uint32_t>& spray = c_.spray[i];
  if (!spray.empty()) {
    auto p = std::make_shared<LatticeParticles>();
    const size_t keep = s.size - spray.size();
    p->x.reserve(keep);
    p->y.reserve(keep);
    p->z.reserve(keep);
    size_t next = 0;
    for (size_t k = 0; k < s.size; ++k) {
      if (next < spray.size() && spray[next] == k) {
        ++next;
        continue;
      }
      append_particle(s, k, *p, s.id != nullptr, s.vx != nullptr, s.density != nullptr);
    }
    ParticleSpan f = span_of(*p);
    // A bin left without particles still says what its particles carry (none to read).
    if (f.size == 0) f = ParticleSpan{};
    hold.push_back(std::shared_ptr<const void>(p, p.get()));
    s = f;
  }
  attach_quantities(i, s, hold);
  return s;
}

}  // namespace surfstream
