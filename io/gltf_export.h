// gltf_export.h — exports cache frames as glTF 2.0 binaries (.glb) that embed the cache's own
// Draco chunk bitstreams (KHR_draco_mesh_compression, one primitive per chunk, no re-encoding),
// and exports every frame of a cache to per-frame files (.glb, .ply or .obj).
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

/// The file frame `frame` goes to when exporting all frames to `out`: a {} frame pattern
/// (io/sequence.h: "frame_{}.glb", "f{:04}.ply") is expanded; an existing directory or a
/// path ending in '/' gets "frame_<6 digits>.glb"; anything else is Error(Stage::settings).
std::filesystem::path frame_export_path(const std::string& out, int64_t frame);

/// Exports every frame of the cache in outdir (by extension: .glb, .ply, .obj) to
/// frame_export_path(out, index); returns the files written. Extension and pattern are checked
/// before anything is written; an incomplete frame is an error (Error(Stage::input)).
std::vector<std::filesystem::path> export_all_frames(const std::filesystem::path& outdir,
                                                     const std::string& out);

}  // namespace surfstream
