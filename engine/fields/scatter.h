// scatter.h — shared plumbing of the particle-scatter fields: node coordinates of a box, the
// node rows a spherical support covers, and the "active" particle set (particles whose support
// can reach the box) of the methods with per-particle quantities.
// Node coordinates are lattice-relative floats from global indices (Lattice::rel), rows padded
// (simd_lanes.h) so the widest SIMD step stays inside its row. Row ranges are padded by one
// node: kernels are exactly zero outside their support, so the padding only guards against
// rounding of the bounds and never changes a sum.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "engine/brick_plan.h"
#include "engine/fields/simd_lanes.h"
#include "engine/particles.h"

namespace surfstream::scatter {

/// y holds this many nodes past the box (finite, never a row of it), so a block of rows'
/// ranges (sphere_rows_lanes.inc, up to 16 lanes) loads whole.
inline constexpr int64_t kRowBlockPad = 16;

struct NodeAxes {
  int64_t nx = 0, ny = 0, nz = 0;
  int64_t sx = 0;  ///< padded row length (simd::padded_row(nx))
  std::vector<float> x, y, z;
  float lo_n[3] = {0, 0, 0};  ///< box.lo as floats (node units)
  float inv_dx = 1.0f;
  size_t padded_count() const { return size_t(sx * ny * nz); }
  size_t row_offset(int64_t j, int64_t k) const { return size_t((k * ny + j) * sx); }
};

inline void node_axes(const Lattice& lattice, const NodeBox& box, NodeAxes& a) {
  a.nx = box.size(0);
  a.ny = box.size(1);
  a.nz = box.size(2);
  a.sx = simd::padded_row(a.nx);
  a.x.resize(size_t(a.sx));
  a.y.resize(size_t(a.ny + kRowBlockPad));
  a.z.resize(size_t(a.nz));
  for (int64_t i = 0; i < a.sx; ++i) a.x[size_t(i)] = lattice.rel(box.lo[0] + i);
  for (int64_t j = 0; j < a.ny + kRowBlockPad; ++j) a.y[size_t(j)] = lattice.rel(box.lo[1] + j);
  for (int64_t k = 0; k < a.nz; ++k) a.z[size_t(k)] = lattice.rel(box.lo[2] + k);
  for (int d = 0; d < 3; ++d) a.lo_n[d] = float(box.lo[d]);
  a.inv_dx = float(1.0 / lattice.dx);
}

/// Local node range [lo, hi] within half-width hw (node units) of local coordinate u, padded by
/// one node and clipped to [0, count).
inline void node_range(float u, float hw, int64_t count, int64_t& lo, int64_t& hi) {
  lo = std::max<int64_t>(int64_t(std::floor(u - hw)) - 1, 0);
  hi = std::min<int64_t>(int64_t(std::ceil(u + hw)) + 1, count - 1);
}

/// The node bounds of a sphere (radius Rn in node units) around (px, py, pz): local coordinates
/// u, the padded slab range [k0, k1]; false when the sphere misses the box. Shared by
/// for_each_sphere_row and its lane variant (sphere_rows_lanes.inc), so both visit the same rows.
struct SphereBounds {
  float ux, uy, uz;
  int64_t k0, k1;
};
__attribute__((always_inline)) inline bool sphere_bounds(const NodeAxes& n, float px, float py,
                                                         float pz, float Rn, SphereBounds& b) {
  b.ux = px * n.inv_dx - n.lo_n[0];
  b.uy = py * n.inv_dx - n.lo_n[1];
  b.uz = pz * n.inv_dx - n.lo_n[2];
  int64_t j0, j1;
  node_range(b.uz, Rn, n.nz, b.k0, b.k1);
  node_range(b.uy, Rn, n.ny, j0, j1);
  return !(j0 > j1 || b.k0 > b.k1 || b.ux + Rn + 1 < 0 || b.ux - Rn - 1 > float(n.nx));
}

/// Slab k of a sphere (sphere_bounds's b, R2 = R·R world): dz = pz − z_k, dz2 = dz² and the
/// padded row range [j0, j1] it touches; false when it misses the slab.
__attribute__((always_inline)) inline bool sphere_slab(const NodeAxes& n, const SphereBounds& b,
                                                       float pz, float R2, int64_t k, float& dz,
                                                       float& dz2, int64_t& j0, int64_t& j1) {
  dz = pz - n.z[size_t(k)];
  dz2 = dz * dz;
  if (!(dz2 < R2)) return false;
  node_range(b.uy, std::sqrt(std::max(0.0f, R2 - dz2)) * n.inv_dx, n.ny, j0, j1);
  return true;
}

/// Calls row(offset, i0, i1, dy, dz, a) for every node row (j, k) of the box that the sphere of
/// radius R (world, R2 = R·R as float) around (px, py, pz) touches; dy = py − y_j, dz = pz − z_k,
/// a = dy² + dz² (float), [i0, i1] the padded x range. Same bounds logic as the ZB05 scatter.
/// Always inlined, so a row lambda compiled for a wider SIMD target (row_kernels.inc) inlines
/// into it in turn.
template <class Row>
__attribute__((always_inline)) inline void for_each_sphere_row(const NodeAxes& n, float px, float py, float pz, float R2,
                                float Rn, Row&& row) {
  SphereBounds b;
  if (!sphere_bounds(n, px, py, pz, Rn, b)) return;
  for (int64_t k = b.k0; k <= b.k1; ++k) {
    float dz, dz2;
    int64_t jj0, jj1;
    if (!sphere_slab(n, b, pz, R2, k, dz, dz2, jj0, jj1)) continue;
    for (int64_t j = jj0; j <= jj1; ++j) {
      const float dy = py - n.y[size_t(j)];
      const float a = dy * dy + dz2;
      if (!(a < R2)) continue;
      int64_t i0, i1;
      node_range(b.ux, std::sqrt(R2 - a) * n.inv_dx, n.nx, i0, i1);
      if (i0 > i1) continue;
      row(n.row_offset(j, k), int(i0), int(i1), dy, dz, a);
    }
  }
}

/// Indices (ascending, i.e. in the global order) of the particles whose coordinates lie within
/// `reach` of the box on every axis: a superset of the particles within Euclidean distance
/// `reach` of a box node. When the gather covers reach + r_n on every axis (r_n the reach of the
/// per-particle neighbourhood), every one of them has its whole neighbourhood gathered.
inline void active_particles(const Lattice& lattice, const NodeBox& box,
                             const LatticeParticles& p, double reach, std::vector<uint32_t>& out) {
  out.clear();
  double lo[3], hi[3];
  for (int a = 0; a < 3; ++a) {
    lo[a] = double(lattice.rel(box.lo[a])) - reach;
    hi[a] = double(lattice.rel(box.hi[a])) + reach;
  }
  for (size_t i = 0; i < p.size(); ++i) {
    const double x = p.x[i], y = p.y[i], z = p.z[i];
    if (x >= lo[0] && x <= hi[0] && y >= lo[1] && y <= hi[1] && z >= lo[2] && z <= hi[2])
      out.push_back(uint32_t(i));
  }
}

}  // namespace surfstream::scatter
