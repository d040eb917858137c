// mesh_topology.h — topology report (edges, manifoldness, Euler characteristic, volume) and
// exact-position welding for an indexed triangle mesh given as flat float/uint32 arrays.
// Limits: O((V + T) log) time (sorts), ~48 bytes per triangle scratch; no geometric tolerance.
#pragma once
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

namespace surfstream {

struct MeshReport {
  size_t vertices = 0;                        ///< positions.size()/3 (referenced or not)
  size_t unreferenced_vertices = 0;           ///< vertices used by no valid triangle
  size_t triangles = 0;
  size_t edges = 0;                           ///< distinct undirected edges of valid triangles
  size_t boundary_edges = 0;                  ///< edges with exactly 1 incident triangle
  size_t nonmanifold_edges = 0;               ///< edges with 3 or more incident triangles
  size_t inconsistent_orientation_edges = 0;  ///< 2 incident triangles using the same direction
  size_t nonmanifold_vertices = 0;            ///< incident triangles form 2+ fans (e.g. bowtie)
  size_t degenerate_triangles = 0;  ///< repeated index (excluded from topology) or zero area
  size_t components = 0;            ///< vertex-connected triangle components
  int64_t euler = 0;                ///< V_referenced − E + F_valid
  bool closed_manifold = false;     ///< ≥1 triangle, every edge 2 opposite uses, single fans,
                                    ///< no repeated-index triangles
  double volume = 0.0;              ///< signed; positive for outward (CCW-from-outside) faces
  std::vector<int64_t> component_euler;  ///< per component, ordered by smallest vertex index
  std::vector<bool> component_closed;    ///< per component: closed manifold
};

/// positions: 3 floats per vertex; triangles: 3 indices per triangle (all < vertex count,
/// else std::invalid_argument). Zero-area triangles with distinct indices count as degenerate
/// but take part in the topology; repeated-index triangles are counted and skipped.
MeshReport analyze_mesh(std::span<const float> positions, std::span<const uint32_t> triangles);

struct WeldResult {
  std::vector<float> positions;     ///< unique positions, sorted by (x, y, z) bit pattern
  std::vector<float> normals;       ///< empty, or the normal of each group's first occurrence
  std::vector<uint32_t> triangles;  ///< remapped triangles (input order, collapsed ones dropped)
  std::vector<uint32_t> remap;      ///< old vertex index -> new vertex index
  size_t dropped_triangles = 0;     ///< triangles that collapsed to a repeated index
};

/// Merges vertices whose float xyz are bit-identical (−0 is treated as +0). Output order is
/// deterministic: vertices sorted by the (x, y, z) bit patterns (as unsigned integers).
/// normals: empty, or 3 floats per input vertex. When drop_collapsed, triangles whose indices
/// become repeated after welding (zero-length edges) are removed.
WeldResult weld_by_position(std::span<const float> positions, std::span<const uint32_t> triangles,
                            std::span<const float> normals = {}, bool drop_collapsed = true);

}  // namespace surfstream
