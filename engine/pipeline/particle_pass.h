// particle_pass.h — the per-particle pass: the field's per-particle quantities
// (particle_quantities.h), computed once per particle in a pass over the bins before the bricks.
// Each bin (a home brick's particles) gathers the particles within the quantity's reach,
// sorted into the global particle order, computes the quantity for its own particles and stores
// it beside the bin. A quantity depends only on the particles within its reach, visited in the
// global order, so it is the same for any brick size, thread count, input order, in or out of
// core (compute_particle_quantities is the monolithic reference, bit-identical). Multi-pass
// quantities double-buffer: pass k reads pass k − 1's values of the neighbours.
// Cost: per bin, one gather of (B·Δx + 2·reach)³ and the quantity's work for its particles.
#pragma once
#include <functional>
#include <vector>

#include "engine/brick_plan.h"
#include "engine/particle_quantities.h"

namespace surfstream {

class BrickSource;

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
/// attaches nothing. `compute_bin` (may be empty: every bin) restricts pass k to the bins i it
/// returns true for (a distributed run's rank computes only the bins its bricks need, through
/// their neighbourhoods); the others get no values, and gathering one of them then throws.
ParticlePassStats run_particle_pass(const BrickPlan& plan, BrickSource& source,
                                    const ParticleQuantity& q, size_t max_in_flight,
                                    const std::function<bool()>& cancelled = {},
                                    const std::function<bool(int, size_t)>& compute_bin = {});

/// r_p for each pass p of q, in bricks: the reach of pass p's gather (its own particle reach,
/// capped at q.reach(), without a node halo). A distributed run holds the bins within
/// plan.brick_reach() + Σ_p r_p of its bricks and computes pass p on the bins within
/// plan.brick_reach() + Σ_{q>p} r_q of them (io/mpi/exchange.cpp).
std::vector<int64_t> pass_reach_bricks(const BrickPlan& plan, const ParticleQuantity& q);

/// The monolithic reference: q for every particle of `p` (which must be in the global order
/// and hold every particle that matters), stored in p.quantities. Bit-identical to what
/// run_particle_pass attaches to each particle.
void compute_particle_quantities(const Lattice& lattice, const ParticleQuantity& q,
                                 LatticeParticles& p);

}  // namespace surfstream
