// Mesh exports of a cache. See mesh_export.h.
#include "io/mesh_export.h"

#include <algorithm>
#include <cctype>

#include "engine/error.h"
#include "formats/mesh_writers.h"
#include "io/atomic_file.h"
#include "io/chunk_cache.h"
#include "io/gltf_export.h"
#include "io/sequence.h"
#include "io/usd_export.h"

namespace surfstream {
namespace fs = std::filesystem;
namespace {

std::string ext_lower(const fs::path& p) {
  std::string e = p.extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return e;
}

}  // namespace

fs::path points_file_beside(const fs::path& mesh_file) {
  fs::path p = mesh_file;
  p.replace_extension(".points.ply");
  return p;
}

void write_points_beside(const ChunkCacheReader& reader, int64_t frame, const fs::path& mesh_file) {
  const FrameRecord* f = reader.manifest().find_frame(frame);
  if (!f || f->points.empty()) return;
  const PointSet points = reader.load_frame_points(frame);
  write_file_atomic(points_file_beside(mesh_file),
                    [&](std::ostream& os) { write_points_ply(os, points); });
}

void write_mesh_file(const fs::path& out_file, const DecodedMesh& mesh) {
  const std::string e = ext_lower(out_file);
  if (e == ".ply")
    write_file_atomic(out_file, [&](std::ostream& os) { write_ply(os, mesh); });
  else if (e == ".obj")
    write_file_atomic(out_file, [&](std::ostream& os) { write_obj(os, mesh); });
  else
    throw Error(Stage::settings,
                out_file.string() + ": unknown mesh file type (use .ply or .obj)");
}

void export_mesh(const fs::path& outdir, int64_t frame, const fs::path& out_file, int lod) {
  const std::string e = ext_lower(out_file);
  if (e != ".ply" && e != ".obj" && e != ".glb" && e != ".usda" && e != ".usdz")
    throw Error(Stage::settings, out_file.string() +
                                     ": unknown mesh file type (use .ply, .obj, .glb, .usda or .usdz)");
  ChunkCacheReader reader(outdir);
  reader.select_lod(lod);
  if (frame == -1) {
    if (reader.manifest().frames.empty())
      throw Error(Stage::input, outdir.string() + ": the cache holds no frames");
    frame = reader.manifest().frames.front().index;
  }
  if (e == ".glb") return export_glb(reader, frame, out_file);  // io/gltf_export.h
  if (e == ".usda" || e == ".usdz") return export_usd(reader, {frame}, out_file);
  write_mesh_file(out_file, reader.load_frame_welded(frame));
  write_points_beside(reader, frame, out_file);
}

fs::path frame_export_path(const std::string& out, int64_t frame) {
  if (is_frame_pattern(out)) return expand_frame_pattern(out, frame);
  std::error_code ec;
  if (!out.empty() && (out.back() == '/' || fs::is_directory(out, ec)))
    return fs::path(out) / expand_frame_pattern("frame_{:06}.glb", frame);
  throw Error(Stage::settings, out + ": --all-frames needs a {} frame pattern (e.g. frame_{}.glb) "
                                     "or an output directory");
}

std::vector<fs::path> export_all_frames(const fs::path& outdir, const std::string& out, int lod) {
  if (!is_frame_pattern(out) && (ext_lower(out) == ".usda" || ext_lower(out) == ".usdz")) {
    ChunkCacheReader reader(outdir);
    reader.select_lod(lod);
    std::vector<int64_t> frames;
    for (const FrameRecord& f : reader.manifest().frames) frames.push_back(f.index);
    if (frames.empty()) throw Error(Stage::input, outdir.string() + ": the cache holds no frames");
    export_usd(reader, frames, out, true);
    return {out};
  }
  const std::string e = ext_lower(frame_export_path(out, 0));
  if (e != ".glb" && e != ".ply" && e != ".obj")
    throw Error(Stage::settings, out + ": unknown mesh file type (use .glb, .ply or .obj)");
  ChunkCacheReader reader(outdir);
  reader.select_lod(lod);
  const Manifest& m = reader.manifest();
  if (m.frames.empty()) throw Error(Stage::input, outdir.string() + ": the cache holds no frames");
  std::vector<fs::path> files;
  for (const FrameRecord& f : m.frames) {
    const fs::path p = frame_export_path(out, f.index);
    if (p.has_parent_path()) {
      std::error_code ec;
      fs::create_directories(p.parent_path(), ec);
      if (ec && !fs::is_directory(p.parent_path()))
        throw Error(Stage::output, p.parent_path().string() + ": cannot create directory: " +
                                       ec.message());
    }
    if (e == ".glb")
      export_glb(reader, f.index, p);
    else
      write_mesh_file(p, reader.load_frame_welded(f.index));
    files.push_back(p);
    if (e != ".glb" && !f.points.empty()) {
      write_points_beside(reader, f.index, p);
      files.push_back(points_file_beside(p));
    }
  }
  return files;
}

}  // namespace surfstream
