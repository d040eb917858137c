// chunk_records.h — a frame's chunk records while its bricks run, packed: 56 B per record (brick
// key, counts, hash and the float bounding box, in blocks of 1024) that become ChunkRecords
// (~200 B with the file name on the heap) only when the frame completes. At 100M particles a
// frame's 8k records take ~0.45 MB instead of ~1.6 MB, and no per-record string stays allocated
// among the bricks' buffers. A record the packing cannot hold exactly (a file name other than
// chunk_file_name(frame, brick), a count over 32 bits, a box value that is not a float, a brick
// outside the key range, one with levels of detail) is kept whole.
#pragma once
#include <cstdint>
#include <memory>
#include <vector>

#include "io/manifest.h"

namespace surfstream {

class FrameChunkRecords {
 public:
  explicit FrameChunkRecords(int64_t frame) : frame_(frame) {}
  void add(const ChunkRecord& c);
  size_t size() const { return n_ + whole_.size(); }
  /// Sum of the records' chunk bytes.
  uint64_t bytes() const { return bytes_; }
  /// Every record, unpacked (packed ones first, each group in the order added); empties this.
  std::vector<ChunkRecord> take();

 private:
  struct Packed {
    uint64_t key, xxh64, bytes;
    uint32_t vertices, triangles;
    float bbox[6];  // lo x, y, z, hi x, y, z
  };
  static constexpr size_t kBlock = 1024;
  int64_t frame_;
  std::vector<std::unique_ptr<Packed[]>> blocks_;
  size_t n_ = 0;
  uint64_t bytes_ = 0;
  std::vector<ChunkRecord> whole_;
};

}  // namespace surfstream
