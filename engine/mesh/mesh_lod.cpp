// Levels of detail of a brick mesh. See mesh_lod.h.
#include "engine/mesh/mesh_lod.h"

#include <meshoptimizer.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <unordered_map>

#include "engine/mesh/mesh_topology.h"

namespace surfstream {
namespace {

using V3 = std::array<double, 3>;

V3 vertex(const std::vector<float>& p, uint32_t i) {
  return {double(p[3 * i]), double(p[3 * i + 1]), double(p[3 * i + 2])};
}
V3 sub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/// Squared distance from p to triangle abc (Ericson, Real-Time Collision Detection 5.1.5).
double point_triangle_d2(const V3& p, const V3& a, const V3& b, const V3& c) {
  const V3 ab = sub(b, a), ac = sub(c, a), ap = sub(p, a);
  auto d2 = [&](const V3& q) { const V3 d = sub(p, q); return dot(d, d); };
  auto at = [&](double v, double w) {
    return V3{a[0] + ab[0] * v + ac[0] * w, a[1] + ab[1] * v + ac[1] * w,
              a[2] + ab[2] * v + ac[2] * w};
  };
  const double d1 = dot(ab, ap), d2v = dot(ac, ap);
  if (d1 <= 0 && d2v <= 0) return d2(a);
  const V3 bp = sub(p, b);
  const double d3 = dot(ab, bp), d4 = dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return d2(b);
  const double vc = d1 * d4 - d3 * d2v;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return d2(at(d1 / (d1 - d3), 0));
  const V3 cp = sub(p, c);
  const double d5 = dot(ab, cp), d6 = dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return d2(c);
  const double vb = d5 * d2v - d1 * d6;
  if (vb <= 0 && d2v >= 0 && d6 <= 0) return d2(at(0, d2v / (d2v - d6)));
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return d2(at(1 - w, w));
  }
  const double denom = 1 / (va + vb + vc);
  return d2(at(vb * denom, vc * denom));
}

/// Triangles binned by their bounding boxes into cubic cells of size h.
class TriangleGrid {
 public:
  TriangleGrid(const BrickMesh& m, double h) : m_(m), h_(h) {
    const size_t n = m.triangle_count();
    std::vector<std::pair<uint64_t, uint32_t>> pairs;
    for (size_t t = 0; t < n; ++t) {
      std::array<int64_t, 3> lo, hi;
      for (int a = 0; a < 3; ++a) {
        double mn = INFINITY, mx = -INFINITY;
        for (int c = 0; c < 3; ++c) {
          const double x = m.positions[3 * m.triangles[3 * t + c] + a];
          mn = std::min(mn, x);
          mx = std::max(mx, x);
        }
        lo[a] = cell(mn);
        hi[a] = cell(mx);
        for (int s = 0; s < 2; ++s) {
          const int64_t v = s ? hi[a] : lo[a];
          lo_[a] = std::min(lo_[a], v);
          hi_[a] = std::max(hi_[a], v);
        }
      }
      for (int64_t z = lo[2]; z <= hi[2]; ++z)
        for (int64_t y = lo[1]; y <= hi[1]; ++y)
          for (int64_t x = lo[0]; x <= hi[0]; ++x) pairs.emplace_back(key(x, y, z), uint32_t(t));
    }
    std::sort(pairs.begin(), pairs.end());
    tris_.resize(pairs.size());
    for (size_t i = 0; i < pairs.size(); ++i) {
      tris_[i] = pairs[i].second;
      if (i == 0 || pairs[i].first != pairs[i - 1].first) ranges_[pairs[i].first] = {uint32_t(i), 0};
      ranges_[pairs[i].first].second = uint32_t(i + 1);
    }
  }

