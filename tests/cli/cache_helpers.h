// Reading a cache back in the CLI tests: a frame welded as `export` welds it, and the chunk
// list (file name and xxh64 of every chunk) for byte-for-byte comparisons between runs.
#pragma once
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "io/chunk_cache.h"
#include "io/manifest.h"

namespace surfstream::testing {

/// The welded mesh of `frame` (default: the cache's first frame).
inline DecodedMesh welded(const std::filesystem::path& dir, int64_t frame = -1) {
  ChunkCacheReader r(dir);
  if (frame < 0) frame = r.manifest().frames.at(0).index;
  return r.load_frame_welded(frame);
}

/// A decoded chunk as a BrickMesh (positions and triangles; keys only sized) for the LOD
/// error measurement.
inline BrickMesh as_brick_mesh(const DecodedMesh& d) {
  BrickMesh m;
  m.positions = d.positions;
  m.triangles = d.triangles;
  m.keys.resize(d.vertex_count());
  return m;
}

/// "file:xxh64" of every chunk of every frame (of `frame` alone when it is >= 0).
inline std::vector<std::string> chunk_hashes(const std::filesystem::path& dir, int64_t frame = -1) {
  ChunkCacheReader r(dir);
  std::vector<std::string> h;
  for (const FrameRecord& f : r.manifest().frames)
    if (frame < 0 || f.index == frame)
      for (const ChunkRecord& c : f.chunks) h.push_back(c.file + ":" + hex16(c.xxh64));
  return h;
}

}  // namespace surfstream::testing
