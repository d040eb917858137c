// vdb_boundary.h — a solid boundary (engine/node_stages/solid_boundary.h) from an OpenVDB
// FloatGrid level set of the solids, negative inside: the distance is the grid trilinearly
// sampled in world space (thread-safe reads of a shared, immutable tree), clamped to the
// background beyond the band; the gradient is central differences of that at ½ voxel.
// The only OpenVDB TU of the boundary (its headers are slow). Cost: O(1) per sample.
#pragma once
#include <string>

#include "engine/node_stages/solid_boundary.h"

namespace surfstream {

/// Loads the level set at `path` (the first FloatGrid, or the one named "surface" / "solid").
/// Throws Error(Stage::input) with one line for a missing or damaged file, a file without a
/// float grid, or a grid that is not a level set (GRID_LEVEL_SET class), and Error(Stage::
/// settings) when the build has no OpenVDB.
SolidBoundary load_vdb_boundary(const std::string& path);

}  // namespace surfstream
