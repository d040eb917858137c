// Packed chunk records. See chunk_records.h.
#include "io/job/chunk_records.h"

#include "engine/particle_bins.h"
#include "io/chunk_cache.h"

namespace surfstream {

void FrameChunkRecords::add(const ChunkRecord& c) {
  bytes_ += c.bytes;
  Packed p;
  p.key = pack_index3(c.brick);
  p.xxh64 = c.xxh64;
  p.bytes = c.bytes;
  p.vertices = uint32_t(c.vertices);
  p.triangles = uint32_t(c.triangles);
  bool exact =
      unpack_index3(p.key) == c.brick && p.vertices == c.vertices && p.triangles == c.triangles;
  for (int k = 0; k < 2; ++k)
    for (int a = 0; a < 3; ++a) {
      p.bbox[3 * k + a] = float(c.bbox[k][a]);
      exact = exact && double(p.bbox[3 * k + a]) == c.bbox[k][a];
    }
  if (!exact || !c.lod.empty() || c.file != chunk_file_name(frame_, c.brick)) {
    whole_.push_back(c);
    return;
  }
  if (n_ % kBlock == 0) blocks_.push_back(std::make_unique<Packed[]>(kBlock));
  blocks_[n_ / kBlock][n_ % kBlock] = p;
  ++n_;
}

std::vector<ChunkRecord> FrameChunkRecords::take() {
  std::vector<ChunkRecord> out;
  out.reserve(size());
  for (size_t i = 0; i < n_; ++i) {
    const Packed& p = blocks_[i / kBlock][i % kBlock];
    ChunkRecord& c = out.emplace_back();
    c.brick = unpack_index3(p.key);
    c.file = chunk_file_name(frame_, c.brick);
    c.vertices = p.vertices;
    c.triangles = p.triangles;
    c.bytes = p.bytes;
    for (int k = 0; k < 2; ++k)
      for (int a = 0; a < 3; ++a) c.bbox[k][a] = double(p.bbox[3 * k + a]);
    c.xxh64 = p.xxh64;
  }
  for (ChunkRecord& c : whole_) out.push_back(std::move(c));
  blocks_.clear();
  std::vector<ChunkRecord>().swap(whole_);
  n_ = 0;
  bytes_ = 0;
  return out;
}

}  // namespace surfstream
