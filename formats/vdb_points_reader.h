// vdb_points_reader.h — reads particles from an OpenVDB PointDataGrid (.vdb), leaf by leaf.
// Spec: OpenVDB file format (openvdb::io::File) and OpenVDB Points; this is the only TU with OpenVDB headers.
// Limits/cost: the grid topology is read at open (delayed loading: attribute buffers are paged in per leaf
// and dropped after the leaf is delivered); positions are voxel index + voxel-relative "P" → world.
// What bounds memory: the topology (point offsets, ~2 KB per leaf of 8³ voxels), one leaf's decoded
// attributes, and the pages of OpenVDB's read-only mapping of the file touched since the last drop: the
// reader releases them (madvise MADV_DONTNEED on the mapping found in /proc/self/maps) every 2^18
// points, so they stay near 2^18 × the bytes per point (8 MB at 32 B). Measured on a generated 5M-point,
// 135 MB file (P, id, v, density; drain at 64K per block; /usr/bin/time -v, loaded 2-core machine):
// delayed loading without the drop 187 MB peak RSS; with it 66 MB (topology alone: 52 MB, libraries
// included); no delayed loading 204 MB; readGrid with a clipping bbox (one slab of a quarter of the
// domain) 202 MB, because OpenVDB reads multi-pass (points) grids whole and clips afterwards (Grid.h).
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
