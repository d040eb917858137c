// gltf_export.h — exports a cache frame as a glTF 2.0 binary (.glb) that embeds the cache's own
// Draco chunk bitstreams (KHR_draco_mesh_compression, one primitive per chunk, no re-encoding).
// Exporting other file types and every frame: mesh_export.h.
// Limits: one frame's chunk bytes are held in memory; each chunk is decoded once (in parallel)
// only to fill the accessors' counts and bounds. Seams are not welded (chunks stay separate).
#pragma once
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "io/chunk_cache.h"

namespace surfstream {

/// Writes frame `frame` (-1: the first listed) of the cache atomically as a GLB. Every chunk is
/// read with read_chunk_verified (xxh64-checked) and decoded once; Error(Stage::input) naming
/// the chunk for a bad chunk, an absent or incomplete frame.
void export_glb(const ChunkCacheReader& reader, int64_t frame, const std::filesystem::path& out_file);

}  // namespace surfstream