  /// Distance from p to the nearest triangle; infinity when there is none.
  double distance(const V3& p) const {
    if (tris_.empty()) return INFINITY;
    const std::array<int64_t, 3> c = {cell(p[0]), cell(p[1]), cell(p[2])};
    double best = INFINITY;
    int64_t max_r = 0;
    for (int a = 0; a < 3; ++a)
      max_r = std::max({max_r, std::abs(c[a] - lo_[a]), std::abs(hi_[a] - c[a])});
    for (int64_t r = 0; r <= max_r; ++r) {
      for (int64_t z = c[2] - r; z <= c[2] + r; ++z)
        for (int64_t y = c[1] - r; y <= c[1] + r; ++y)
          for (int64_t x = c[0] - r; x <= c[0] + r; ++x) {
            if (std::max({std::abs(x - c[0]), std::abs(y - c[1]), std::abs(z - c[2])}) != r)
              continue;  // inner shells are done
            // Cells whose box lies farther than the best distance so far hold nothing closer.
            const int64_t q[3] = {x, y, z};
            double box_d2 = 0;
            for (int a = 0; a < 3; ++a) {
              const double lo = double(q[a]) * h_, hi = lo + h_;
              const double d = p[a] < lo ? lo - p[a] : p[a] > hi ? p[a] - hi : 0;
              box_d2 += d * d;
            }
            if (box_d2 >= best) continue;
            auto it = ranges_.find(key(x, y, z));
            if (it == ranges_.end()) continue;
            for (uint32_t i = it->second.first; i < it->second.second; ++i) {
              const uint32_t* t = &m_.triangles[3 * size_t(tris_[i])];
              best = std::min(best, point_triangle_d2(p, vertex(m_.positions, t[0]),
                                                      vertex(m_.positions, t[1]),
                                                      vertex(m_.positions, t[2])));
            }
          }
      // A triangle not seen yet misses the cells within ring r: it is at least r·h away.
      if (best <= double(r) * h_ * double(r) * h_) break;
    }
    return std::sqrt(best);
  }

