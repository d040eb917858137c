// vdb_field_writer.h — the reconstruction field's narrow band as an OpenVDB level-set grid
// (`reconstruct --field-vdb FILE`), built brick by brick with no dense global grid: one
// FloatGrid "surface" (GRID_LEVEL_SET, voxel (i,j,k) = lattice node (i,j,k)), active where
// |d| < w of the final node values: d = φ − iso for distance fields (w = min(3Δx,
// 0.99·(outside − iso))), d = φ/|∇φ| by central differences for colour fields (w = 3Δx; one
// more node of halo, colour_gradient_halo()). Each brick adds only its owned nodes, so the grid
// is the same for every brick size and thread count; add() is serialised. Memory: checked
// against a budget after each brick (Error(Stage::output) past it). Cost: O(owned nodes) per
// brick plus one tree write per active voxel. Free of OpenVDB includes. Details:
// docs/methods.md.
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
