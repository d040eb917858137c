// neighbor_grid.h — a small uniform grid over a particle set for fixed-radius neighbour queries:
// cells at least the radius wide (3×3×3 cells per query) or radius/m wide (only the cell rows
// the sphere meets; the same neighbours, ≈ 1.9× instead of 6.4× the sphere's candidates at
// m = 3). Queries return neighbours in ascending index order — the global order for particles
// held in it (particle_bins.h) — so a per-particle sum is the same float operations in every
// brick; distances tested in double from the float positions.
// Cost: O(n) to build (counting sort), O(candidates + k log k) per query. Memory: 4 B per
// particle + 4 B per cell (+12 B per particle for fine grids).
#pragma once
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "engine/particles.h"

namespace surfstream {

class NeighborGrid {
 public:
  NeighborGrid() = default;
  /// Bins the n points (x, y, z: lattice-relative floats, kept by pointer: they must outlive
  /// the grid's use) for queries of radius ≤ `radius` (world units, > 0).
  /// cells_per_radius ≥ 1: cells radius/cells_per_radius wide (widened while sparse).
  void build(const float* x, const float* y, const float* z, size_t n, double radius,
             int cells_per_radius = 1);
  void build(const LatticeParticles& p, double radius, int cells_per_radius = 1) {
    build(p.x.data(), p.y.data(), p.z.data(), p.size(), radius, cells_per_radius);
  }

  /// Indices j with |p_j − q|² < radius² (radius ≤ the build radius), ascending, into `out`
  /// (cleared first). A point of the set itself is included (distance 0).
  void query(double qx, double qy, double qz, double radius, std::vector<uint32_t>& out) const;
  /// The same, sorting through `bits` (scratch, reused between queries: a bitmap over the
  /// indices, cleared again before returning) instead of std::sort when that is cheaper.
  void query(double qx, double qy, double qz, double radius, std::vector<uint32_t>& out,
             std::vector<uint64_t>& bits) const;
  /// The same set unsorted (ascending within each cell), into buf[0, k), returning k: `buf`
  /// grows to size() + 2 once and is never shrunk, so a caller reusing it between queries
  /// pays no clearing or growth per query.
  size_t gather(double qx, double qy, double qz, double radius, std::vector<uint32_t>& buf) const;
  /// The number of points within radius of q (the same test), counted up to `limit`.
  size_t count_within(double qx, double qy, double qz, double radius, size_t limit) const;
  /// Ascending order of a gathered list in place (insertion for short lists, else std::sort).
  static void sort_ascending(uint32_t* a, size_t n);
  /// Neighbours of point i of the set (i itself included).
  void neighbors(size_t i, double radius, std::vector<uint32_t>& out) const {
    query(x_[i], y_[i], z_[i], radius, out);
  }

  double radius() const { return radius_; }
  size_t size() const { return n_; }
  const float* x() const { return x_; }
  const float* y() const { return y_; }
  const float* z() const { return z_; }
  /// Cells and their points: cell c holds order()[cell_begin(c), cell_begin(c + 1)).
  size_t cells() const { return cell_start_.empty() ? 0 : cell_start_.size() - 1; }
  uint32_t cell_begin(size_t c) const { return cell_start_[c]; }
  std::span<const uint32_t> order() const { return order_; }
  /// Visits, as f(c0, c1) over cell index ranges [c0, c1) (each a run of one row along x),
  /// every cell that can hold a point within `radius` (any radius) of q: only the rows (z, y)
  /// the sphere meets, each clipped to its chord's x span, every bound padded against
  /// rounding. Stops early, returning false, when f returns false.
  template <class F>
  bool visit_cells(double qx, double qy, double qz, double radius, F&& f) const;
  size_t bytes() const {
    return (cell_start_.capacity() + order_.capacity()) * sizeof(uint32_t) +
           (xs_.capacity() + ys_.capacity() + zs_.capacity()) * sizeof(float);
  }

