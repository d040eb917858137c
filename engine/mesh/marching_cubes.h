// marching_cubes.h — the owned cells' iso-surface of a node grid, with globally keyed vertices.
// Lorensen & Cline 1987 with the consistent generated table (marching_cubes_table.h); inside is
// strictly phi < iso; a vertex lies on a lattice edge at t = (iso − φa)/(φb − φa) from the
// lower-index endpoint a, clamped to [ε, 1 − ε] so that distinct vertices never quantize
// together. Cost: O(owned cells) (4 node reads per cell) plus one radix sort of the triangle corners
// by edge, which numbers the vertices; the buffers are per thread, reused across bricks.
#pragma once
#include <span>

#include "engine/brick_plan.h"
#include "engine/mesh/brick_mesh.h"

namespace surfstream {

struct MeshingSettings {
  /// Iso value of the field; inside is φ < iso. Units: those of the field.
  float iso = 0.0f;
  /// ε, the smallest crossing parameter along an edge, as a fraction of Δx. Jobs use
  /// kMinEdgeFraction (quantization.h), which is this default, 1/64 — 1.25 steps of the
  /// Δx/80 grid, which holds the lattice planes exactly: two raw vertices on distinct edges,
  /// ≥ ε from the node they share, never quantize together, so welding decoded chunks by exact
  /// position can never merge them. Range (0, 0.25).
  double min_edge_fraction = 1.0 / 64.0;
};

/// Meshes cells [cell_lo, cell_lo + cell_count) of the node grid `phi` (x fastest, over
/// `box`, which must contain every corner of those cells). Writes `out` in canonical order:
/// vertices ascending by global edge key, triangles in z-major cell order. out is cleared.
void march_cubes(const Lattice& lattice, const NodeBox& box, std::span<const float> phi,
                 const Index3& cell_lo, const Index3& cell_count, const MeshingSettings& settings,
                 BrickMesh& out);

}  // namespace surfstream
