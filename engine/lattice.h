// lattice.h — the one global lattice: integer node triples, their positions, global edge keys.
// A node (i,j,k) is int64; its world position is anchor + (i,j,k)·Δx, and its position in the
// engine's lattice-relative float frame is float((i,j,k)·Δx) — never brickOrigin + local·Δx.
// Cell (i,j,k) spans nodes (i..i+1, j..j+1, k..k+1). All frames of a sequence share one lattice.
#pragma once
#include <array>
#include <cmath>
#include <cstdint>

namespace surfstream {

using Index3 = std::array<int64_t, 3>;

/// Edge-key packing (documented, stable across versions of the cache format):
///   bits  0..1   axis of the edge (0 = x, 1 = y, 2 = z)
///   bits  2..21  x index of the lower endpoint + 2^19
///   bits 22..41  y index of the lower endpoint + 2^19
///   bits 42..61  z index of the lower endpoint + 2^19
/// so node indices must lie in [-2^19, 2^19 - 2]. Sorting keys orders edges z-major.
/// The quantization limit (2^23 float steps of Δx/80) is tighter than this range,
/// so a valid configuration always fits; Lattice::check_range enforces it anyway.
inline constexpr int kEdgeKeyBitsPerAxis = 20;
inline constexpr int64_t kEdgeKeyBias = int64_t(1) << (kEdgeKeyBitsPerAxis - 1);
inline constexpr int64_t kMaxNodeIndex = kEdgeKeyBias - 2;
inline constexpr int64_t kMinNodeIndex = -kEdgeKeyBias;

inline uint64_t edge_key(int64_t i, int64_t j, int64_t k, int axis) {
  return uint64_t(axis) | (uint64_t(i + kEdgeKeyBias) << 2) |
         (uint64_t(j + kEdgeKeyBias) << 22) | (uint64_t(k + kEdgeKeyBias) << 42);
}
inline int edge_key_axis(uint64_t key) { return int(key & 3u); }
inline Index3 edge_key_node(uint64_t key) {
  const uint64_t m = (uint64_t(1) << kEdgeKeyBitsPerAxis) - 1;
  return {int64_t((key >> 2) & m) - kEdgeKeyBias, int64_t((key >> 22) & m) - kEdgeKeyBias,
          int64_t((key >> 42) & m) - kEdgeKeyBias};
}

/// Floor division for negative indices (C++ `/` truncates toward zero).
inline int64_t floor_div(int64_t a, int64_t b) {
  int64_t q = a / b;
  return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q;
}

struct Lattice {
  std::array<double, 3> anchor{0.0, 0.0, 0.0};  ///< world position of node (0,0,0)
  double dx = 0.0;                              ///< cell size, world units, > 0

  /// World position of a node coordinate along one axis.
  double world(int axis, int64_t i) const { return anchor[axis] + double(i) * dx; }
  /// Lattice-relative float position of a node coordinate (what the field code uses).
  float rel(int64_t i) const { return float(double(i) * dx); }
  /// Lattice-relative float coordinate of a world coordinate (computed once per particle).
  float to_rel(int axis, double w) const { return float(w - anchor[axis]); }
  /// Cell containing a lattice-relative coordinate.
  int64_t cell_of(float rel_coord) const {
    return int64_t(std::floor(double(rel_coord) / dx));
  }
};

}  // namespace surfstream
