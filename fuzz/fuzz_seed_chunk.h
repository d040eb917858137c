// fuzz_seed_chunk.h — the fixed tiny Draco chunk (a closed tetrahedron with normals, encoded by
// encode_draco_chunk) that fuzz_chunk_load's fixed manifest lists; fuzz/make_corpus.cpp writes
// the same bytes as that target's seed.
#pragma once
#include <cmath>
#include <cstdint>
#include <vector>

#include "engine/mesh/brick_mesh.h"
#include "engine/quantization.h"
#include "formats/draco_chunk.h"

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

}  // namespace surfstream::fuzz
