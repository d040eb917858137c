// vdb_field_writer.h — the reconstruction field's narrow band as an OpenVDB level-set grid
// (`reconstruct --field-vdb FILE`), built brick by brick, with no dense global grid.
//
// What it stores: one openvdb::FloatGrid named "surface", class GRID_LEVEL_SET, with a linear
// transform of voxel size Δx translated by the lattice anchor, so voxel (i,j,k) is lattice node
// (i,j,k) at anchor + (i,j,k)·Δx (VDB voxel centres sit at index·voxelSize). Active voxels are
// the nodes with |d| < w, where d is a distance-like value (world units, negative inside) of the
// final node value φ (after grid/PDE smoothing: exactly what marching cubes meshed) and
//   w = 3Δx                                   (colour methods sph, anisotropic)
//   w = min(3Δx, 0.99·(outside_value − iso))  (distance methods zb05, ssp07),
// so a node no particle reaches (it holds the far value) is never active, whichever brick
// computed it; the background is w, and before writing inactive values inside the surface are
// set to −w (signedFloodFill), as OpenVDB level sets expect. Note that zb05's φ is not a
// distance deep inside the fluid: it tends to −r there (|−r| < 3Δx at the default cell size
// 0.5 r), so for zb05 the whole interior is active; --pde-smoothing reinitialises φ towards a
// distance first.
//   distance methods: d = φ − iso (φ is already a signed distance-like field, φ < iso inside).
//   colour methods (φ = iso_c − c): d = φ / |∇φ|, ∇φ by central differences of the node grid
//     (a first-order distance estimate: exact for a colour field that is linear across the
//     surface); nodes with |∇φ| = 0 are inactive. It needs one node beyond the owned ones, which
//     reconstruct adds to the node halo (colour_gradient_halo()).
// Metadata: surfstream_method, particle_radius, cell_size (Δx), iso, narrow_band_width (w),
// distance_estimate (the rule above, as text).
//
// Each lattice node is owned by exactly one brick (nodes [first_cell, first_cell + B) per axis)
// and each brick adds only its owned nodes, so the grid is identical for every brick size and
// thread count. add() is serialised by a mutex (one grid, OpenVDB accessors are not
// thread-safe); insertion order does not change the tree. Memory: the grid's bytes (from its
// node counts, O(internal nodes) per add) are checked against a budget after each brick;
// exceeding it throws Error(Stage::output). Cost: O(owned nodes) per brick plus one tree write
// per active voxel. This header is free of OpenVDB includes (only vdb_field_writer.cpp has them).
#pragma once
#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <string>

#include "engine/brick_plan.h"

namespace surfstream {

struct FieldVdbSettings {
  double dx = 0;                          ///< lattice spacing Δx, world units
  std::array<double, 3> anchor{0, 0, 0};  ///< world position of node (0,0,0)
  bool distance_field = true;             ///< zb05/ssp07: φ is distance-like; else colour (φ = iso_c − c)
  float iso = 0;                          ///< the field's iso (inside φ < iso)
  float outside_value = 0;                ///< the field's far value (FieldMethod::outside_value)
  double band_cells = 3;                  ///< w = band_cells · Δx (clamped for distance fields)
  std::string method;                     ///< recorded as metadata
  double particle_radius = 0;             ///< recorded as metadata
  uint64_t memory_budget = UINT64_MAX;    ///< bytes the grid may occupy
};

/// Nodes of node halo the colour-field distance estimate needs beyond the owned nodes.
inline constexpr int colour_gradient_halo() { return 1; }

/// True when this build links OpenVDB (otherwise FieldVdbWriter's constructor throws).
bool field_vdb_supported();

/// Upper bound on the grid's bytes if every node of `nodes` were active (to size the reserve).
uint64_t field_vdb_bytes_bound(const NodeBox& nodes);

class FieldVdbWriter {
 public:
  /// Throws Error(Stage::settings) for an unusable Δx, or when built without OpenVDB.
  explicit FieldVdbWriter(const FieldVdbSettings& s);
  ~FieldVdbWriter();
  FieldVdbWriter(const FieldVdbWriter&) = delete;
  FieldVdbWriter& operator=(const FieldVdbWriter&) = delete;

  /// Half-width w of the narrow band, world units (also the background value).
  double band_width() const;
  /// Adds the narrow-band nodes of `owned` (inclusive, ⊂ box) from phi (box.count() values, x
  /// fastest; nodes outside `box` are taken as outside_value). Thread-safe. Throws
  /// Error(Stage::lattice) if a node index leaves int32, Error(Stage::output) past the budget.
  void add(const NodeBox& box, std::span<const float> phi, const NodeBox& owned);
  /// The distance-like value of node `at` (inside box) as add() computes it; false = inactive.
  bool band_value(const NodeBox& box, std::span<const float> phi, const Index3& at,
                  float& d) const;
  uint64_t active_voxels() const;
  /// Grid bytes as counted against the budget (node counts × node sizes).
  uint64_t memory_bytes() const;
  /// OpenVDB's own count (Grid::memUsage, a walk over every node), for the stats.
  uint64_t vdb_mem_usage() const;
  /// Sets the inactive values inside the surface to −w (tools::signedFloodFill) and writes the
  /// grid as a .vdb file at `path` (openvdb::io::File, default compression; the caller makes it
  /// atomic). Throws Error(Stage::output, "<path>: <why>").
  void write(const std::string& path);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  FieldVdbSettings s_;
  double band_ = 0;
};

}  // namespace surfstream
