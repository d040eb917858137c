// Per-particle quantities and the pass that computes them. See particle_quantities.h.
#include "engine/particle_quantities.h"

#include <tbb/parallel_pipeline.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cstring>
#include <sstream>

#include "engine/error.h"
#include "engine/record_spill.h"
#include "engine/neighbor_grid.h"

namespace surfstream {

std::string WeightedNeighborCountQuantity::signature() const {
  std::ostringstream s;
  s.precision(17);
  s << "weighted_neighbor_count R=" << radius_;
  return s.str();
}

void WeightedNeighborCountQuantity::compute(int, const Lattice&, const LatticeParticles& p,
                                            std::span<const uint32_t> targets,
                                            std::span<float> out) const {
  NeighborGrid grid;
  grid.build(p, radius_);
  std::vector<uint32_t> scratch;
  for (size_t t = 0; t < targets.size(); ++t)
    out[t] = float(weighted_neighbor_count(grid, targets[t], radius_, scratch));
}

ParticleQuantityStore::ParticleQuantityStore(size_t bins, uint32_t channels,
                                             uint64_t resident_budget,
                                             std::unique_ptr<RecordSpill> spill,
                                             uint64_t cache_budget)
    : channels_(channels), budget_(resident_budget), cache_budget_(cache_budget),
      spill_(std::move(spill)),
      resident_(bins), spilled_(bins, 0) {
  if (channels == 0) throw Error(Stage::field, "a per-particle quantity needs ≥ 1 channel");
}

ParticleQuantityStore::~ParticleQuantityStore() = default;

void ParticleQuantityStore::put(size_t bin, std::span<const float> values) {
  const uint64_t bytes = values.size() * sizeof(float);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!spill_ || resident_bytes_ + bytes <= budget_) {
      resident_[bin] = std::make_shared<const std::vector<float>>(values.begin(), values.end());
      resident_bytes_ += bytes;
      return;
    }
  }
  const uint64_t on_disk = spill_->write(
      bin, {reinterpret_cast<const uint8_t*>(values.data()), size_t(bytes)});
  std::lock_guard<std::mutex> lock(mutex_);
  spilled_[bin] = 1;
  spilled_bytes_ += on_disk;
}

std::shared_ptr<const std::vector<float>> ParticleQuantityStore::get(size_t bin) const {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!spilled_[bin])
      return resident_[bin] ? resident_[bin] : std::make_shared<const std::vector<float>>();
    auto it = cache_.find(bin);
    if (it != cache_.end()) {
      lru_.splice(lru_.begin(), lru_, it->second.second);
      return it->second.first;
    }
  }
  std::vector<uint8_t> raw;
  spill_->read(bin, raw);
  if (raw.size() % sizeof(float) != 0)
    throw Error(Stage::input, "corrupt per-particle quantity record (length)");
  auto out = std::make_shared<std::vector<float>>(raw.size() / sizeof(float));
  if (!raw.empty()) std::memcpy(out->data(), raw.data(), raw.size());
  const uint64_t bytes = raw.size();
  std::lock_guard<std::mutex> lock(mutex_);
  if (bytes > cache_budget_ || cache_.count(bin)) return out;
  while (cache_bytes_ + bytes > cache_budget_ && !lru_.empty()) {
    auto v = cache_.find(lru_.back());
    cache_bytes_ -= v->second.first->size() * sizeof(float);
    cache_.erase(v);
    lru_.pop_back();
  }
  lru_.push_front(bin);
  cache_[bin] = {out, lru_.begin()};
  cache_bytes_ += bytes;
  cache_high_ = std::max(cache_high_, cache_bytes_);
  return out;
}

uint64_t ParticleQuantityStore::cache_high_water() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return cache_high_;
}

uint64_t ParticleQuantityStore::resident_bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return resident_bytes_;
}

uint64_t ParticleQuantityStore::spilled_bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return spilled_bytes_;
}

}  // namespace surfstream
