// Marching cubes over a brick's owned cells. See marching_cubes.h.
#include "engine/mesh/marching_cubes.h"

#include <algorithm>
#include <cassert>
#include <vector>

#include "engine/mesh/marching_cubes_table.h"
#include "engine/radix_sort.h"

namespace surfstream {

void march_cubes(const Lattice& lattice, const NodeBox& box, std::span<const float> phi,
                 const Index3& cell_lo, const Index3& cell_count, const MeshingSettings& settings,
                 BrickMesh& out) {
  out.clear();
  const mc::CaseTable& table = mc::case_table();
  const int64_t nx = box.size(0), ny = box.size(1), nz = box.size(2);
  assert(int64_t(phi.size()) == nx * ny * nz);
  for (int a = 0; a < 3; ++a) {
    assert(cell_lo[a] >= box.lo[a] && cell_lo[a] + cell_count[a] <= box.hi[a]);
    (void)a;
  }
  const float iso = settings.iso;
  const int64_t sx = 1, sy = nx, sz = nx * ny;
  const int64_t corner_offset[8] = {0, sx, sy, sx + sy, sz, sz + sx, sz + sy, sz + sx + sy};
  // Local edge id = node index * 3 + axis; ascending local ids are ascending global keys,
  // because both order (z, y, x, axis) lexicographically.
  const mc::EdgeDef* edef = table.edge.data();
  int64_t edge_offset[12];
  for (int e = 0; e < 12; ++e) edge_offset[e] = corner_offset[edef[e].lower] * 3 + edef[e].axis;

  // Per-thread buffers, reused brick after brick (no allocation once they have grown).
  thread_local std::vector<int64_t> tri_edges;  // local edge ids, 3 per triangle
  thread_local std::vector<uint64_t> pairs;
  thread_local std::vector<int64_t> edges;
  tri_edges.clear();
  const int64_t ox = cell_lo[0] - box.lo[0], oy = cell_lo[1] - box.lo[1],
                oz = cell_lo[2] - box.lo[2];
  const float* f = phi.data();
  // The 4 corners of a cell's x-face at node n: bits 0, 2, 4, 6 (corners 0, 2, 4, 6 are the
  // lower-x face, 1, 3, 5, 7 the same positions at x + 1), so a cell's case is its lower
  // face's bits | its upper face's bits << 1, and the upper face is the next cell's lower one.
  auto face = [&](int64_t n) {
    return int(f[n] < iso) | int(f[n + sy] < iso) << 2 | int(f[n + sz] < iso) << 4 |
           int(f[n + sy + sz] < iso) << 6;
  };
  for (int64_t k = 0; k < cell_count[2]; ++k)
    for (int64_t j = 0; j < cell_count[1]; ++j) {
      const int64_t row = (oz + k) * sz + (oy + j) * sy + ox;
      int lower = face(row);
      for (int64_t i = 0; i < cell_count[0]; ++i) {
        const int64_t n0 = row + i;
        const int upper = face(n0 + sx);
        const int cs = lower | upper << 1;
        lower = upper;
        if (cs == 0 || cs == 255) continue;
        const int8_t* tri = table.tri[cs].data();
        for (int t = 0; t < 3 * table.count[cs]; ++t)
          tri_edges.push_back(n0 * 3 + edge_offset[tri[t]]);
      }
    }
  if (tri_edges.empty()) return;

  // One sort of (local edge id, corner slot) pairs numbers the vertices in ascending edge
  // order and points every triangle corner at its vertex, without a search per corner.
  const size_t corners = tri_edges.size();
  int slot_bits = 1, edge_bits = 1;
  while ((size_t(1) << slot_bits) <= corners) ++slot_bits;
  while ((uint64_t(1) << edge_bits) <= uint64_t(nx * ny * nz) * 3) ++edge_bits;
  edges.clear();
  out.triangles.resize(corners);
  if (slot_bits + edge_bits <= 64) {
    const uint64_t slot_mask = (uint64_t(1) << slot_bits) - 1;
    pairs.resize(corners);
    for (size_t c = 0; c < corners; ++c)
      pairs[c] = (uint64_t(tri_edges[c]) << slot_bits) | uint64_t(c);
    // Pairs are built in ascending slot order, so a stable sort by the edge bits alone is
    // std::sort's order; tri_edges (not read again on this path) is the scratch.
    static_assert(sizeof(int64_t) == sizeof(uint64_t));
    radix_sort_bits(pairs.data(), reinterpret_cast<uint64_t*>(tri_edges.data()), corners,
                    slot_bits, slot_bits + edge_bits, [](uint64_t v) { return v; });
    edges.reserve(corners / 4 + 16);
    for (size_t c = 0; c < corners; ++c) {
      const int64_t e = int64_t(pairs[c] >> slot_bits);
      if (edges.empty() || edges.back() != e) edges.push_back(e);
      out.triangles[pairs[c] & slot_mask] = uint32_t(edges.size() - 1);
    }
  } else {  // enormous boxes: sort the ids, then search each corner
    edges.assign(tri_edges.begin(), tri_edges.end());
    std::sort(edges.begin(), edges.end());
    edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
    for (size_t c = 0; c < corners; ++c)
      out.triangles[c] = uint32_t(std::lower_bound(edges.begin(), edges.end(), tri_edges[c]) -
                                  edges.begin());
  }

  const double eps = settings.min_edge_fraction;
  out.keys.resize(edges.size());
  out.positions.resize(edges.size() * 3);
  for (size_t v = 0; v < edges.size(); ++v) {
    const int64_t node = edges[v] / 3;
    const int axis = int(edges[v] % 3);
    const int64_t li = node % nx, lj = (node / nx) % ny, lk = node / (nx * ny);
    const Index3 g{box.lo[0] + li, box.lo[1] + lj, box.lo[2] + lk};
    const float fa = phi[node];
    const float fb = phi[node + (axis == 0 ? sx : axis == 1 ? sy : sz)];
    double t = (double(iso) - double(fa)) / (double(fb) - double(fa));
    t = std::clamp(t, eps, 1.0 - eps);
    out.keys[v] = edge_key(g[0], g[1], g[2], axis);
    for (int a = 0; a < 3; ++a) {
      double w = lattice.world(a, g[a]);
      if (a == axis) w += t * lattice.dx;
      out.positions[3 * v + a] = float(w);
    }
  }
  // A rare huge brick does not pin its buffers for the rest of the run (budgeted bricks keep
  // them well below this: ~30k triangles, 0.7 MB per buffer).
  constexpr size_t kKeep = size_t(1) << 20;
  if (tri_edges.capacity() > kKeep || pairs.capacity() > kKeep || edges.capacity() > kKeep) {
    std::vector<int64_t>().swap(tri_edges);
    std::vector<uint64_t>().swap(pairs);
    std::vector<int64_t>().swap(edges);
  }
}

}  // namespace surfstream
