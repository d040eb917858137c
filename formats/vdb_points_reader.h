// vdb_points_reader.h — reads particles from an OpenVDB PointDataGrid (.vdb), leaf by leaf.
// Spec: OpenVDB file format and OpenVDB Points; the only TU of the library with OpenVDB headers.
// Cost: the topology is read at open (~2 KB per 8³ leaf); attribute buffers are paged in per leaf
// (delayed loading) and dropped after it is delivered; positions = voxel index + voxel-relative P.
// Memory: topology + one leaf + the file mapping's pages touched since the last release
// (madvise MADV_DONTNEED every 2^18 points, ~8 MB at 32 B a point). Measurements: docs/history.md.
#pragma once
#include <memory>
#include <string>

#include "formats/particle_reader.h"

namespace surfstream {

/// Checks the .vdb container with our own code before OpenVDB reads it (OpenVDB trusts the sizes and
/// offsets stored in the file; Debian's library is not built with sanitizers). Checked: the magic, format
/// version 222..224, the header UUID, the file metadata and every grid's metadata (each entry inside the
/// file, fixed-size types of their exact size, OpenVDB's delayed-load table consistent with its size),
/// the grid descriptors (names and types of bounded length, offsets ordered and inside the file), each
/// grid's compression flags and transform (a registered map type, of its exact size), and that some grid
/// is a PointDataGrid. What it does not check: tree topology and leaf buffers (OpenVDB parses those).
/// Throws Error(Stage::input, "<path>: vdb: <what> at byte N"). Needs no OpenVDB; cost: O(metadata bytes).
/// open_vdb_points_reader calls it first.
void check_vdb_points_file(const std::string& path);

namespace detail {
/// Fuzzing aid (fuzz/fuzz_vdb_points.cpp): when non-null, the reader stores in *vdb_openvdb_call a nonzero
/// code (see kVdbCall*) while a call into OpenVDB that parses file bytes (or releases what it parsed) runs,
/// and 0 otherwise, so that a crash in a forked child can be attributed to OpenVDB or to surfstream.
extern volatile int* vdb_openvdb_call;
enum : int { kVdbCallOpen = 1, kVdbCallMetadata = 2, kVdbCallReadGrid = 3, kVdbCallPointCount = 4,
             kVdbCallLeafAttributes = 5, kVdbCallRelease = 6 };
}  // namespace detail

/// True when this build links OpenVDB (otherwise open_vdb_points_reader throws Error(Stage::input)).
bool vdb_points_supported();

/// Opens the first PointDataGrid (or the grid named `grid`) of a .vdb file. Attributes recognised:
/// "P" (required, vec3s, any codec) · id (int32/int64) · v or velocity (vec3s) · density or rho (float/double).
/// Throws Error(Stage::input, "<path>: vdb: <what>") for unreadable files or files without points.
std::unique_ptr<ParticleReader> open_vdb_points_reader(const std::string& path, const std::string& grid = "");

}  // namespace surfstream
