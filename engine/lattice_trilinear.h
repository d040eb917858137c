// lattice_trilinear.h — trilinear interpolation of node values on the global lattice, one
// arithmetic order for every caller (sharp_features, solid_boundary) so their bits agree.
#pragma once
#include <cmath>
#include <cstdint>

#include "engine/lattice.h"

namespace surfstream {

/// Trilinear interpolation of node values at a world position, in global lattice units (the
/// same bits in every brick): y = (w − anchor)/Δx per axis, corner weights multiplied in x, y, z
/// order and summed over the corners q = 0..7 (bit a of q: +1 along axis a). node(i, j, k)
/// returns a node's value (global indices) as double.
template <class Node>
double trilinear_nodes(const Lattice& lattice, const double w[3], const Node& node) {
  double f[3];
  int64_t c[3];
  for (int a = 0; a < 3; ++a) {
    const double y = (w[a] - lattice.anchor[a]) / lattice.dx, cy = std::floor(y);
    f[a] = y - cy;
    c[a] = int64_t(cy);
  }
  double v = 0.0;
  for (int q = 0; q < 8; ++q) {
    const double wt = (q & 1 ? f[0] : 1 - f[0]) * (q & 2 ? f[1] : 1 - f[1]) *
                      (q & 4 ? f[2] : 1 - f[2]);
    v += wt * node(c[0] + (q & 1), c[1] + ((q >> 1) & 1), c[2] + ((q >> 2) & 1));
  }
  return v;
}

}  // namespace surfstream
