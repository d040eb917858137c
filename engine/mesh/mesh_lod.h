// mesh_lod.h — coarser levels of one brick mesh (meshoptimizer 0.18 meshopt_simplify with
// meshopt_SimplifyLockBorder) and their measured, sampled Hausdorff distance to level 0.
// Invariants: a level's vertices are a subset of level 0's (positions, keys, normals and
// attributes copied, never moved), the brick's open border (its brick-face vertices and edges)
// is kept exactly, so any level welds with any level of a neighbour; canonical order as
// BrickMesh; deterministic. Per component: the ring touching the border is kept; a result that
// breaks topology or measures past max_error_dx is retried less aggressively, else kept as it
// was. Docs: docs/export.md. Cost: O(T log T) per level, ~7 µs per level-0 triangle (3 levels).
#pragma once
#include <cstddef>
#include <vector>

#include "engine/mesh/brick_mesh.h"

namespace surfstream {

struct LodSettings {
  int levels = 0;             ///< coarser levels wanted (1..kMaxLodLevels)
  double dx = 1;              ///< lattice cell size Δx, world units
  double first_ratio = 0.05;  ///< level 1's triangle target, fraction of level 0
  double ratio = 0.5;         ///< each further level's target, fraction of the previous
  double error_dx = 0.15;     ///< level 1's meshopt error budget in Δx, doubled per level
  /// A component whose simplification measures farther than this from level 0 (Δx; doubled
  /// per level) is retried closer to the previous level, finally kept as it was.
  double max_error_dx = 0.5;
  /// A large component whose tries all fail is cut in two and each half simplified on its own
  /// (recursively; the cuts kept like a border): merged regions (--lod-region) are few large
  /// components, where one failing spot would keep the whole region. Off: per-brick bytes.
  bool split = false;
};

inline constexpr int kMaxLodLevels = 8;

struct LodLevel {
  BrickMesh mesh;
  double error = 0;  ///< measured two-sided sampled Hausdorff distance to level 0, world units
};

/// Levels 1..s.levels of `level0` (a canonical, non-empty BrickMesh). Level k is simplified
/// from level k−1; a level that cannot simplify further repeats the previous one.
std::vector<LodLevel> build_lod_levels(const BrickMesh& level0, const LodSettings& s);

/// Two-sided sampled Hausdorff distance (world units) between the surfaces of `fine` (level 0:
/// triangles under a cell wide) and `coarse`: every vertex of fine, and every vertex, triangle
/// centroid and edge midpoint of coarse, to the other's nearest triangle point. `cell` sizes
/// the search grids (Δx). 0 for two empty meshes, infinity when exactly one is empty.
double sampled_hausdorff(const BrickMesh& fine, const BrickMesh& coarse, double cell);

}  // namespace surfstream
