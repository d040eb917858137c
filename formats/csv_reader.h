// csv_reader.h — reads particles from delimited text (.csv / .txt): one particle per line.
// Spec: RFC 4180-ish: delimiter detected among ',' ';' tab and whitespace; optional header line;
// '#' comment lines and blank lines skipped; fields may be wrapped in double quotes (no embedded delimiters).
// Limits/cost: streams lines through a 1 MiB buffer; declared_count is unknown (-1); lines up to 1 MiB.
#pragma once
#include <memory>
#include <string>

#include "formats/particle_reader.h"

namespace surfstream {

/// Opens a CSV/TXT particle file. The first data line is a header when any field is non-numeric.
/// Position columns by header name (case-insensitive): x y z · pos_x … · position_x … · Points:0 Points:1
/// Points:2 (ParaView). Attributes by name: id · vx vy vz, velocity_x …, Velocity:0 … (also v_x, v:0) ·
/// density or rho. `columns` overrides the position columns: "0,1,2" (0-based indices) or three header
/// names; without a header and without `columns`, columns 0,1,2 are x y z and nothing else is read.
/// Throws Error(Stage::input, "<path>: csv: <what> at line L") for malformed files.
std::unique_ptr<ParticleReader> open_csv_reader(const std::string& path, const std::string& columns = "");

}  // namespace surfstream
