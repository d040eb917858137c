#include "engine/mesh/mesh_topology.h"

#include <algorithm>
#include <bit>
#include <cstring>
#include <numeric>
#include <stdexcept>

namespace surfstream {

namespace {

struct UnionFind {
  std::vector<uint32_t> parent;
  explicit UnionFind(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0u); }
  uint32_t find(uint32_t x) {
    while (parent[x] != x) {
      parent[x] = parent[parent[x]];
      x = parent[x];
    }
    return x;
  }
  void unite(uint32_t a, uint32_t b) {
    a = find(a);
    b = find(b);
    if (a == b) return;
    if (a < b) parent[b] = a; else parent[a] = b;  // smaller index becomes the root
  }
};

/// Compressed rows: row r holds data[start[r] .. start[r+1]).
template <class T>
struct Csr {
  std::vector<uint32_t> start;
  std::vector<T> data;
};

}  // namespace

MeshReport analyze_mesh(std::span<const float> positions, std::span<const uint32_t> triangles) {
  if (positions.size() % 3 != 0 || triangles.size() % 3 != 0)
    throw std::invalid_argument("analyze_mesh: array sizes must be multiples of 3");
  const size_t nv = positions.size() / 3;
  const size_t nt = triangles.size() / 3;
  for (uint32_t i : triangles)
    if (i >= nv) throw std::invalid_argument("analyze_mesh: triangle index out of range");

  MeshReport r;
  r.vertices = nv;
  r.triangles = nt;

  // Valid = three distinct indices. Degenerate = not valid, or exactly zero area.
  std::vector<uint8_t> valid(nt, 0);
  size_t repeated = 0, nvalid = 0;
  for (size_t t = 0; t < nt; ++t) {
    const uint32_t a = triangles[3 * t], b = triangles[3 * t + 1], c = triangles[3 * t + 2];
    if (a == b || b == c || a == c) {
      ++repeated;
      continue;
    }
    valid[t] = 1;
    ++nvalid;
    double u[3], v[3];
    for (int k = 0; k < 3; ++k) {
      u[k] = double(positions[3 * b + k]) - double(positions[3 * a + k]);
      v[k] = double(positions[3 * c + k]) - double(positions[3 * a + k]);
    }
    const double cx = u[1] * v[2] - u[2] * v[1], cy = u[2] * v[0] - u[0] * v[2],
                 cz = u[0] * v[1] - u[1] * v[0];
    if (cx == 0.0 && cy == 0.0 && cz == 0.0) ++r.degenerate_triangles;
  }
  r.degenerate_triangles += repeated;

  // Components: union vertices of valid triangles.
  UnionFind uf(nv);
  std::vector<uint8_t> referenced(nv, 0);
  for (size_t t = 0; t < nt; ++t) {
    if (!valid[t]) continue;
    const uint32_t a = triangles[3 * t], b = triangles[3 * t + 1], c = triangles[3 * t + 2];
    uf.unite(a, b);
    uf.unite(a, c);
    referenced[a] = referenced[b] = referenced[c] = 1;
  }
  std::vector<uint32_t> comp_of(nv, UINT32_MAX);
  std::vector<uint32_t> root_comp(nv, UINT32_MAX);
  size_t nref = 0;
  for (size_t v = 0; v < nv; ++v) {
    if (!referenced[v]) continue;
    ++nref;
    const uint32_t root = uf.find(uint32_t(v));
    if (root_comp[root] == UINT32_MAX) root_comp[root] = uint32_t(r.components++);
    comp_of[v] = root_comp[root];
  }
  r.unreferenced_vertices = nv - nref;
  std::vector<int64_t> cv(r.components, 0), ce(r.components, 0), cf(r.components, 0);
  std::vector<uint8_t> cbad(r.components, 0);
  for (size_t v = 0; v < nv; ++v)
    if (referenced[v]) ++cv[comp_of[v]];
  for (size_t t = 0; t < nt; ++t) {
    const uint32_t a = triangles[3 * t];
    if (valid[t]) ++cf[comp_of[a]];
    else if (referenced[a]) cbad[comp_of[a]] = 1;
  }

  // Half-edges bucketed by their smaller endpoint: entry = other << 1 | (stored reversed).
  Csr<uint64_t> he;
  he.start.assign(nv + 1, 0);
  for (size_t t = 0; t < nt; ++t) {
    if (!valid[t]) continue;
    for (int k = 0; k < 3; ++k) {
      const uint32_t a = triangles[3 * t + k], b = triangles[3 * t + (k + 1) % 3];
      ++he.start[std::min(a, b) + 1];
    }
  }
  for (size_t v = 0; v < nv; ++v) he.start[v + 1] += he.start[v];
  he.data.resize(he.start[nv]);
  {
    std::vector<uint32_t> fill(he.start.begin(), he.start.end() - 1);
    for (size_t t = 0; t < nt; ++t) {
      if (!valid[t]) continue;
      for (int k = 0; k < 3; ++k) {
        const uint32_t a = triangles[3 * t + k], b = triangles[3 * t + (k + 1) % 3];
        const uint32_t lo = std::min(a, b), hi = std::max(a, b);
        he.data[fill[lo]++] = (uint64_t(hi) << 1) | uint64_t(a > b);
      }
    }
  }
  for (size_t v = 0; v < nv; ++v) {
    auto first = he.data.begin() + he.start[v], last = he.data.begin() + he.start[v + 1];
    std::sort(first, last);
    for (auto it = first; it != last;) {
      const uint64_t other = *it >> 1;
      size_t n = 0, reversed = 0;
      for (; it != last && (*it >> 1) == other; ++it) {
        ++n;
        reversed += (*it & 1);
      }
      ++r.edges;
      const uint32_t c = comp_of[v];
      ++ce[c];
      if (n == 1) {
        ++r.boundary_edges;
        cbad[c] = 1;
      } else if (n >= 3) {
        ++r.nonmanifold_edges;
        cbad[c] = 1;
      } else if (reversed != 1) {
        ++r.inconsistent_orientation_edges;
        cbad[c] = 1;
      }
    }
  }
  he.data.clear();
  he.data.shrink_to_fit();

  // Fans: per vertex, incident triangles joined through shared edges at that vertex.
  Csr<uint32_t> vt;
  vt.start.assign(nv + 1, 0);
  for (size_t t = 0; t < nt; ++t)
    if (valid[t])
      for (int k = 0; k < 3; ++k) ++vt.start[triangles[3 * t + k] + 1];
  for (size_t v = 0; v < nv; ++v) vt.start[v + 1] += vt.start[v];
  vt.data.resize(vt.start[nv]);
  {
    std::vector<uint32_t> fill(vt.start.begin(), vt.start.end() - 1);
    for (size_t t = 0; t < nt; ++t)
      if (valid[t])
        for (int k = 0; k < 3; ++k) vt.data[fill[triangles[3 * t + k]]++] = uint32_t(t);
  }
  std::vector<uint64_t> link;  // neighbour << 32 | local triangle slot
  std::vector<uint32_t> local_parent;
  for (size_t v = 0; v < nv; ++v) {
    const uint32_t b = vt.start[v], e = vt.start[v + 1], k = e - b;
    if (k <= 1) continue;
    link.clear();
    local_parent.resize(k);
    for (uint32_t s = 0; s < k; ++s) {
      local_parent[s] = s;
      const uint32_t t = vt.data[b + s];
      for (int c = 0; c < 3; ++c) {
        const uint32_t w = triangles[3 * t + c];
        if (w != v) link.push_back((uint64_t(w) << 32) | s);
      }
    }
    std::sort(link.begin(), link.end());
    auto find = [&](uint32_t x) {
      while (local_parent[x] != x) x = local_parent[x] = local_parent[local_parent[x]];
      return x;
    };
    uint32_t fans = k;
    for (size_t i = 1; i < link.size(); ++i) {
      if ((link[i] >> 32) != (link[i - 1] >> 32)) continue;
      const uint32_t x = find(uint32_t(link[i - 1])), y = find(uint32_t(link[i]));
      if (x != y) {
        local_parent[std::max(x, y)] = std::min(x, y);
        --fans;
      }
    }
    if (fans > 1) {
      ++r.nonmanifold_vertices;
      cbad[comp_of[v]] = 1;
    }
  }

  // Signed volume relative to the first vertex (exact for closed meshes, better conditioned).
  double ref[3] = {0, 0, 0};
  if (nv > 0)
    for (int k = 0; k < 3; ++k) ref[k] = positions[k];
  double vol6 = 0.0;
  for (size_t t = 0; t < nt; ++t) {
    if (!valid[t]) continue;
    double p[3][3];
    for (int c = 0; c < 3; ++c)
      for (int k = 0; k < 3; ++k) p[c][k] = double(positions[3 * triangles[3 * t + c] + k]) - ref[k];
    vol6 += p[0][0] * (p[1][1] * p[2][2] - p[1][2] * p[2][1]) -
            p[0][1] * (p[1][0] * p[2][2] - p[1][2] * p[2][0]) +
            p[0][2] * (p[1][0] * p[2][1] - p[1][1] * p[2][0]);
  }
  r.volume = vol6 / 6.0;

  r.euler = int64_t(nref) - int64_t(r.edges) + int64_t(nvalid);
  r.closed_manifold = nvalid > 0 && repeated == 0 && r.boundary_edges == 0 &&
                      r.nonmanifold_edges == 0 && r.inconsistent_orientation_edges == 0 &&
                      r.nonmanifold_vertices == 0;
  r.component_euler.resize(r.components);
  r.component_closed.resize(r.components);
  for (size_t c = 0; c < r.components; ++c) {
    r.component_euler[c] = cv[c] - ce[c] + cf[c];
    r.component_closed[c] = !cbad[c];
  }
  return r;
}

