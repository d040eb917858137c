// spill_bins.h — particles binned by home brick, in memory while they fit, spilled otherwise.
// Binning streams blocks once; when the buffers exceed their budget the largest bins are
// detached (at 2/3 of it, down to 1/3) and written by TBB tasks as zstd frames of byte-shuffled
// float SoA (xxh64 each) into a few segment files with an in-memory index. Which particles go
// into which frame is decided by add() alone (serial, input order), so frames are the same for
// any thread count; a brick gathers through the engine's one gather_brick, identical to the
// in-core path whatever was spilled. Everything buffered or in flight counts against the
// budget. After finish() the bins are a compact table (sorted keys, a CSR list of 16-byte
// frame extents, buffers of bins still in memory). Details: docs/guide.md.
#pragma once
#include <atomic>
#include <cstdint>
#include <filesystem>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <unordered_map>
#include <vector>

#include <tbb/task_group.h>

#include "engine/particle_bins.h"

namespace surfstream {

struct SpillSettings {
  std::filesystem::path work_dir;          ///< segment files go here (created on first flush)
  uint64_t buffer_budget = 256ull << 20;   ///< bytes of bin buffers (capacity) before flushing
  uint64_t cache_budget = 64ull << 20;     ///< bytes of decoded spilled bins kept for gathers
  uint64_t segment_bytes = 256ull << 20;   ///< rotate segment files at this size
  int zstd_level = 1;
  bool keep_work = false;                  ///< keep the work directory on destruction
};

struct SpillStats {
  uint64_t particles = 0, flushes = 0, frames = 0, raw_bytes = 0, spilled_bytes = 0;
  /// Buffered + detached (in flight) + flush scratch, bytes; and the bin table after finish.
  uint64_t buffer_high_water = 0, cache_high_water = 0, decoded_frames = 0, table_bytes = 0;
  size_t bins = 0, max_bin = 0, max_gather = 0;
};

/// Every brick within `reach` bricks (per axis) of a bin of `keys` (ascending pack_index3 keys,
/// `totals` particles each), ascending by key; max_gather (may be null): the most particles
/// the bins within reach of one brick hold. SpillBins::bricks() is this of its bins.
std::vector<Index3> bricks_within_reach(const std::vector<uint64_t>& keys,
                                       const std::vector<uint32_t>& totals, int64_t reach,
                                       size_t* max_gather = nullptr);

class SpillBins final : public BrickSource {
 public:
  /// `carried`: what every particle carries besides its position (id, velocity, density).
  SpillBins(const BrickPlan& plan, const SpillSettings& settings, AttributeSet carried);
  SpillBins(const BrickPlan& plan, const SpillSettings& settings, bool with_ids)
      : SpillBins(plan, settings, AttributeSet{with_ids, false, false}) {}
  ~SpillBins() noexcept override;

  /// Routes a block of lattice-relative particles to their home bins (single-threaded).
  void add(const float* x, const float* y, const float* z, const int64_t* id, size_t n);
  /// The same with keys[i] = home_brick_keys(...) already computed (e.g. in parallel).
  void add(const float* x, const float* y, const float* z, const int64_t* id, size_t n,
           const uint64_t* keys);
  /// Same, for a block carrying the attributes of `carried` (the others are ignored; a missing
  /// carried array counts as zeros); keys as above, or null to compute them here.
  void add(const LatticeParticles& block, const uint64_t* keys = nullptr);
  /// Bytes one buffered particle takes (positions + carried attributes).
  size_t bytes_per_particle() const { return lattice_particle_bytes(carried_); }
  /// Ends binning (may be called again, with a smaller budget): waits for the flush tasks,
  /// flushes buffers until the resident ones fit `resident_budget`, builds the compact bin
  /// table and the brick list. Returns the bytes still resident. add() must not follow.
  uint64_t finish(uint64_t resident_budget);

  const std::vector<Index3>& bricks() const override { return bricks_; }
  const std::vector<uint64_t>& bin_keys() const override { return keys_; }
  ParticleSpan bin(size_t i, BinHold& hold) const override;  // thread-safe
  /// Particles of bin bin_keys()[i] (after finish()).
  uint32_t bin_particles(size_t i) const { return totals_[i]; }
  const BrickPlan& plan() const override { return plan_; }
  /// Upper bound of particles one gather can return (sum of the bins within reach).
  size_t max_gather() const { return stats_.max_gather; }
  SpillStats stats() const;
  uint64_t resident_bytes() const { return resident_; }
  /// Removes the work directory (unless keep_work).
  void cleanup();
  /// Frees the resident particle buffers and the decoded cache once no brick will gather
  /// again (the mesh-smoothing pass 2 reads meshes only); resident_bytes() keeps its value for
  /// the stats. gather() must not be called afterwards.
  void release_particles();

