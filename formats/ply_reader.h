// ply_reader.h — reads particles from the "vertex" element of a PLY file (ascii, binary_little_endian, binary_big_endian).
// Spec: Greg Turk's PLY format (paulbourke.net/dataformats/ply); all scalar types and int8..float64 aliases, list properties.
// Limits/cost: needs x,y,z; optional id/velocity/density; skips other elements and lists; streams 1 MiB, never loads the file.
#pragma once
#include <memory>
#include <string>

#include "formats/particle_reader.h"

namespace surfstream {

/// Opens a PLY file and parses its header. Vertex properties recognised (any order, any type):
///   x y z (required) · id (integer types → int64) · vx vy vz or velocity_x velocity_y velocity_z ·
///   density or rho. Everything else (other properties, list properties, other elements) is skipped.
/// ascii bodies hold one element per line (blank lines are skipped; extra values are an error).
/// Throws Error(Stage::input, "<path>: ply: ...") for a malformed header or impossible counts.
std::unique_ptr<ParticleReader> open_ply_reader(const std::string& path);

}  // namespace surfstream