WeldResult weld_by_position(std::span<const float> positions, std::span<const uint32_t> triangles,
                            std::span<const float> normals, bool drop_collapsed) {
  if (positions.size() % 3 != 0 || triangles.size() % 3 != 0)
    throw std::invalid_argument("weld_by_position: array sizes must be multiples of 3");
  const size_t nv = positions.size() / 3;
  if (!normals.empty() && normals.size() != positions.size())
    throw std::invalid_argument("weld_by_position: normals must match positions");
  if (nv >= UINT32_MAX) throw std::invalid_argument("weld_by_position: too many vertices");
  for (uint32_t i : triangles)
    if (i >= nv) throw std::invalid_argument("weld_by_position: triangle index out of range");

  struct Key {
    uint32_t x, y, z, idx;
  };
  auto bits = [](float f) {
    uint32_t u = std::bit_cast<uint32_t>(f);
    return u == 0x80000000u ? 0u : u;  // -0 -> +0
  };
  std::vector<Key> keys(nv);
  for (size_t v = 0; v < nv; ++v)
    keys[v] = {bits(positions[3 * v]), bits(positions[3 * v + 1]), bits(positions[3 * v + 2]),
               uint32_t(v)};
  std::sort(keys.begin(), keys.end(), [](const Key& a, const Key& b) {
    if (a.x != b.x) return a.x < b.x;
    if (a.y != b.y) return a.y < b.y;
    if (a.z != b.z) return a.z < b.z;
    return a.idx < b.idx;
  });

  WeldResult w;
  w.remap.resize(nv);
  w.positions.reserve(nv * 3);
  if (!normals.empty()) w.normals.reserve(nv * 3);
  uint32_t next = 0;
  for (size_t i = 0; i < nv; ++i) {
    const Key& k = keys[i];
    const bool fresh = i == 0 || k.x != keys[i - 1].x || k.y != keys[i - 1].y ||
                       k.z != keys[i - 1].z;
    if (fresh) {
      for (uint32_t u : {k.x, k.y, k.z}) w.positions.push_back(std::bit_cast<float>(u));
      if (!normals.empty())
        for (int c = 0; c < 3; ++c) w.normals.push_back(normals[3 * size_t(k.idx) + c]);
      ++next;
    }
    w.remap[k.idx] = next - 1;
  }
  w.positions.shrink_to_fit();
  w.normals.shrink_to_fit();

  w.triangles.reserve(triangles.size());
  for (size_t t = 0; t < triangles.size(); t += 3) {
    const uint32_t a = w.remap[triangles[t]], b = w.remap[triangles[t + 1]],
                   c = w.remap[triangles[t + 2]];
    if (drop_collapsed && (a == b || b == c || a == c)) {
      ++w.dropped_triangles;
      continue;
    }
    w.triangles.insert(w.triangles.end(), {a, b, c});
  }
  return w;
}

}  // namespace surfstream
