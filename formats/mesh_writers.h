// mesh_writers.h — writes a DecodedMesh as binary little-endian PLY or ASCII Wavefront OBJ.
// Reference: PLY (Turk 1994) "vertex x y z [nx ny nz]" + "face list uchar uint"; OBJ v/vn/f.
// Limits: stream variants only (io/ wraps them atomically); OBJ ~60 B/vertex, PLY 12-24 B/vertex.
#pragma once
#include <ostream>

#include "formats/decoded_mesh.h"

namespace surfstream {

/// Binary little-endian PLY; normals (nx, ny, nz) when mesh.normals is non-empty, then one
/// float property per attribute component (velocity: vx vy vz; density: density).
/// Throws Error(Stage::output, "ply: write failed") when the stream fails.
void write_ply(std::ostream& out, const DecodedMesh& mesh);

/// Binary little-endian PLY of points only: "vertex x y z radius [vx vy vz] [id (int64 as
/// two uint: id_lo id_hi)]", no faces. Error(Stage::output) when the stream fails.
void write_points_ply(std::ostream& out, const PointSet& points);

/// ASCII OBJ, shortest round-trip float text; "vn" lines and "f a//a ..." when normals exist.
/// Vertex attributes are not written (OBJ has no per-vertex custom properties).
void write_obj(std::ostream& out, const DecodedMesh& mesh);

}  // namespace surfstream