 private:
  struct Extent {  // one spilled frame of a bin, 16 B (the table holds one per frame)
    static constexpr int kOffsetBits = 40;  // 1 TiB per segment, 16M segments
    uint64_t place;                         // offset in its segment | segment << kOffsetBits
    uint32_t size, count;
    uint64_t offset() const { return place & ((uint64_t(1) << kOffsetBits) - 1); }
    uint32_t segment() const { return uint32_t(place >> kOffsetBits); }
  };
  struct FrameRef {
    uint64_t key;
    Extent e;
  };
  // While binning, a bin's unspilled particles are a chain of fixed-size chunks (SoA arrays of
  // kChunkParticles) carved from slabs that are freed whole by finish(): appending never
  // reallocates or copies, and the heap does not fragment into per-bin vectors.
  struct Chunk {
    Chunk* next;
    uint32_t n;
  };
  struct Bin {
    Chunk *head = nullptr, *tail = nullptr;
    uint32_t chunks = 0;       // in the chain
    uint32_t buffered = 0;     // particles in the chain
    uint64_t total = 0;
  };
  struct FlushJob;
  struct Compressor;
  struct Decoded;
  void add_span(const ParticleSpan& s, const uint64_t* keys);
  /// Detaches the largest buffers until the resident ones take at most `target` bytes and
  /// hands them to flush tasks (batches of about kBatchBytes raw).
  void flush_largest(uint64_t target);
  void run_job(FlushJob& job);
  /// Waits for every flush task; rethrows the first failure.
  void drain();
  void build_table();
  uint64_t buffer_bytes(const LatticeParticles& b) const {
    return uint64_t(b.x.capacity()) * bytes_per_particle();
  }
  Chunk* take_chunk();
  void give_chain(Chunk* head, Chunk* tail);
  /// Writes the shuffled payload of a chain of n particles (same layout as shuffle()).
  void shuffle_chain(const Chunk* head, size_t n, uint8_t* out) const;
  void chain_to_particles(const Chunk* head, size_t n, LatticeParticles& out) const;
  uint8_t* array_of(Chunk* c, int a) const { return reinterpret_cast<uint8_t*>(c) + array_offset_[a]; }
  const uint8_t* array_of(const Chunk* c, int a) const {
    return reinterpret_cast<const uint8_t*>(c) + array_offset_[a];
  }
  class MappingPool;
  struct DecodedBin;
  std::shared_ptr<const DecodedBin> load_extents(uint64_t key, size_t bin) const;
  void note_high_water();

  BrickPlan plan_;
  SpillSettings settings_;
  AttributeSet carried_;
  // Binning: bins by key (emptied by finish()).
  std::unordered_map<uint64_t, Bin> bins_;
  // Chunk layout: arrays x, y, z[, vx, vy, vz][, density] (4 B each), then id (8 B), each of
  // kChunkParticles elements at array_offset_[a]; float arrays first, id last (index nfloat_).
  int nfloat_ = 3;
  size_t array_offset_[8] = {};
  size_t chunk_bytes_ = 0;
  std::mutex chunk_mutex_;                      // free_chunks_, slabs_
  std::vector<Chunk*> free_chunks_;             // given back by the flush tasks
  std::vector<Chunk*> route_free_;              // add()'s own
  std::vector<std::unique_ptr<uint8_t[]>> slabs_;
  std::atomic<uint64_t> slab_bytes_{0};
  // After finish(): the compact table. keys_ sorted; bin i's frames are
  // extents_[first_extent_[i], first_extent_[i + 1]) in flush order; resident_bins_ holds the
  // buffers of bins with a part still in memory.
  std::vector<uint64_t> keys_;
  std::vector<uint32_t> totals_;  // particles per bin
  std::vector<uint32_t> first_extent_;
  std::vector<Extent> extents_;
  std::unordered_map<uint64_t, LatticeParticles> resident_bins_;
  uint64_t buffered_ = 0, resident_ = 0;
  std::vector<Index3> bricks_;
  // Flushing: tasks, their jobs in issue order (a finished job keeps only its frame list).
  tbb::task_group flush_tasks_;
  std::vector<std::unique_ptr<FlushJob>> jobs_;
  std::atomic<uint64_t> in_flight_{0};  // detached buffer bytes not yet written
  std::atomic<uint64_t> scratch_{0};    // the flush tasks' scratch, bytes
  std::mutex pool_mutex_;
  std::vector<std::unique_ptr<Compressor>> pool_;  // idle compressors
  std::mutex segment_mutex_;            // segment_fds_, segment_size_, work_created_
  std::vector<int> segment_fds_;
  uint64_t segment_size_ = 0;
  bool work_created_ = false;
  SpillStats stats_;

  // Decoded-bin cache for gathers (LRU, bounded by cache_budget).
  std::shared_ptr<MappingPool> mappings_;  // the decoded bins' memory (1/16 of the cache budget)
  mutable std::mutex cache_mutex_;
  mutable std::list<uint64_t> lru_;
  mutable std::unordered_map<uint64_t, std::pair<std::shared_ptr<const DecodedBin>,
                                                 std::list<uint64_t>::iterator>> cache_;
  mutable uint64_t cache_bytes_ = 0, cache_high_ = 0, decoded_ = 0;
};

}  // namespace surfstream
