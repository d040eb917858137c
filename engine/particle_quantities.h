// particle_quantities.h — per-particle quantities a field method computes once per particle
// (SPH densities, Adams distances, anisotropy matrices), and the store that keeps them beside
// the bins: resident within a budget, spilled through RecordSpill beyond it. The pass that
// computes them over the bins is engine/pipeline/particle_pass.h; gathers then carry each
// particle's quantities with it (LatticeParticles::quantities), so a brick's halo only needs
// the kernel's own support. Memory: channels·4 bytes per particle, resident or spilled.
#pragma once
#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>

#include "engine/brick_plan.h"
#include "engine/particles.h"
#include "engine/record_spill.h"

namespace surfstream {

/// What a field method computes per particle. Implementations are stateless and thread-safe.
class ParticleQuantity {
 public:
  virtual ~ParticleQuantity() = default;
  /// Identifies the quantity and its parameters (a source holding quantities with this
  /// signature needs no new pass).
  virtual std::string signature() const = 0;
  /// Floats per particle (> 0).
  virtual uint32_t channels() const = 0;
  /// World distance within which neighbours influence a particle's quantity (> 0).
  virtual double reach() const = 0;
  /// Passes (≥ 1); pass k > 0 sees pass k − 1's values in LatticeParticles::quantities.
  virtual int passes() const { return 1; }
  /// The neighbourhood pass k needs (≤ reach(); e.g. an initialisation that reads no
  /// neighbour needs little).
  virtual double pass_reach(int /*pass*/) const { return reach(); }
  /// Writes channels() floats per target (out[t·channels ...] for targets[t]) of pass `pass`.
  /// `p` holds, in the global order, every particle within reach() of every target (and their
  /// previous pass's quantities when pass > 0); targets ascend.
  virtual void compute(int pass, const Lattice& lattice, const LatticeParticles& p,
                       std::span<const uint32_t> targets, std::span<float> out) const = 0;
  /// How far (world units, per axis, from the particle's own lattice-relative position x, y, z)
  /// the field's node footprint of a particle with the final values `values` reaches: every
  /// node it can give a non-zero contribution lies within that distance of (x, y, z) on every
  /// axis. Negative (default): the quantity does not bound it. run_particle_pass takes the
  /// maximum over the frame (ParticlePassStats::node_reach); run_bricks derives the frame's
  /// brick halo from it (brick_pipeline.h).
  virtual double node_reach(const float* /*values*/, float /*x*/, float /*y*/, float /*z*/,
                            const Lattice& /*lattice*/) const {
    return -1.0;
  }
};

/// splashsurf's weighted neighbour count n_i = Σ_{j≠i} max(0, 1 − |x_ij|²/R²) (one channel),
/// the quantity of weighted mesh smoothing and spray classification, and the pass's test case.
class WeightedNeighborCountQuantity final : public ParticleQuantity {
 public:
  explicit WeightedNeighborCountQuantity(double radius) : radius_(radius) {}
  std::string signature() const override;
  uint32_t channels() const override { return 1; }
  double reach() const override { return radius_; }
  void compute(int pass, const Lattice& lattice, const LatticeParticles& p,
               std::span<const uint32_t> targets, std::span<float> out) const override;

 private:
  double radius_;
};

/// One frame's per-particle quantities, per bin (indexed like BrickSource::bin_keys()), in each
/// bin's storage order. Bins stay resident while the resident bytes stay within the budget;
/// later ones go to `spill` (when given), and spilled bins read back are kept in an LRU of at
/// most cache_budget bytes (neighbouring bricks read the same bins). put() is safe from
/// several threads for distinct bins; get() after the bin's put().
class ParticleQuantityStore {
 public:
  ParticleQuantityStore(size_t bins, uint32_t channels, uint64_t resident_budget,
                        std::unique_ptr<RecordSpill> spill, uint64_t cache_budget = 0);
  ~ParticleQuantityStore();
  void put(size_t bin, std::span<const float> values);
  /// Bin `bin`'s values (channels per particle); empty for a bin never put.
  std::shared_ptr<const std::vector<float>> get(size_t bin) const;
  uint32_t channels() const { return channels_; }
  uint64_t resident_bytes() const;
  uint64_t spilled_bytes() const;
  /// Largest number of bytes the read-back LRU held.
  uint64_t cache_high_water() const;

 private:
  uint32_t channels_;
  uint64_t budget_, cache_budget_;
  std::unique_ptr<RecordSpill> spill_;
  mutable std::mutex mutex_;
  std::vector<std::shared_ptr<const std::vector<float>>> resident_;
  std::vector<uint8_t> spilled_;
  uint64_t resident_bytes_ = 0, spilled_bytes_ = 0;
  // Read-back LRU of spilled bins: front = most recent.
  mutable std::list<size_t> lru_;
  mutable std::unordered_map<size_t, std::pair<std::shared_ptr<const std::vector<float>>,
                                               std::list<size_t>::iterator>> cache_;
  mutable uint64_t cache_bytes_ = 0, cache_high_ = 0;
};

/// Where a source keeps its quantities: the resident budget (bytes), a factory of the spill
/// used beyond it (may return null: everything stays resident), and the LRU budget of spilled
/// bins read back.
struct QuantityStorage {
  uint64_t resident_budget = UINT64_MAX;
  std::function<std::unique_ptr<RecordSpill>()> make_spill;
  uint64_t cache_budget = 0;
};

}  // namespace surfstream
