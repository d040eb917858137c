// vdb_points_reader.h — reads particles from an OpenVDB PointDataGrid (.vdb), leaf by leaf.
// Spec: OpenVDB file format (openvdb::io::File) and OpenVDB Points; this is the only TU with OpenVDB headers.
// Limits/cost: the grid topology is read at open (delayed loading: attribute buffers are paged in per leaf
// and dropped after the leaf is delivered); positions are voxel index + voxel-relative "P" → world.
#pragma once
#include <memory>
#include <string>

#include "formats/particle_reader.h"

namespace surfstream {

/// True when this build links OpenVDB (otherwise open_vdb_points_reader throws Error(Stage::input)).
bool vdb_points_supported();

/// Opens the first PointDataGrid (or the grid named `grid`) of a .vdb file. Attributes recognised:
/// "P" (required, vec3s, any codec) · id (int32/int64) · v or velocity (vec3s) · density or rho (float/double).
/// Throws Error(Stage::input, "<path>: vdb: <what>") for unreadable files or files without points.
std::unique_ptr<ParticleReader> open_vdb_points_reader(const std::string& path, const std::string& grid = "");

}  // namespace surfstream