 private:
  int64_t cell(double x) const { return int64_t(std::floor(x / h_)); }
  static uint64_t key(int64_t x, int64_t y, int64_t z) {
    const uint64_t m = (uint64_t(1) << 21) - 1;
    return (uint64_t(x) & m) | ((uint64_t(y) & m) << 21) | ((uint64_t(z) & m) << 42);
  }
  const BrickMesh& m_;
  double h_;
  std::array<int64_t, 3> lo_{INT64_MAX, INT64_MAX, INT64_MAX}, hi_{INT64_MIN, INT64_MIN, INT64_MIN};
  std::vector<uint32_t> tris_;
  std::unordered_map<uint64_t, std::pair<uint32_t, uint32_t>> ranges_;
};

/// Largest distance from the samples of `from` (vertices; with `faces` also the triangle
/// centroids and edge midpoints) to the surface of `to`.
double one_sided(const BrickMesh& from, const TriangleGrid& to, bool faces = true) {
  double worst = 0;
  for (size_t v = 0; v < from.vertex_count(); ++v)
    worst = std::max(worst, to.distance(vertex(from.positions, uint32_t(v))));
  for (size_t t = 0; faces && t < from.triangle_count(); ++t) {
    const V3 a = vertex(from.positions, from.triangles[3 * t]),
             b = vertex(from.positions, from.triangles[3 * t + 1]),
             c = vertex(from.positions, from.triangles[3 * t + 2]);
    const V3 samples[4] = {{(a[0] + b[0] + c[0]) / 3, (a[1] + b[1] + c[1]) / 3, (a[2] + b[2] + c[2]) / 3},
                           {(a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2},
                           {(b[0] + c[0]) / 2, (b[1] + c[1]) / 2, (b[2] + c[2]) / 2},
                           {(c[0] + a[0]) / 2, (c[1] + a[1]) / 2, (c[2] + a[2]) / 2}};
    for (const V3& s : samples) worst = std::max(worst, to.distance(s));
  }
  return worst;
}

/// The vertices a triangle list uses, ascending (sorted, unique), and a vertex's index among
/// them: O(t log t), not O(level 0's vertices), so the many small components of a merged
/// region cost what they hold. Local indices are ascending like the global ones.
struct UsedVertices {
  std::vector<uint32_t> used;
  explicit UsedVertices(const std::vector<uint32_t>& tri) : used(tri) {
    std::sort(used.begin(), used.end());
    used.erase(std::unique(used.begin(), used.end()), used.end());
  }
  uint32_t local(uint32_t v) const {
    return uint32_t(std::lower_bound(used.begin(), used.end(), v) - used.begin());
  }
};

/// The level-0 vertices `tri` uses, ascending (keys stay ascending), as a canonical BrickMesh.
BrickMesh compact(const BrickMesh& l0, const std::vector<uint32_t>& tri) {
  const UsedVertices uv(tri);
  const std::vector<uint32_t>& used = uv.used;
  BrickMesh m;
  m.keys.reserve(used.size());
  for (uint32_t v : used) {
    m.keys.push_back(l0.keys[v]);
    m.positions.insert(m.positions.end(), &l0.positions[3 * v], &l0.positions[3 * v] + 3);
    if (!l0.normals.empty())
      m.normals.insert(m.normals.end(), &l0.normals[3 * v], &l0.normals[3 * v] + 3);
  }
  for (const VertexAttribute& a : l0.attributes) {
    VertexAttribute& o = m.attributes.emplace_back();
    o.name = a.name;
    o.components = a.components;
    for (uint32_t v : used)
      o.values.insert(o.values.end(), &a.values[size_t(a.components) * v],
                      &a.values[size_t(a.components) * v] + a.components);
  }
  std::vector<std::array<uint32_t, 3>> t(tri.size() / 3);
  for (size_t i = 0; i < t.size(); ++i) {
    std::array<uint32_t, 3> x = {uv.local(tri[3 * i]), uv.local(tri[3 * i + 1]), uv.local(tri[3 * i + 2])};
    while (x[0] > x[1] || x[0] > x[2]) x = {x[1], x[2], x[0]};  // smallest first, same winding
    t[i] = x;
  }
  std::sort(t.begin(), t.end());
  m.triangles.reserve(tri.size());
  for (const auto& x : t) m.triangles.insert(m.triangles.end(), x.begin(), x.end());
  return m;
}

/// Triangles of each vertex-connected component, in triangle order; components ordered by
/// their first triangle.
std::vector<std::vector<uint32_t>> components(const std::vector<uint32_t>& tri_in) {
  // Union-find over the vertices `tri_in` uses (local indices, ascending like the global ones,
  // so roots and the component order are the same as over all vertices).
  const UsedVertices uv(tri_in);
  std::vector<uint32_t> tri(tri_in.size());
  for (size_t i = 0; i < tri.size(); ++i) tri[i] = uv.local(tri_in[i]);
  const size_t nv = uv.used.size();
  std::vector<uint32_t> parent(nv);
  for (uint32_t v = 0; v < nv; ++v) parent[v] = v;
  auto find = [&](uint32_t v) {
    while (parent[v] != v) v = parent[v] = parent[parent[v]];
    return v;
  };
  for (size_t t = 0; t < tri.size(); t += 3)
    for (int e = 1; e < 3; ++e) {
      const uint32_t a = find(tri[t]), b = find(tri[t + e]);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  std::vector<uint32_t> slot(nv, UINT32_MAX);
  std::vector<std::vector<uint32_t>> out;
  for (size_t t = 0; t < tri.size(); t += 3) {
    const uint32_t root = find(tri[t]);
    if (slot[root] == UINT32_MAX) {
      slot[root] = uint32_t(out.size());
      out.emplace_back();
    }
    out[slot[root]].insert(out[slot[root]].end(), &tri_in[t], &tri_in[t] + 3);
  }
  return out;
}

/// The directed edges whose reverse no triangle uses (a component's open border), sorted.
std::vector<uint64_t> border_edges(const std::vector<uint32_t>& tri) {
  std::vector<uint64_t> e;
  e.reserve(tri.size());
  for (size_t t = 0; t < tri.size(); t += 3)
    for (int k = 0; k < 3; ++k) e.push_back(uint64_t(tri[t + k]) << 32 | tri[t + (k + 1) % 3]);
  std::sort(e.begin(), e.end());
  std::vector<uint64_t> out;
  for (uint64_t x : e)
    if (!std::binary_search(e.begin(), e.end(), (x << 32) | (x >> 32))) out.push_back(x);
  return out;
}

/// Same border, Euler characteristic and connectivity, no new non-manifold edge or vertex.
bool same_topology(const MeshReport& a, const MeshReport& b) {
  return b.triangles > 0 && b.components == a.components && b.euler == a.euler &&
         b.boundary_edges == a.boundary_edges && b.nonmanifold_edges <= a.nonmanifold_edges &&
         b.inconsistent_orientation_edges <= a.inconsistent_orientation_edges &&
         b.nonmanifold_vertices <= a.nonmanifold_vertices;
}

/// Closed components under this many triangles (droplets a few cells wide) are kept as they
/// are: meshoptimizer may collapse them away whatever the error limit.
constexpr size_t kKeepComponentTriangles = 48;
/// Tries per component and level, each closer to the previous level than the last.
constexpr int kTries = 6;

/// One component (triangles `tri` indexing level 0's vertices; `fine`: the component at level
/// 0, compacted) simplified toward `ratio` of its triangles within meshoptimizer error `error`
/// (world units); unchanged when every try breaks its topology or measures farther than
/// `max_error` from `fine` (kTries tries, each doubling the target and scaling the error by 0.7).
struct Simplified {
  std::vector<uint32_t> tri;
  bool failed = false;  ///< every try broke topology or the error bound (tri unchanged)
};

Simplified simplify_component(const BrickMesh& l0, const std::vector<uint32_t>& tri,
                              const BrickMesh& fine, double ratio, double error,
                              double max_error, double cell, int tries = kTries) {
  // Local vertices, so meshoptimizer's O(vertices) set-up is this component's only.
  std::vector<uint32_t> global;
  std::unordered_map<uint32_t, uint32_t> local;
  std::vector<uint32_t> idx(tri.size());
  std::vector<float> pos;
  for (size_t i = 0; i < tri.size(); ++i) {
    auto [it, fresh] = local.emplace(tri[i], uint32_t(global.size()));
    if (fresh) {
      global.push_back(tri[i]);
      pos.insert(pos.end(), &l0.positions[3 * size_t(tri[i])], &l0.positions[3 * size_t(tri[i])] + 3);
    }
    idx[i] = it->second;
  }
  const MeshReport base = analyze_mesh(pos, idx);
  if (base.boundary_edges == 0 && tri.size() / 3 < kKeepComponentTriangles) return {tri, false};
  // The border must stay these very edges (a neighbour's open edges meet them exactly), and
  // no new edge may join two border vertices: the neighbour could add the same one on its
  // side, and the welded edge would have four triangles. So the ring of triangles touching
  // the border stays as it is and only the rest is simplified, its own border (the ring's
  // inner edge) locked.
  const std::vector<uint64_t> border = border_edges(idx);
  std::vector<bool> on_border(global.size(), false);
  for (uint64_t e : border) on_border[e >> 32] = on_border[e & 0xffffffffu] = true;
  std::vector<uint32_t> ring, inner;
  for (size_t t = 0; t < idx.size(); t += 3) {
    const bool r = on_border[idx[t]] || on_border[idx[t + 1]] || on_border[idx[t + 2]];
    (r ? ring : inner).insert((r ? ring : inner).end(), &idx[t], &idx[t] + 3);
  }
  if (inner.empty()) return {tri, false};
  const float scale = meshopt_simplifyScale(pos.data(), global.size(), 3 * sizeof(float));
  if (!(scale > 0)) return {tri, false};
  std::vector<uint32_t> dest(inner.size());
  double t = ratio * double(tri.size() / 3), e = error;
  for (int attempt = 0; attempt < tries; ++attempt) {
    const double want_inner = std::max(1.0, t - double(ring.size() / 3));
    const size_t want = 3 * size_t(std::llround(want_inner));
    const size_t n = meshopt_simplify(dest.data(), inner.data(), inner.size(), pos.data(),
                                      global.size(), 3 * sizeof(float), want, float(e / scale),
                                      meshopt_SimplifyLockBorder, nullptr);
    if (n == inner.size()) return {tri, false};  // nothing to collapse within the error
    std::vector<uint32_t> cand = ring;
    cand.insert(cand.end(), dest.begin(), dest.begin() + n);
    if (same_topology(base, analyze_mesh(pos, cand)) && border_edges(cand) == border) {
      for (uint32_t& i : cand) i = global[i];
      if (sampled_hausdorff(fine, compact(l0, cand), cell) <= max_error) return {cand, false};
    }
    t = std::min(2 * t, double(tri.size() / 3));
    e *= 0.7;
  }
  return {tri, true};
}

/// Components this large whose simplification fails are split in two (LodSettings::split).
constexpr size_t kSplitTriangles = 2048;
/// Halvings at most (a 4³-brick region of 64-cell bricks reaches about a brick's quarter).
constexpr int kMaxSplitDepth = 10;

/// simplify_component, and where it fails on a large part, the part cut in two at its
/// bounding box's middle across the longest axis (triangles by centroid), each half simplified
/// on its own with its cut border kept (the ring along it too), and so on down: the halves
/// share the cut edges untouched, so the union keeps the topology. `fine_tri` (level-0
/// triangles) is cut by the same plane and each half measured against its own level-0 half
/// (both one-sided distances only grow: conservative), so the union keeps the error bound.
/// Deterministic (positions only).
std::vector<uint32_t> simplify_split(const BrickMesh& l0, const std::vector<uint32_t>& tri,
                                     const std::vector<uint32_t>& fine_tri, const BrickMesh& fine,
                                     double ratio, double error, double max_error, double cell,
                                     int depth) {
  const bool can_split = depth < kMaxSplitDepth && tri.size() / 3 >= kSplitTriangles;
  Simplified r = simplify_component(l0, tri, fine, ratio, error, max_error, cell, can_split ? 2 : kTries);
  if (!r.failed || !can_split) return std::move(r.tri);
  std::array<double, 3> lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
  for (uint32_t v : tri)
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], double(l0.positions[3 * size_t(v) + a]));
      hi[a] = std::max(hi[a], double(l0.positions[3 * size_t(v) + a]));
    }
  int axis = 0;
  for (int a = 1; a < 3; ++a)
    if (hi[a] - lo[a] > hi[axis] - lo[axis]) axis = a;
  const double mid = 0.5 * (lo[axis] + hi[axis]);
  auto cut = [&](const std::vector<uint32_t>& t, std::vector<uint32_t> (&h)[2]) {
    for (size_t i = 0; i < t.size(); i += 3) {
      double c = 0;
      for (int k = 0; k < 3; ++k) c += double(l0.positions[3 * size_t(t[i + k]) + axis]);
      std::vector<uint32_t>& side = h[c / 3 < mid ? 0 : 1];
      side.insert(side.end(), &t[i], &t[i] + 3);
    }
  };
  std::vector<uint32_t> halves[2], fine_halves[2];
  cut(tri, halves);
  cut(fine_tri, fine_halves);
  if (halves[0].empty() || halves[1].empty()) return std::move(r.tri);
  std::vector<uint32_t> out;
  out.reserve(tri.size());
  for (int h = 0; h < 2; ++h) {
    const std::vector<uint32_t> s =
        simplify_split(l0, halves[h], fine_halves[h], compact(l0, fine_halves[h]), ratio, error,
                       max_error, cell, depth + 1);
    out.insert(out.end(), s.begin(), s.end());
  }
  return out;
}

}  // namespace

