// particle_bins.h — particles binned by home brick, and the global particle order.
// The global order sorts particles by their lattice cell (z, y, x), then position, then id: it
// depends only on the particles, never on brick size or input order, so every node's sum is
// taken in the same order in every brick. A brick gathers its own bin plus every particle of
// the neighbouring bins within its particle box. Carried attributes (velocity, density) travel
// with their particle; particles equal in cell, position and id are ordered by their attribute
// bits, so the order is total over everything a particle carries. Cost: O(N log N) to build,
// O(halo) per gather.
#pragma once
#include <array>
#include <vector>

#include <memory>
#include <span>
#include <string>

#include "engine/brick_plan.h"
#include "engine/particle_quantities.h"
#include "engine/particles.h"

namespace surfstream {

/// Packs a brick (or cell) triple into a sortable key, z-major; each index must fit 21 bits
/// signed. Used for ordering only, never stored in the cache.
inline constexpr int64_t kPackBias = int64_t(1) << 20;
inline uint64_t pack_index3(const Index3& b) {
  return (uint64_t(b[2] + kPackBias) << 42) | (uint64_t(b[1] + kPackBias) << 21) |
         uint64_t(b[0] + kPackBias);
}
inline Index3 unpack_index3(uint64_t key) {
  const uint64_t m = (uint64_t(1) << 21) - 1;
  return {int64_t(key & m) - kPackBias, int64_t((key >> 21) & m) - kPackBias,
          int64_t((key >> 42) & m) - kPackBias};
}

/// Sorts `p` into the global particle order (see above) in place.
void sort_global_order(const Lattice& lattice, LatticeParticles& p);
/// The permutation that sorts `p` into the global order: element k of the sorted set is p's
/// element perm[k].
std::vector<uint32_t> global_order_permutation(const Lattice& lattice, const LatticeParticles& p);

/// A read-only view of one bin's particles (any order; id and the attributes may be null).
struct ParticleSpan {
  const float* x = nullptr;
  const float* y = nullptr;
  const float* z = nullptr;
  const int64_t* id = nullptr;
  const float* vx = nullptr;
  const float* vy = nullptr;
  const float* vz = nullptr;
  const float* density = nullptr;
  const float* quantities = nullptr;  ///< quantity_channels floats per particle, or null
  uint32_t quantity_channels = 0;
  size_t size = 0;
};

/// The span over all of `p` (null pointers for what p does not carry).
ParticleSpan span_of(const LatticeParticles& p);
/// Appends particle i of `s` to `out`: position, the id when `ids` (0 when s has none), the
/// velocity / density when asked (0 when s has none).
inline void append_particle(const ParticleSpan& s, size_t i, LatticeParticles& out, bool ids,
                            bool velocity, bool density) {
  out.x.push_back(s.x[i]);
  out.y.push_back(s.y[i]);
  out.z.push_back(s.z[i]);
  if (ids) out.id.push_back(s.id ? s.id[i] : 0);
  if (velocity) {
    out.vx.push_back(s.vx ? s.vx[i] : 0.f);
    out.vy.push_back(s.vy ? s.vy[i] : 0.f);
    out.vz.push_back(s.vz ? s.vz[i] : 0.f);
  }
  if (density) out.density.push_back(s.density ? s.density[i] : 0.f);
  if (s.quantities)
    out.quantities.insert(out.quantities.end(), s.quantities + i * s.quantity_channels,
                          s.quantities + (i + 1) * s.quantity_channels);
}

/// Home brick of a lattice-relative position.
Index3 home_brick(const BrickPlan& plan, float x, float y, float z);

/// keys[i] = pack_index3(home_brick(plan, x[i], y[i], z[i])) for a block, bit for bit, without
/// 64-bit integer divisions (the floor division of the cell by brick_cells is a multiply by
/// the reciprocal with an exact integer fix-up, vectorised). Cells must lie within ±2^30 of the
/// brick origin (the binning pass's lattice range check guarantees ±2^20).
void home_brick_keys(const BrickPlan& plan, const float* x, const float* y, const float* z,
                     size_t n, uint64_t* keys);

/// The one gather every brick source uses: every particle of the bins within brick reach of
/// `brick` that lies inside its particle box, sorted into the global order. `bin(key)` returns
/// the bin of the brick with pack_index3 key `key` (size 0 when empty). Result identical for
/// any split of bins into memory and disk, since only the particle set matters.
template <class BinLookup>
void gather_brick(const BrickPlan& plan, const Index3& brick, BinLookup&& bin,
                  LatticeParticles& out);
void sort_gathered(const Lattice& lattice, LatticeParticles& p);

/// Keeps decoded bins alive while a gather uses their views.
using BinHold = std::vector<std::shared_ptr<const void>>;

/// Where a brick's particles come from: the in-core bins below, or spill files out of core.
/// A source also keeps the per-particle quantities of the field method (particle_quantities.h),
/// per bin in the bin's storage order, and hands them out with its particles.
class BrickSource {
 public:
  virtual ~BrickSource();
  /// Bricks to process, ascending by pack_index3 (every brick with a particle within reach).
  virtual const std::vector<Index3>& bricks() const = 0;
  /// Home-brick keys (pack_index3) of the bins holding particles, ascending.
  virtual const std::vector<uint64_t>& bin_keys() const = 0;
  /// Bin bin_keys()[i]'s particles in its storage order (fixed for the source's life), with
  /// its quantities when attached; `hold` keeps decoded data alive while the view is used.
  /// Thread-safe.
  virtual ParticleSpan bin(size_t i, BinHold& hold) const = 0;
  /// Fills `out` with every particle within `plan`'s particle box of `brick` (default: the
  /// source's own plan and brick i), in the global order, with its quantities when attached.
  void gather(const BrickPlan& plan, const Index3& brick, LatticeParticles& out) const;
  void gather(size_t i, LatticeParticles& out) const { gather(plan(), bricks()[i], out); }
  virtual const BrickPlan& plan() const = 0;

