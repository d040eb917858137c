// particle_quantities.h — per-particle quantities computed once per particle, in a pass over
// the bins before the bricks (the out-of-core issue's "per-particle pass").
//
// Methods whose node values need quantities of each particle that depend on its own neighbours
// (SPH densities, Adams distances, anisotropy matrices) would otherwise recompute them in every
// brick that gathers the particle, from a halo twice as wide. Instead, run_particle_pass visits
// every bin (a home brick's particles): it gathers the particles within the quantity's reach of
// the bin, sorted into the global particle order, computes the quantity for the bin's own
// particles, and stores it beside the bin — in memory, or spilled through RecordSpill (the io
// layer compresses it to the work directory) when it exceeds its budget. Gathers then carry
// each particle's quantities with it (LatticeParticles::quantities), and the brick halo only
// needs the kernel's own support.
//
// Determinism: a particle's quantity depends only on the particles within reach of it, visited
// in the global order (NeighborGrid returns ascending indices of a globally ordered set), so it
// is the same for any brick size, thread count, input order, and in core or out of core; and
// it is computed once. compute_particle_quantities() is the monolithic reference (every
// particle a target), bit-identical to the pass. Multi-pass quantities (pass k reads pass
// k − 1's values of the neighbours) double-buffer: a pass writes a pending store that
// replaces the current one only when every bin is done.
// Cost: per bin, one gather of (B·Δx + 2·reach)³ and the quantity's work for its particles;
// memory: channels·4 bytes per particle (resident or spilled) plus the bins in flight.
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

class BrickSource;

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

struct ParticlePassStats {
  double seconds = 0.0;        ///< wall time of all passes
  size_t bins = 0, passes = 0;
  size_t max_gather = 0;       ///< largest neighbourhood gathered for one bin
  uint64_t resident_bytes = 0, spilled_bytes = 0;  ///< the final store
  bool cancelled = false;      ///< stopped by `cancelled`: nothing attached
  /// max over every particle of ParticleQuantity::node_reach of its final values (a maximum:
  /// independent of bins, order and threads); negative when the quantity does not bound its
  /// footprint or the pass did not run (quantities already attached).
  double node_reach = -1.0;
};

/// Computes `q` for every particle of `source` (all passes) and attaches it: from then on,
/// source.gather() carries the quantities. At most max_in_flight bins are gathered at once
/// (the memory budget). Skips the work when the source already holds q's signature.
/// `cancelled` (may be empty) is polled between bins; when it returns true the pass stops and
/// attaches nothing.
ParticlePassStats run_particle_pass(const BrickPlan& plan, BrickSource& source,
                                    const ParticleQuantity& q, size_t max_in_flight,
                                    const std::function<bool()>& cancelled = {});

/// The monolithic reference: q for every particle of `p` (which must be in the global order
/// and hold every particle that matters), stored in p.quantities. Bit-identical to what
/// run_particle_pass attaches to each particle.
void compute_particle_quantities(const Lattice& lattice, const ParticleQuantity& q,
                                 LatticeParticles& p);

}  // namespace surfstream
