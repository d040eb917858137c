// mesh_export.h — a cache's frames as mesh files: one frame welded into .ply/.obj (seams joined
// by global edge key, triangles canonicalised, so the bytes do not depend on the brick split)
// or as a .glb embedding its Draco chunks (gltf_export.h); or every frame, one file each.
// `surfstream export` and `--merged` come here.
#pragma once
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "formats/decoded_mesh.h"
#include "io/chunk_cache.h"

namespace surfstream {

/// Writes a mesh atomically as .ply (binary) or .obj chosen by extension (case-insensitive);
/// Error(Stage::settings) for another extension.
void write_mesh_file(const std::filesystem::path& out_file, const DecodedMesh& mesh);

/// Loads frame `frame` of the cache in outdir (-1: the first frame listed) welded, and writes
/// it to out_file (.ply/.obj); .glb embeds the frame's Draco chunks unwelded instead
/// (io/gltf_export.h). The extension is checked before anything is read.
/// `lod` > 0 exports that level of detail of every chunk (reconstruct --lod; ChunkCacheReader::
/// select_lod). .usda / .usdz write a one-frame USD stage (io/usd_export.h).
void export_mesh(const std::filesystem::path& outdir, int64_t frame,
                 const std::filesystem::path& out_file, int lod = 0);

/// Where the spray points of a .ply/.obj export go: "mesh.ply" -> "mesh.points.ply".
std::filesystem::path points_file_beside(const std::filesystem::path& mesh_file);
/// Writes frame `frame`'s spray points (if it has any) as binary PLY points beside mesh_file.
void write_points_beside(const ChunkCacheReader& reader, int64_t frame,
                         const std::filesystem::path& mesh_file);

/// The file frame `frame` goes to when exporting all frames to `out`: a {} frame pattern
/// (io/sequence.h: "frame_{}.glb", "f{:04}.ply") is expanded; an existing directory or a
/// path ending in '/' gets "frame_<6 digits>.glb"; anything else is Error(Stage::settings).
std::filesystem::path frame_export_path(const std::string& out, int64_t frame);

/// Exports every frame of the cache in outdir (by extension: .glb, .ply, .obj) to
/// frame_export_path(out, index); returns the files written. Extension and pattern are checked
/// before anything is written; an incomplete frame is an error (Error(Stage::input)).
/// A plain `.usda` out (no pattern) gets every frame as time samples of one USD stage.
std::vector<std::filesystem::path> export_all_frames(const std::filesystem::path& outdir,
                                                     const std::string& out, int lod = 0);

}  // namespace surfstream
