// bgeo_reader.h — reads the points of Houdini classic BGEO version 5 files, gzip-compressed or plain (partio/SPlisHSPlasH).
// Spec: partio's BGEO.cpp reader/writer (github.com/wdas/partio, src/lib/io/BGEO.cpp): big-endian header, attribute table, point records.
// Limits/cost: float/int/vector point attributes only (index/string rejected); binary-JSON and .bgeo.sc rejected; speed bound by zlib.
#pragma once
#include <memory>
#include <string>

#include "formats/particle_reader.h"

namespace surfstream {

/// Opens a classic BGEO v5 file (gzip or plain) and parses its header and point-attribute table.
/// Delivers positions (x y z of each point; w ignored), "id" (int, 1 comp) → id, "v"/"velocity"
/// (float or vector, 3 comps) → velocity, "density" (float, 1 comp) → density; other attributes
/// are skipped. Primitives and groups after the points are never read.
/// Throws Error(Stage::input, "<path>: bgeo: ...") for other variants, bad versions, bad tables.
std::unique_ptr<ParticleReader> open_bgeo_reader(const std::string& path);

}  // namespace surfstream
