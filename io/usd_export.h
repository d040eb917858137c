// usd_export.h — cache frames as a USD stage written as text (no USD library): one Mesh prim
// "/fluid/surface" (welded like .ply exports) whose points, faceVertexCounts, faceVertexIndices,
// extent, normals and velocities (when stored) are time-sampled per frame (time code = frame
// index); .usdz = that .usda as the first file of an uncompressed zip, data 64-byte aligned.
// Reference: OpenUSD "USDA" text format, USDZ file format specification (Pixar).
// Limits: one decoded frame in memory; a stage's samples stream through temporary files, one
// per attribute; .usdz holds one frame (built in memory). Stage metadata: docs/export.md.
#pragma once
#include <cstdint>
#include <filesystem>
#include <vector>

#include "io/chunk_cache.h"

namespace surfstream {

/// Writes `frames` (indices of complete frames of the reader's cache, ascending) to `out`:
/// .usda with time samples (plain values when `frames` is a single frame and `out` is a
/// .usdz or the export asked for one frame), or .usdz (exactly one frame). Atomic.
/// Error(Stage::input) for a missing or incomplete frame, Error(Stage::settings) for a .usdz
/// with several frames.
void export_usd(const ChunkCacheReader& reader, const std::vector<int64_t>& frames,
                const std::filesystem::path& out, bool time_samples = false);

}  // namespace surfstream
