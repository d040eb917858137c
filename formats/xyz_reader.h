// xyz_reader.h — reads raw headerless particle positions: x y z triples, little-endian float32 (or float64).
// Spec: none (de-facto "raw xyz" dump: consecutive IEEE-754 LE triples, 12 or 24 bytes per particle, no header).
// Limits/cost: positions only (no attributes); file size must be a multiple of the triple size; streams ~1 MiB buffers.
#pragma once
#include <memory>
#include <string>

#include "formats/particle_reader.h"

namespace surfstream {

/// Opens a raw xyz file; `as_double` selects float64 triples (24 bytes) instead of float32 (12 bytes).
/// Throws Error(Stage::input) for a missing file or a size that is not a multiple of the triple size.
std::unique_ptr<ParticleReader> open_xyz_reader(const std::string& path, bool as_double = false);

}  // namespace surfstream
