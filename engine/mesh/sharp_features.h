// sharp_features.h — Extended Marching Cubes (Kobbelt, Botsch, Schwanecke, Seidel 2001).
// Per cell, the first MC polygon whose edge normals (grid, or batched analytic) spread beyond
// the angle gets a feature vertex at the QEF minimiser (SVD, rank 2 on edges, 3 at corners,
// about the mass point), clamped to [ε, 1 − ε]·Δx inside the cell, keyed edge_key(cell, 3); the
// polygon is fanned around it, and a fan edge between two feature polygons is flipped (each cell
// emits its half, decided from both cells' nodes alone: bricked == monolithic bit for bit).
// Needs 2 nodes of halo beyond the owned cells (the neighbour ring and its gradient stencil).
// Cost: plain MC (node signs once per node) plus each non-empty cell evaluated once (+ one
// batched gradient call).
#pragma once
#include <functional>
#include <span>

#include "engine/mesh/marching_cubes.h"
#include "engine/node_stages/solid_boundary.h"

namespace surfstream {

/// Key axis of a feature vertex: edge_key(i, j, k, kFeatureAxis) for cell (i, j, k).
inline constexpr int kFeatureAxis = 3;
inline bool is_feature_key(uint64_t key) { return edge_key_axis(key) == kFeatureAxis; }

struct SharpFeatureSettings {
  /// θ_sharp in degrees; a polygon whose edge normals spread more is a feature. 0 = off.
  double angle_deg = 0.0;
  /// Value of nodes outside the box (the field's outside_value).
  float outside = 1.0f;
  /// Field gradient at a world position (g unnormalised; false = use the grid's). May be empty:
  /// central differences of the node grid, linearly interpolated along the edge.
  std::function<bool(const double world[3], double g[3])> gradient;
  /// Batched analytic unit gradients (FieldMethod::vertex_normals): called once per brick with
  /// the edge crossings (3 floats each, world) of the candidate cells — owned cells and their
  /// face neighbours whose grid normals spread beyond θ_sharp/2 — writing unit normals, or
  /// (0,0,0) where degenerate (the grid's then). The same point must give the same bits in
  /// every brick. With a solid, used only on edges whose nodes the extension left unchanged.
  /// May be empty (grid gradients).
  std::function<void(std::span<const float> world, std::span<float> normals)> gradients;
  /// The continuous field at a world position. May be empty: crossings interpolate the two
  /// node values linearly (as marching_cubes does); given, they are found by safeguarded
  /// regula falsi on it (KBSS01's exact crossings), the node signs still deciding the case.
  std::function<double(const double world[3])> value;
  /// A solid boundary (solid_boundary.h): the node values are the extended fluid field φ, the
  /// mesher cuts it, ψ = max(φ, iso − k·s); crossings by regula falsi on max(trilinear φ,
  /// iso − k·s), normals the solid's where its term is the larger. May be null.
  const SolidBoundary* solid = nullptr;
};

/// Node halo the sharp-feature extraction adds beyond the owned cells' corners.
inline constexpr int kSharpFeatureNodeHalo = 2;

/// march_cubes with Extended Marching Cubes (same canonical order: vertices ascending by key,
/// triangles in z-major cell order). `box` must hold the owned cells' corners plus
/// kSharpFeatureNodeHalo nodes (values beyond it read as settings.outside).
void march_cubes_sharp(const Lattice& lattice, const NodeBox& box, std::span<const float> phi,
                       const Index3& cell_lo, const Index3& cell_count,
                       const MeshingSettings& settings, const SharpFeatureSettings& sharp,
                       BrickMesh& out);

/// Number of feature vertices in a mesh (keys with kFeatureAxis).
size_t count_feature_vertices(const BrickMesh& mesh);

}  // namespace surfstream
