// spill_bins.h — particles binned by home brick, in memory while they fit, spilled otherwise.
// Binning streams blocks once; each bin's buffer is flushed (largest first, when the buffers
// exceed their budget) as zstd frames of byte-shuffled float SoA, with an xxh64 per frame, into a
// few segment files with an in-memory index. Carried attributes (velocity, density: only those a
// run asked for) are more float arrays of the same frame. A brick gathers its bins through the
// engine's one
// gather_brick, so the result is identical to the in-core path whatever was spilled.
#pragma once
#include <cstdint>
#include <filesystem>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <unordered_map>
#include <vector>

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
  uint64_t buffer_high_water = 0, cache_high_water = 0, decoded_frames = 0;
  size_t bins = 0, max_bin = 0, max_gather = 0;
};

class SpillBins final : public BrickSource {
 public:
  /// `carried`: what every particle carries besides its position (id, velocity, density).
  SpillBins(const BrickPlan& plan, const SpillSettings& settings, AttributeSet carried);
  SpillBins(const BrickPlan& plan, const SpillSettings& settings, bool with_ids)
      : SpillBins(plan, settings, AttributeSet{with_ids, false, false}) {}
  ~SpillBins() override;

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
  /// Ends binning: flushes buffers until the resident ones fit `resident_budget`, and builds
  /// the brick list. Returns the bytes still resident.
  uint64_t finish(uint64_t resident_budget);

  const std::vector<Index3>& bricks() const override { return bricks_; }
  const std::vector<uint64_t>& bin_keys() const override { return bin_keys_; }
  ParticleSpan bin(size_t i, BinHold& hold) const override;  // thread-safe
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
  struct Extent {
    uint32_t segment;
    uint64_t offset, size;
    uint32_t count;
  };
  struct Bin {
    LatticeParticles buffer;   // not yet spilled (after finish: the resident part)
    std::vector<Extent> extents;
    size_t total = 0;
  };
  struct Decoded;
  void flush(uint64_t key, Bin& bin);
  void add_span(const ParticleSpan& s, const uint64_t* keys);
  std::shared_ptr<const LatticeParticles> load_extents(uint64_t key, const Bin& bin) const;

  BrickPlan plan_;
  SpillSettings settings_;
  AttributeSet carried_;
  std::unordered_map<uint64_t, Bin> bins_;
  uint64_t buffered_ = 0, resident_ = 0;
  std::vector<Index3> bricks_;
  std::vector<uint64_t> bin_keys_;  // sorted keys of bins_ (built by finish)
  std::vector<int> segment_fds_;
  uint64_t segment_size_ = 0;
  bool work_created_ = false;
  void* cctx_ = nullptr;
  SpillStats stats_;
  std::vector<uint8_t> scratch_, packed_;

  // Decoded-bin cache for gathers (LRU, bounded by cache_budget).
  mutable std::mutex cache_mutex_;
  mutable std::list<uint64_t> lru_;
  mutable std::unordered_map<uint64_t, std::pair<std::shared_ptr<const LatticeParticles>,
                                                 std::list<uint64_t>::iterator>> cache_;
  mutable uint64_t cache_bytes_ = 0, cache_high_ = 0, decoded_ = 0;
};

}  // namespace surfstream
