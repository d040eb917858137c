// libFuzzer target: the export loader path — a fixed cache (manifest.json listing one chunk
// with its size and xxh64, written once per process by ChunkCacheWriter) whose chunk file is
// replaced by the input. Only inputs matching the manifest's size and hash pass
// ChunkCacheReader::read_chunk_verified and reach Draco (inspect_draco_chunk = decode_draco_chunk)
// and the GLB builder; every other input must be rejected with Error before any decoding.
// Debian's libdraco is not instrumented: the hash gate is what keeps fuzzed bytes out of it.
#include <xxhash.h>

#include <cstdlib>
#include <filesystem>

#include "formats/gltf_writer.h"
#include "fuzz_common.h"
#include "fuzz_seed_chunk.h"
#include "io/chunk_cache.h"

using namespace surfstream;
namespace fs = std::filesystem;

namespace {

struct FixedCache {
  fs::path dir;
  ChunkRecord rec;
  ChunkCacheReader reader;
};

FixedCache& cache() {
  static FixedCache* c = [] {
    auto* fc = new FixedCache;
    fc->dir = fuzz::scratch_dir("cache");
    fuzz::write_seed_cache(fc->dir);
    fc->reader.open(fc->dir);
    fc->rec = fc->reader.manifest().frames.at(0).chunks.at(0);
    return fc;
  }();
  return *c;
}

}  // namespace

// SURFSTREAM_FUZZ_WRITE_SEED=<file>: writes the fixed chunk there (fuzz/make_corpus.py's seed).
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  if (const char* seed = std::getenv("SURFSTREAM_FUZZ_WRITE_SEED")) {
    const std::vector<uint8_t> drc = fuzz::seed_chunk();
    std::FILE* f = std::fopen(seed, "wb");
    if (!f || std::fwrite(drc.data(), 1, drc.size(), f) != drc.size()) std::abort();
    std::fclose(f);
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FixedCache& c = cache();
  {
    std::FILE* f = std::fopen((c.dir / c.rec.file).c_str(), "wb");
    if (!f) std::abort();
    if (size && std::fwrite(data, 1, size, f) != size) std::abort();
    std::fclose(f);
  }
  const bool matches = size == c.rec.bytes && XXH64(data, size, 0) == c.rec.xxh64;
  std::vector<uint8_t> bytes;
  try {
    bytes = c.reader.read_chunk_verified(c.rec);
  } catch (const Error&) {
    if (matches) std::abort();  // a chunk matching the manifest must be accepted
    return 0;
  }
  if (!matches) std::abort();  // the gate let a non-matching chunk through
  GltfDracoPrimitive p;
  p.drc = bytes;
  p.info = inspect_draco_chunk(bytes);  // the committed chunk: must decode
  const std::vector<uint8_t> glb = build_glb_draco(std::span<const GltfDracoPrimitive>(&p, 1));
  if (glb.size() < 28 || glb.size() % 4 != 0) std::abort();
  return 0;
}