  /// Per-particle quantities. Until the first commit none are attached (gathers carry none).
  void set_quantity_storage(QuantityStorage storage) { storage_ = std::move(storage); }
  const QuantityStorage& quantity_storage() const { return storage_; }
  /// Opens a pending store of `channels` floats per particle (the next pass writes it).
  void begin_quantities(uint32_t channels);
  /// Bin i's values for the pending store (thread-safe for distinct bins).
  void put_quantities(size_t i, std::span<const float> values);
  /// The pending store replaces the attached one (its signature: what it holds).
  void commit_quantities(std::string signature);
  const std::string& quantity_signature() const { return signature_; }
  /// Bytes of the attached store held in memory / on disk.
  uint64_t quantity_resident_bytes() const;
  uint64_t quantity_spilled_bytes() const;
  /// Frees the attached store.
  void release_quantities();

 protected:
  /// Index of `key` in bin_keys(), or SIZE_MAX.
  size_t bin_index(uint64_t key) const;
  /// Attaches bin i's quantities to a view of it (no-op when none are attached).
  void attach_quantities(size_t i, ParticleSpan& s, BinHold& hold) const;

 private:
  QuantityStorage storage_;
  std::unique_ptr<ParticleQuantityStore> quantities_, pending_;
  std::string signature_;
};

class InCoreBins final : public BrickSource {
 public:
  InCoreBins(const BrickPlan& plan, LatticeParticles particles);
  const std::vector<Index3>& bricks() const override { return bricks_; }
  const std::vector<uint64_t>& bin_keys() const override { return bin_key_; }
  ParticleSpan bin(size_t i, BinHold& hold) const override;
  const BrickPlan& plan() const override { return plan_; }
  size_t particle_count() const { return p_.size(); }
  size_t bytes() const;

 private:
  BrickPlan plan_;
  LatticeParticles p_;                 // sorted by (home brick key, global order)
  std::vector<uint64_t> bin_key_;      // sorted unique home-brick keys
  std::vector<size_t> bin_begin_;      // bin_key_.size() + 1 offsets into p_
  std::vector<Index3> bricks_;
};

template <class BinLookup>
void gather_brick(const BrickPlan& plan, const Index3& b, BinLookup&& bin, LatticeParticles& out) {
  out.clear();
  std::array<double, 3> lo, hi;
  plan.particle_box(b, lo, hi);
  const int64_t reach = plan.brick_reach();
  // Ids / attributes are kept when every non-empty bin carries them (all bins of one source
  // carry the same set).
  bool ids = true, vel = true, dens = true, any = false;
  uint32_t channels = UINT32_MAX;  // the quantity channels every non-empty bin carries
  for (int64_t dz = -reach; dz <= reach; ++dz)
    for (int64_t dy = -reach; dy <= reach; ++dy)
      for (int64_t dx = -reach; dx <= reach; ++dx) {
        const ParticleSpan s = bin(pack_index3({b[0] + dx, b[1] + dy, b[2] + dz}));
        if (s.size == 0) continue;
        any = true;
        ids = ids && s.id != nullptr;
        vel = vel && s.vx != nullptr;
        dens = dens && s.density != nullptr;
        const uint32_t ch = s.quantities ? s.quantity_channels : 0;
        channels = channels == UINT32_MAX || channels == ch ? ch : 0;
        for (size_t i = 0; i < s.size; ++i) {
          const double x = s.x[i], y = s.y[i], z = s.z[i];
          if (x >= lo[0] && x <= hi[0] && y >= lo[1] && y <= hi[1] && z >= lo[2] && z <= hi[2])
            append_particle(s, i, out, true, s.vx != nullptr, s.density != nullptr);
        }
      }
  if (!ids || !any) out.id.clear();
  if (!vel || !any || out.vx.size() != out.x.size()) {
    out.vx.clear();
    out.vy.clear();
    out.vz.clear();
  }
  if (!dens || !any || out.density.size() != out.x.size()) out.density.clear();
  out.quantity_channels = any && channels != UINT32_MAX ? channels : 0;
  if (out.quantity_channels == 0 || out.quantities.size() != out.x.size() * out.quantity_channels) {
    out.quantities.clear();
    out.quantity_channels = 0;
  }
  sort_gathered(plan.lattice, out);
}

}  // namespace surfstream
