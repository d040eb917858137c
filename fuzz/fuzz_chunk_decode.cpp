// libFuzzer target: arbitrary chunk bytes through the decode paths `export` and `verify` use.
// A fixed one-chunk cache (frame 0, brick 0,0,0) whose chunk file and manifest record are
// rewritten per input. The first byte picks the mode:
//   0: the bytes as they are, the manifest's size and xxh64 made to match (header may be bad);
//   1: a valid Draco mesh header (the seed chunk's first 11 bytes) + the bytes, hash matching;
//   2: mode 1's chunk with a stale manifest hash: every path must refuse it before decoding.
// Paths: ChunkCacheReader::load_frame_welded (export .ply/.obj), export_glb's
// read_chunk_verified + inspect_draco_chunk + build_glb_draco, and verify_cache. Invariants: a
// decoded mesh has every index < its vertex count and only finite values; the .glb path never
// accepts a chunk the .ply path refuses; verify never throws and reports a fault whenever
// export refused the chunk (mode 2: always).
#include <xxhash.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "formats/gltf_writer.h"
#include "fuzz_common.h"
#include "fuzz_seed_chunk.h"
#include "io/chunk_cache.h"
#include "io/manifest.h"
#include "io/verify.h"

using namespace surfstream;
namespace fs = std::filesystem;

namespace {

struct Fixed {
  fs::path dir;
  Manifest manifest;  // the one-chunk manifest, its record rewritten per input
  std::vector<uint8_t> seed;
};

Fixed& fixed() {
  static Fixed* f = [] {
    auto* c = new Fixed;
    c->dir = fuzz::scratch_dir("decode");
    c->manifest = fuzz::write_seed_cache(c->dir);
    c->seed = fuzz::seed_chunk();
    return c;
  }();
  return *f;
}

[[noreturn]] void fail(const char* what) {
  std::fprintf(stderr, "fuzz_chunk_decode: invariant violated: %s\n", what);
  std::abort();
}

void check_mesh(const DecodedMesh& m) {
  const size_t nv = m.vertex_count();
  if (m.positions.size() != 3 * nv || m.triangles.size() % 3) fail("array sizes");
  if (!m.normals.empty() && m.normals.size() != 3 * nv) fail("normal count");
  for (uint32_t i : m.triangles)
    if (i >= nv) fail("triangle index out of range");
  for (float x : m.positions)
    if (!std::isfinite(x)) fail("non-finite position");
  for (float x : m.normals)
    if (!std::isfinite(x)) fail("non-finite normal");
  for (const VertexAttribute& a : m.attributes) {
    if (a.components < 1 || a.values.size() != nv * size_t(a.components)) fail("attribute size");
    for (float x : a.values)
      if (!std::isfinite(x)) fail("non-finite attribute value");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  Fixed& c = fixed();
  if (size == 0) return 0;
  const int mode = data[0] % 3;
  std::vector<uint8_t> chunk;
  if (mode != 0) chunk.assign(c.seed.begin(), c.seed.begin() + 11);
  chunk.insert(chunk.end(), data + 1, data + size);

  ChunkRecord& rec = c.manifest.frames.at(0).chunks.at(0);
  rec.bytes = chunk.size();
  rec.xxh64 = XXH64(chunk.data(), chunk.size(), 0);
  if (mode == 2) rec.xxh64 ^= 0x9e3779b97f4a7c15ull;  // stale: must be refused
  {
    std::FILE* f = std::fopen((c.dir / rec.file).c_str(), "wb");
    if (!f) std::abort();
    if (!chunk.empty() && std::fwrite(chunk.data(), 1, chunk.size(), f) != chunk.size())
      std::abort();
    std::fclose(f);
  }
  write_manifest_atomic(c.dir / kManifestFileName, c.manifest);

  ChunkCacheReader reader(c.dir);
  // export .ply/.obj: read_chunk_verified + decode_draco_chunk per chunk, then the weld.
  bool welded_ok = false;
  try {
    const DecodedMesh m = reader.load_frame_welded(0);
    check_mesh(m);
    welded_ok = true;
  } catch (const Error&) {
  }
  // export .glb: read_chunk_verified + inspect_draco_chunk, then the GLB builder.
  bool glb_ok = false;
  try {
    const std::vector<uint8_t> bytes = reader.read_chunk_verified(rec);
    if (mode == 2) fail("a chunk with a stale hash passed read_chunk_verified");
    GltfDracoPrimitive p;
    p.drc = bytes;
    p.info = inspect_draco_chunk(bytes);
    const DecodedMesh m = decode_draco_chunk(bytes);  // what verify decodes
    check_mesh(m);
    const std::vector<uint8_t> glb = build_glb_draco(std::span<const GltfDracoPrimitive>(&p, 1));
    if (glb.size() < 28 || glb.size() % 4 != 0) fail("GLB size");
    glb_ok = true;
  } catch (const Error&) {
  }
  if (mode == 2 && (welded_ok || glb_ok)) fail("a chunk with a stale hash was decoded");
  // verify: never throws for a bad cache; a chunk that does not decode is a fault.
  const VerifyReport rep = verify_cache(c.dir, 1);
  if (mode == 2 && rep.ok()) fail("verify accepted a chunk with a stale hash");
  if (glb_ok && !welded_ok) fail("the .glb path decoded a chunk the .ply path refused");
  if (!welded_ok && rep.ok()) fail("verify accepted a chunk export refused");
  return 0;
}