std::vector<LodLevel> build_lod_levels(const BrickMesh& level0, const LodSettings& s) {
  std::vector<LodLevel> out;
  if (level0.empty() || s.levels <= 0) return out;
  // Each component is simplified on its own (each keeps its topology and cannot vanish).
  std::vector<std::vector<uint32_t>> parts = components(level0.triangles);
  const std::vector<std::vector<uint32_t>> fine_tri = s.split ? parts : std::vector<std::vector<uint32_t>>();
  std::vector<BrickMesh> fine(parts.size());
  for (size_t i = 0; i < parts.size(); ++i) fine[i] = compact(level0, parts[i]);
  double error = s.error_dx * s.dx, max_error = s.max_error_dx * s.dx;
  for (int k = 1; k <= s.levels; ++k) {
    const double ratio = k == 1 ? s.first_ratio : s.ratio;
    if (k > 1) error *= 2, max_error *= 2;
    std::vector<uint32_t> all;
    for (size_t i = 0; i < parts.size(); ++i) {
      parts[i] = s.split ? simplify_split(level0, parts[i], fine_tri[i], fine[i], ratio, error, max_error, s.dx, 0)
                         : simplify_component(level0, parts[i], fine[i], ratio, error, max_error, s.dx).tri;
      all.insert(all.end(), parts[i].begin(), parts[i].end());
    }
    LodLevel& level = out.emplace_back();
    level.mesh = compact(level0, all);
    level.error = sampled_hausdorff(level0, level.mesh, s.dx);
  }
  return out;
}

double sampled_hausdorff(const BrickMesh& fine, const BrickMesh& coarse, double cell) {
  if (fine.empty() && coarse.empty()) return 0;
  if (fine.empty() || coarse.empty()) return INFINITY;
  // The fine mesh's triangles are under a cell wide: its vertices sample it; the coarse one's
  // larger faces are sampled at centroids and edge midpoints too.
  const TriangleGrid gf(fine, cell), gc(coarse, 2 * cell);
  return std::max(one_sided(fine, gc, false), one_sided(coarse, gf));
}

}  // namespace surfstream
