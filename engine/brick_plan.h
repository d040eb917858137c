// brick_plan.h — which brick owns which cells, and how wide its halos must be.
// A brick b (int64 triple) owns cells [b·B, (b+1)·B)³ for brick size B, so every cell has
// exactly one owner. To mesh its cells a brick needs node values on [b·B, (b+1)·B]³, widened by
// the node halo (smoothing stencils); to compute those, all particles within the method's
// particle reach of any of those nodes. Halos are derived from the method (HaloSpec), never set.
#pragma once
#include <array>
#include <cstdint>
#include <cmath>

#include "engine/lattice.h"

namespace surfstream {

/// What a field method (plus the smoothing it is combined with) needs around a node box.
struct HaloSpec {
  /// Extra nodes around the owned node box that must hold final field values before the
  /// node-grid stages run (one per grid-smoothing pass / PDE iteration / FD stencil).
  int node_halo = 0;
  /// World distance from a node within which particles influence its value: kernel support,
  /// plus per-particle neighbourhood reach for methods with per-particle quantities.
  double particle_reach = 0.0;
};

/// A brick's node box [lo, hi] (inclusive) in global node indices.
struct NodeBox {
  Index3 lo{0, 0, 0}, hi{0, 0, 0};
  int64_t size(int a) const { return hi[a] - lo[a] + 1; }
  int64_t count() const { return size(0) * size(1) * size(2); }
};

struct BrickPlan {
  Lattice lattice;
  int brick_cells = 32;  ///< B: cells per brick edge
  /// Cell where brick (0,0,0) starts; bricks tile the lattice from here. Default: the anchor
  /// cell. (A one-brick "monolithic" run moves it so one brick covers the whole scene.)
  Index3 brick_origin{0, 0, 0};
  HaloSpec halo;

  Index3 brick_of_cell(const Index3& c) const {
    return {floor_div(c[0] - brick_origin[0], brick_cells),
            floor_div(c[1] - brick_origin[1], brick_cells),
            floor_div(c[2] - brick_origin[2], brick_cells)};
  }
  /// Owned cells [first, first + B) per axis.
  Index3 first_cell(const Index3& b) const {
    return {brick_origin[0] + b[0] * brick_cells, brick_origin[1] + b[1] * brick_cells,
            brick_origin[2] + b[2] * brick_cells};
  }
  /// Nodes on which the final field must be known: owned cells' corners plus the node halo.
  NodeBox node_box(const Index3& b) const {
    NodeBox box;
    const Index3 c = first_cell(b);
    for (int a = 0; a < 3; ++a) {
      box.lo[a] = c[a] - halo.node_halo;
      box.hi[a] = c[a] + brick_cells + halo.node_halo;
    }
    return box;
  }
  /// Lattice-relative box that contains every particle that can touch node_box(b),
  /// padded by one cell so float rounding at the boundary can never drop a particle.
  void particle_box(const Index3& b, std::array<double, 3>& lo, std::array<double, 3>& hi) const {
    NodeBox nb = node_box(b);
    double pad = halo.particle_reach + lattice.dx;
    for (int a = 0; a < 3; ++a) {
      lo[a] = double(nb.lo[a]) * lattice.dx - pad;
      hi[a] = double(nb.hi[a]) * lattice.dx + pad;
    }
  }
  /// How many bricks away (per axis) a particle's home brick can be and still matter.
  int64_t brick_reach() const {
    double cells = halo.node_halo + (halo.particle_reach + lattice.dx) / lattice.dx;
    return int64_t(std::ceil(cells / brick_cells));
  }
};

}  // namespace surfstream
