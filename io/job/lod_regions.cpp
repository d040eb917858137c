// Merged coarser levels per region of bricks. See lod_regions.h.
#include "io/job/lod_regions.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <map>
#include <mutex>

#include "engine/error.h"
#include "engine/mesh/mesh_lod.h"
#include "formats/draco_chunk.h"
#include "io/job/signals.h"

namespace surfstream {

BBox bbox_of_mesh(const BrickMesh& m) {
  BBox box;
  for (int a = 0; a < 3; ++a) {
    box[0][a] = INFINITY;
    box[1][a] = -INFINITY;
  }
  for (size_t v = 0; v < m.vertex_count(); ++v)
    for (int a = 0; a < 3; ++a) {
      box[0][a] = std::min(box[0][a], double(m.positions[3 * v + a]));
      box[1][a] = std::max(box[1][a], double(m.positions[3 * v + a]));
    }
  return box;
}

std::vector<LodRecord> write_lod_levels(ChunkCacheWriter& cache, int64_t frame, const Index3& at,
                                        bool region, const std::vector<LodLevel>& levels,
                                        const Quantization& q,
                                        const std::vector<AttributeQuantization>& attributes,
                                        double dx) {
  std::vector<LodRecord> out;
  for (size_t k = 0; k < levels.size(); ++k) {
    const BrickMesh& m = levels[k].mesh;
    const int level = int(k) + 1;
    size_t nv = 0;
    const std::vector<uint8_t> drc = encode_draco_chunk(m, q, kDracoMeshEncoder, attributes, &nv);
    const ChunkRecord l = cache.write_chunk(
        frame, at, drc, nv, m.triangle_count(), bbox_of_mesh(m),
        region ? region_file_name(frame, at, level) : lod_file_name(frame, at, level));
    out.push_back({level, l.file, l.vertices, l.triangles, l.bytes, l.bbox, l.xxh64,
                   levels[k].error / dx});
  }
  return out;
}

uint64_t lod_region_bytes(uint64_t vertices, uint64_t triangles) {
  // A mesh of v vertices and t triangles is ~40 B/vertex (position, normal, key, remap) and
  // 12 B/triangle: decoded parts + welded copy + the BrickMesh + per-component copies and
  // meshoptimizer's arrays + the error grids + a level and its encoder (~4x) ≈ 8 meshes.
  return 8 * (40 * vertices + 12 * triangles) + (uint64_t(1) << 20);
}

namespace {

/// Admits regions while their estimated bytes fit the budget (always at least one).
class ByteGate {
 public:
  explicit ByteGate(uint64_t budget) : budget_(budget) {}
  void acquire(uint64_t n) {
    std::unique_lock<std::mutex> lock(m_);
    cv_.wait(lock, [&] { return used_ == 0 || used_ + n <= budget_; });
    used_ += n;
  }
  void release(uint64_t n) {
    {
      std::lock_guard<std::mutex> lock(m_);
      used_ -= n;
    }
    cv_.notify_all();
  }

 private:
  uint64_t budget_, used_ = 0;
  std::mutex m_;
  std::condition_variable cv_;
};

/// The region's level-0 chunks decoded and welded into one canonical BrickMesh (keys: the
/// welded vertex order, which is by position bits).
BrickMesh welded_region(const std::filesystem::path& outdir, const std::vector<const ChunkRecord*>& recs) {
  std::vector<DecodedMesh> parts;
  parts.reserve(recs.size());
  for (const ChunkRecord* c : recs) parts.push_back(read_mesh_chunk(outdir, *c));
  DecodedMesh w = weld_decoded_parts(parts);
  BrickMesh m;
  m.keys.resize(w.vertex_count());
  for (size_t v = 0; v < m.keys.size(); ++v) m.keys[v] = v;
  m.positions = std::move(w.positions);
  m.normals = std::move(w.normals);
  m.triangles = std::move(w.triangles);
  m.attributes = std::move(w.attributes);
  return m;
}

}  // namespace

std::vector<RegionRecord> write_lod_regions(ChunkCacheWriter& cache, int64_t frame,
                                            const std::vector<ChunkRecord>& chunks,
                                            const Quantization& q,
                                            const std::vector<AttributeQuantization>& attributes,
                                            const LodRegionSettings& s) {
  std::map<Index3, std::vector<const ChunkRecord*>> by_region;
  for (const ChunkRecord& c : chunks) by_region[region_of(c.brick, s.bricks)].push_back(&c);
  std::vector<std::pair<Index3, std::vector<const ChunkRecord*>>> regions(by_region.begin(),
                                                                          by_region.end());
  std::vector<uint64_t> need(regions.size());
  for (size_t i = 0; i < regions.size(); ++i) {
    uint64_t v = 0, t = 0;
    for (const ChunkRecord* c : regions[i].second) v += c->vertices, t += c->triangles;
    need[i] = lod_region_bytes(v, t);
    if (need[i] > s.budget)
      throw Error(Stage::settings,
                  "--lod-region " + std::to_string(s.bricks) + ": a region of frame " +
                      std::to_string(frame) + " needs about " + std::to_string(need[i] >> 20) +
                      " MiB, more than the memory budget leaves (" +
                      std::to_string(s.budget >> 20) + " MiB); use a smaller --lod-region");
  }
  std::vector<RegionRecord> out(regions.size());
  ByteGate gate(s.budget);
  tbb::parallel_for(size_t(0), regions.size(), [&](size_t i) {
    if (stop_requested()) return;  // SIGINT / SIGTERM: the frame stays incomplete
    gate.acquire(need[i]);
    struct Release {
      ByteGate& g;
      uint64_t n;
      ~Release() { g.release(n); }
    } release{gate, need[i]};
    RegionRecord& r = out[i];
    r.region = regions[i].first;
    r.bricks = s.bricks;
    const BrickMesh level0 = welded_region(cache.outdir(), regions[i].second);
    const std::vector<LodLevel> levels =
        build_lod_levels(level0, {.levels = s.levels, .dx = s.dx, .split = true});
    r.lod = write_lod_levels(cache, frame, r.region, true, levels, q, attributes, s.dx);
  }, tbb::simple_partitioner());
  if (stop_requested())
    interrupted("in frame " + std::to_string(frame) + " while merging the levels of detail");
  return out;
}

}  // namespace surfstream
