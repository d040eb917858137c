// vertex_adjacency.h — compressed (CSR) per-vertex neighbour lists of an indexed triangle mesh:
// the 1-ring (vertices sharing a triangle with v, ascending, without v) and the incident
// triangles, plus breadth-first rings around a set of seed vertices. Shared by mesh smoothing
// (mesh_smoothing.h), area-weighted normals and normal smoothing (vertex_normals.h), which the
// mesh-smoothing pass (mesh_smoothing_pass.h) builds once per local mesh.
// Cost: O(V + T) memory (4 bytes per entry), O(T log d) time (d: vertex degree).
#pragma once
#include <cstdint>
#include <span>
#include <vector>

namespace surfstream {

/// CSR lists: the entries of vertex v are items[first[v] .. first[v + 1]).
struct VertexLists {
  std::vector<uint32_t> first;  ///< vertex count + 1 offsets
  std::vector<uint32_t> items;
  uint32_t begin(size_t v) const { return first[v]; }
  uint32_t end(size_t v) const { return first[v + 1]; }
  size_t vertices() const { return first.empty() ? 0 : first.size() - 1; }
};

/// out = the 1-ring of every vertex: distinct neighbours in ascending index order, v itself
/// excluded. triangles: 3 indices < nv per triangle.
void build_vertex_neighbours(size_t nv, std::span<const uint32_t> triangles, VertexLists& out);

/// out = the triangles incident to every vertex (triangle indices, ascending).
void build_vertex_triangles(size_t nv, std::span<const uint32_t> triangles, VertexLists& out);

/// Breadth-first rings over `nbr` from the seeds (seed[v] != 0; empty = every vertex):
/// order lists the seeds (ascending) and then each ring's vertices; ring_end[d] is the number of
/// entries of order within d rings, for d = 0..max_rings. dist[v] = ring of v, or UINT32_MAX
/// beyond max_rings.
struct VertexRings {
  std::vector<uint32_t> order, dist;
  std::vector<size_t> ring_end;
};
void build_vertex_rings(const VertexLists& nbr, std::span<const uint8_t> seed, int max_rings,
                        VertexRings& out);

}  // namespace surfstream