 private:
  const float *x_ = nullptr, *y_ = nullptr, *z_ = nullptr;
  size_t n_ = 0;
  double radius_ = 0.0, cell_ = 1.0, inv_cell_ = 1.0;
  double lo_[3] = {0, 0, 0};
  int64_t dim_[3] = {0, 0, 0};
  std::vector<uint32_t> cell_start_;  // dim product + 1 offsets into order_
  std::vector<uint32_t> order_;       // point indices, by cell, ascending within a cell
  // Fine grids (cells_per_radius > 1) only: the coordinates in order_'s order, so a row's
  // candidates are scanned contiguously, two at a time (12 more bytes per point).
  std::vector<float> xs_, ys_, zs_;
  int64_t cell_coord(double v, int axis) const {
    const double c = std::floor((v - lo_[axis]) * inv_cell_);
    if (!(c >= 0.0)) return 0;
    if (c >= double(dim_[axis] - 1)) return dim_[axis] - 1;
    return int64_t(c);
  }
  // Per axis, the cells [lo, hi] that can hold points within radius of q, the range padded by
  // a hair so rounding of q ± radius can never drop a neighbour.
  void cell_range(double qx, double qy, double qz, double radius, int64_t lo[3],
                  int64_t hi[3]) const {
    const double pad = radius + 1e-6 * cell_, q[3] = {qx, qy, qz};
    for (int a = 0; a < 3; ++a) {
      lo[a] = cell_coord(q[a] - pad, a);
      hi[a] = cell_coord(q[a] + pad, a);
    }
  }
  // Appends the points of order_[b, e) within r2 of q to o from position n (o holds room for
  // e − b + 2 more), two per SSE2 step (eight with AVX-512), without branches; returns the new
  // count.
  size_t scan_fine(uint32_t b, uint32_t e, double qx, double qy, double qz, double r2,
                   uint32_t* o, size_t n) const;
  // Unsorted candidates within radius into out; returns whether they ascend.
  bool collect(double qx, double qy, double qz, double radius, std::vector<uint32_t>& out) const;
};

template <class F>
bool NeighborGrid::visit_cells(double qx, double qy, double qz, double radius, F&& f) const {
  if (n_ == 0) return true;
  int64_t lo[3], hi[3];
  cell_range(qx, qy, qz, radius, lo, hi);
  const int64_t x0 = lo[0], x1 = hi[0], y0 = lo[1], y1 = hi[1], z0 = lo[2], z1 = hi[2];
  const double r2 = radius * radius;
  // Every point lies in its own cell's slab (the grid spans the points' bounding box), so a
  // lower bound of its distance from q along z (y) is q's distance from the slab, less a hair
  // for rounding.
  const double slack = 1e-6 * cell_;
  auto slab_gap = [&](double v, int64_t c, int axis) {
    const double a = lo_[axis] + double(c) * cell_, b = a + cell_;
    return std::max(0.0, std::max(a - v, v - b) - slack);
  };
  for (int64_t k = z0; k <= z1; ++k) {
    const double gz = slab_gap(qz, k, 2);
    const double rz = r2 - gz * gz;
    if (!(rz > 0.0)) continue;
    for (int64_t j = y0; j <= y1; ++j) {
      const double gy = slab_gap(qy, j, 1);
      const double rem = rz - gy * gy;
      if (!(rem > 0.0)) continue;
      const double s = std::sqrt(rem) + slack;
      const size_t row = size_t((k * dim_[1] + j) * dim_[0]);
      const int64_t a = std::max(x0, cell_coord(qx - s, 0));
      const int64_t b = std::min(x1, cell_coord(qx + s, 0));
      if (a > b) continue;
      if (!f(row + size_t(a), row + size_t(b) + 1)) return false;
    }
  }
  return true;
}

/// splashsurf's weighted neighbour count of point i: Σ_{j≠i} max(0, 1 − |x_ij|²/R²) over the
/// neighbours within R (R ≤ the grid's build radius), in ascending index order, in double.
/// The point itself is excluded (an isolated particle counts 0). `scratch` is reused.
double weighted_neighbor_count(const NeighborGrid& grid, size_t i, double R,
                               std::vector<uint32_t>& scratch);

}  // namespace surfstream
