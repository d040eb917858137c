// particle_bins.h — particles binned by home brick, and the global particle order.
// The global order sorts particles by their lattice cell (z, y, x), then position, then id: it
// depends only on the particles, never on brick size or input order, so every node's sum is
// taken in the same order in every brick. A brick gathers its own bin plus every particle of
// the neighbouring bins within its particle box. Cost: O(N log N) to build, O(halo) per gather.
#pragma once
#include <vector>

#include "engine/brick_plan.h"
#include "engine/particles.h"

namespace surfstream {

/// Packs a brick (or cell) triple into a sortable key, z-major; each index must fit 21 bits
/// signed. Used for ordering only, never stored in the cache.
uint64_t pack_index3(const Index3& b);
Index3 unpack_index3(uint64_t key);

/// Sorts `p` into the global particle order (see above) in place.
void sort_global_order(const Lattice& lattice, LatticeParticles& p);

/// Where a brick's particles come from: the in-core bins below, or spill files out of core.
class BrickSource {
 public:
  virtual ~BrickSource() = default;
  /// Bricks to process, ascending by pack_index3 (every brick with a particle within reach).
  virtual const std::vector<Index3>& bricks() const = 0;
  /// Fills `out` with every particle within the plan's particle box of brick `i`, in the
  /// global order.
  virtual void gather(size_t i, LatticeParticles& out) const = 0;
};

class InCoreBins final : public BrickSource {
 public:
  InCoreBins(const BrickPlan& plan, LatticeParticles particles);
  const std::vector<Index3>& bricks() const override { return bricks_; }
  void gather(size_t i, LatticeParticles& out) const override;
  size_t particle_count() const { return p_.size(); }
  size_t bytes() const;

 private:
  BrickPlan plan_;
  LatticeParticles p_;                 // sorted by (home brick key, global order)
  std::vector<uint64_t> bin_key_;      // sorted unique home-brick keys
  std::vector<size_t> bin_begin_;      // bin_key_.size() + 1 offsets into p_
  std::vector<Index3> bricks_;
};

}  // namespace surfstream
