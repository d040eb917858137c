#include "io/gltf_export.h"

#include <algorithm>
#include <cctype>

#include <nlohmann/json.hpp>
#include <tbb/parallel_for.h>

#include "engine/error.h"
#include "formats/gltf_writer.h"
#include "io/atomic_file.h"
#include "io/sequence.h"

namespace surfstream {

namespace fs = std::filesystem;

namespace {

std::string chunk_stem(const std::string& file) {
  return fs::path(file).stem().string();  // "frames/000001/b_1_-2_3.drc" -> "b_1_-2_3"
}

}  // namespace

void export_glb(const ChunkCacheReader& reader, int64_t frame, const fs::path& out_file) {
  const Manifest& m = reader.manifest();
  if (frame == -1) {
    if (m.frames.empty())
      throw Error(Stage::input, reader.outdir().string() + ": the cache holds no frames");
    frame = m.frames.front().index;
  }
  const FrameRecord* f = m.find_frame(frame);
  if (!f)
    throw Error(Stage::input, reader.outdir().string() + ": frame " + std::to_string(frame) +
                                  " is not in the cache");
  if (!f->complete)
    throw Error(Stage::input, reader.outdir().string() + ": frame " + std::to_string(frame) +
                                  " is incomplete");
  const size_t n = f->chunks.size();
  std::vector<std::vector<uint8_t>> bytes(n);
  std::vector<GltfDracoPrimitive> prims(n);
  tbb::parallel_for(size_t(0), n, [&](size_t i) {
    const ChunkRecord& c = f->chunks[i];
    bytes[i] = reader.read_chunk_verified(c);
    try {
      prims[i].info = inspect_draco_chunk(bytes[i]);
    } catch (const Error& e) {
      throw Error(Stage::input, (reader.outdir() / c.file).string() + ": " + e.what());
    }
    prims[i].drc = bytes[i];
    prims[i].name = chunk_stem(c.file);
  });
  GltfSceneOptions opt;
  opt.name = "surfstream frame " + std::to_string(frame);
  opt.up_axis = m.header.up_axis;
  nlohmann::json extras = {{"surfstream_frame", frame},
                           {"method", m.header.method},
                           {"source", f->source},
                           {"units", m.header.units ? nlohmann::json(*m.header.units) : nlohmann::json()},
                           {"up_axis", m.header.up_axis ? nlohmann::json(*m.header.up_axis)
                                                        : nlohmann::json()}};
  opt.extras_json = extras.dump();
  const PointSet points = reader.load_frame_points(frame);  // spray (--spray), often none
  opt.points = &points;
  write_file_atomic(out_file, [&](std::ostream& os) { write_glb_draco(os, prims, opt); });
}

}  // namespace surfstream
