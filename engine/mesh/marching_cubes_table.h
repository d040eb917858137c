// marching_cubes_table.h — the 256-case marching cubes triangulation, generated, not typed in.
// Lorensen & Cline 1987 cases, made topologically consistent by a face rule that depends only
// on the face's four corner signs (inside corners of an ambiguous face are kept separate), so
// two cells sharing a face always cut it the same way; loops are fanned without a diagonal on
// a cube face, and oriented outward. Cost: built once at start-up (microseconds).
#pragma once
#include <array>
#include <cstdint>

namespace surfstream::mc {

/// Cube corner c has offset (c & 1, (c >> 1) & 1, (c >> 2) & 1). Case bit c is set when corner
/// c is inside (field value strictly below iso).
/// Edge e joins corners kEdgeCorner[e][0] (lower) and kEdgeCorner[e][1] = lower + axis bit.
struct EdgeDef {
  int axis;        ///< 0 = x, 1 = y, 2 = z
  int lower;       ///< the lower-index corner
};

struct CaseTable {
  /// Triangles per case as edge indices, 3 per triangle, at most 5 triangles.
  std::array<std::array<int8_t, 16>, 256> tri{};
  std::array<uint8_t, 256> count{};  ///< triangles per case
  std::array<EdgeDef, 12> edge{};
};

/// The table (generated on first use, thread-safe).
const CaseTable& case_table();

}  // namespace surfstream::mc
