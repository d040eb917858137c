// neighbor_grid.h — a small uniform grid over a particle set for fixed-radius neighbour queries.
// Cells are at least the query radius wide, so a query visits the 3×3×3 cells around the
// point; or, built with cells_per_radius = m > 1, radius/m wide, and a query visits only the
// rows of cells (z, y) the sphere meets, each clipped to the x cells it spans (the candidates
// fall from 6.4× to ≈ 1.9× the sphere's volume at m = 3; the same neighbours are returned),
// scanning copies of the coordinates held in cell order (the same double distance test, two
// candidates per SSE2 step). Queries return neighbours in ascending index order: for particles held in the global
// particle order (particle_bins.h) that is the global order, so a per-particle sum taken over
// the returned list is the same float operations in every brick that holds the particle and all
// of its neighbours. Distances are tested in double as |p_j − q|² < radius² from the float
// positions. Cost: O(n) to build (counting sort), O(candidates + k log k) per query.
// Memory: 4 bytes per particle plus 4 bytes per cell (cells ≤ 2n + 64, widened when sparse),
// plus 12 bytes per particle for fine grids.
#pragma once
#include <cstddef>
#include <cstdint>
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
  /// Neighbours of point i of the set (i itself included).
  void neighbors(size_t i, double radius, std::vector<uint32_t>& out) const {
    query(x_[i], y_[i], z_[i], radius, out);
  }

  double radius() const { return radius_; }
  size_t size() const { return n_; }
  const float* x() const { return x_; }
  const float* y() const { return y_; }
  const float* z() const { return z_; }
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
  int64_t cell_coord(double v, int axis) const;
  // Unsorted candidates within radius into out; returns whether they ascend.
  bool collect(double qx, double qy, double qz, double radius, std::vector<uint32_t>& out) const;
};

/// splashsurf's weighted neighbour count of point i: Σ_{j≠i} max(0, 1 − |x_ij|²/R²) over the
/// neighbours within R (R ≤ the grid's build radius), in ascending index order, in double.
/// The point itself is excluded (an isolated particle counts 0). `scratch` is reused.
double weighted_neighbor_count(const NeighborGrid& grid, size_t i, double R,
                               std::vector<uint32_t>& scratch);

}  // namespace surfstream
