// fuzz_seed_chunk.h — the fixed tiny Draco chunk (a closed tetrahedron with normals, encoded by
// encode_draco_chunk) and the one-chunk cache listing it that fuzz_chunk_load and
// fuzz_chunk_decode use; fuzz_chunk_load writes the same bytes as its seed.
#pragma once
#include <cmath>
#include <cstdint>
#include <vector>

#include "engine/mesh/brick_mesh.h"
#include "engine/quantization.h"
#include "formats/draco_chunk.h"
#include "io/chunk_cache.h"

namespace surfstream::fuzz {

inline Quantization seed_quantization() {
  Lattice lat;
  lat.dx = 0.25;
  return make_quantization(lat, {0.0, 0.0, 0.0}, {1.0, 1.0, 1.0});
}

inline std::vector<uint8_t> seed_chunk() {
  BrickMesh m;
  const float p[4][3] = {{0.f, 0.f, 0.f}, {1.f, 0.f, 0.f}, {0.f, 1.f, 0.f}, {0.f, 0.f, 1.f}};
  for (int v = 0; v < 4; ++v) {
    m.keys.push_back(uint64_t(v));
    for (int a = 0; a < 3; ++a) m.positions.push_back(p[v][a]);
    const float c = 0.5773502691896258f;  // 1/sqrt(3): (p - centroid) direction is enough here
    const float n[3] = {p[v][0] - 0.25f, p[v][1] - 0.25f, p[v][2] - 0.25f};
    const float len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (int a = 0; a < 3; ++a) m.normals.push_back(len > 0 ? n[a] / len : c);
  }
  m.triangles = {0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3};
  return encode_draco_chunk(m, seed_quantization());
}

/// Writes a cache into `dir` with one complete frame 0 listing the seed chunk at brick 0,0,0
/// (size, xxh64, counts); returns its manifest.
inline Manifest write_seed_cache(const std::filesystem::path& dir) {
  ManifestHeader h;
  h.lattice.dx = 0.25;
  h.brick_cells = 32;
  h.method = "zb05";
  ChunkCacheWriter w(dir, /*overwrite=*/true, h);
  const std::vector<uint8_t> drc = seed_chunk();
  const DecodedMesh d = decode_draco_chunk(drc);
  FrameRecord f;
  f.index = 0;
  f.quantization = seed_quantization();
  f.chunks.push_back(w.write_chunk(0, {0, 0, 0}, drc, d.vertex_count(), d.triangle_count(),
                                   BBox{{{0, 0, 0}, {1, 1, 1}}}));
  w.complete_frame(f);
  return w.manifest();
}

}  // namespace surfstream::fuzz
