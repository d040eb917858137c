// The per-particle pass. See particle_pass.h.
#include "engine/pipeline/particle_pass.h"

#include <tbb/parallel_pipeline.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cstring>

#include "engine/error.h"
#include "engine/neighbor_grid.h"
#include "engine/particle_bins.h"

namespace surfstream {

namespace {

/// The targets of a gathered neighbourhood: the particles whose home brick is `brick`
/// (ascending, i.e. in the global order).
void home_targets(const BrickPlan& plan, const Index3& brick, const LatticeParticles& p,
                  std::vector<uint32_t>& out) {
  out.clear();
  for (size_t i = 0; i < p.size(); ++i)
    if (home_brick(plan, p.x[i], p.y[i], p.z[i]) == brick) out.push_back(uint32_t(i));
}

/// Bin i's particles as a LatticeParticles (positions, id and attributes: what the global
/// order is defined on).
void copy_bin(const ParticleSpan& s, LatticeParticles& out) {
  out.clear();
  for (size_t k = 0; k < s.size; ++k)
    append_particle(s, k, out, s.id != nullptr, s.vx != nullptr, s.density != nullptr);
  out.quantities.clear();
  out.quantity_channels = 0;
}

/// Whether bin view `s` holds exactly nb's particles `targets`, in their order, bit for bit in
/// everything copy_bin carries (position, and the id and attributes where s has them): then
/// each of its particles is the target at its position (or one indistinguishable from it).
bool bin_is_targets(const ParticleSpan& s, const LatticeParticles& nb,
                    std::span<const uint32_t> targets) {
  if (s.size != targets.size() || (s.id && nb.id.size() != nb.size()) ||
      (s.vx && nb.vx.size() != nb.size()) || (s.density && nb.density.size() != nb.size()))
    return false;
  auto same = [](float a, float b) {
    return std::bit_cast<uint32_t>(a) == std::bit_cast<uint32_t>(b);
  };
  for (size_t k = 0; k < s.size; ++k) {
    const uint32_t t = targets[k];
    if (!same(s.x[k], nb.x[t]) || !same(s.y[k], nb.y[t]) || !same(s.z[k], nb.z[t]) ||
        (s.id && s.id[k] != nb.id[t]) ||
        (s.vx && (!same(s.vx[k], nb.vx[t]) || !same(s.vy[k], nb.vy[t]) ||
                  !same(s.vz[k], nb.vz[t]))) ||
        (s.density && !same(s.density[k], nb.density[t])))
      return false;
  }
  return true;
}

}  // namespace

ParticlePassStats run_particle_pass(const BrickPlan& plan, BrickSource& source,
                                    const ParticleQuantity& q, size_t max_in_flight,
                                    const std::function<bool()>& cancelled,
                                    const std::function<bool(int, size_t)>& compute_bin) {
  ParticlePassStats st;
  const std::string sig = q.signature();
  if (source.quantity_signature() == sig) return st;  // already attached
  source.release_quantities();  // another quantity's values: not needed by pass 0
  const auto t0 = std::chrono::steady_clock::now();
  const uint32_t ch = q.channels();
  if (ch == 0 || !(q.reach() > 0.0))
    throw Error(Stage::field, "per-particle quantity '" + sig + "' has no channels or reach");
  // The neighbourhood of a bin: its home brick's owned cells widened by the quantity's reach
  // (particle_box adds one more cell against rounding).
  BrickPlan pass_plan = plan;
  pass_plan.halo.node_halo = 0;
  const std::vector<uint64_t>& keys = source.bin_keys();
  st.bins = keys.size();
  const size_t tokens = std::max<size_t>(max_in_flight, 1);
  std::mutex stats_mutex;
  bool reach_bounded = true;
  double max_reach = 0.0;
  for (int pass = 0; pass < q.passes(); ++pass) {
    pass_plan.halo.particle_reach = std::min(q.pass_reach(pass), q.reach());
    source.begin_quantities(ch);
    size_t next = 0;
    tbb::parallel_pipeline(
        tokens,
        tbb::make_filter<void, size_t>(tbb::filter_mode::serial_in_order,
                                       [&](tbb::flow_control& fc) -> size_t {
                                         while (compute_bin && next < keys.size() &&
                                                !compute_bin(pass, next))
                                           ++next;
                                         if (next >= keys.size() ||
                                             (cancelled && cancelled())) {
                                           if (next < keys.size()) st.cancelled = true;
                                           fc.stop();
                                           return 0;
                                         }
                                         return next++;
                                       }) &
            tbb::make_filter<size_t, void>(tbb::filter_mode::parallel, [&](size_t i) {
              const Index3 brick = unpack_index3(keys[i]);
              LatticeParticles nb, own;
              source.gather(pass_plan, brick, nb);
              std::vector<uint32_t> targets;
              home_targets(pass_plan, brick, nb, targets);
              std::vector<float> sorted_values(targets.size() * ch);
              q.compute(pass, plan.lattice, nb, targets, sorted_values);
              // Back to the bin's storage order: its particles sorted into the global order
              // are exactly the targets, in the same order (particles equal in everything the
              // order looks at are interchangeable: their quantities are equal too). A bin
              // already stored in that order (in-core bins are) needs no sort.
              BinHold hold;
              const ParticleSpan bin_view = source.bin(i, hold);
              if (bin_is_targets(bin_view, nb, targets)) {
                source.put_quantities(i, sorted_values);
              } else {
                copy_bin(bin_view, own);
                if (own.size() != targets.size())
                  throw Error(Stage::field, "per-particle pass: a bin's particles are not its "
                                            "gathered home particles");
                const std::vector<uint32_t> perm = global_order_permutation(plan.lattice, own);
                std::vector<float> values(targets.size() * ch);
                for (size_t k = 0; k < perm.size(); ++k)
                  std::memcpy(values.data() + size_t(perm[k]) * ch,
                              sorted_values.data() + k * ch, ch * sizeof(float));
                source.put_quantities(i, values);
              }
              double bin_reach = -1.0;
              if (pass + 1 == q.passes()) {
                bin_reach = targets.empty() ? 0.0 : -1.0;
                bool bounded = true;
                for (size_t t = 0; t < targets.size() && bounded; ++t) {
                  const uint32_t k = targets[t];
                  const double r = q.node_reach(sorted_values.data() + t * ch, nb.x[k], nb.y[k],
                                                nb.z[k], plan.lattice);
                  bounded = r >= 0.0;
                  bin_reach = bounded ? std::max(bin_reach, r) : -1.0;
                }
              }
              std::lock_guard<std::mutex> lock(stats_mutex);
              st.max_gather = std::max(st.max_gather, nb.size());
              if (pass + 1 == q.passes()) {
                reach_bounded = reach_bounded && bin_reach >= 0.0;
                max_reach = std::max(max_reach, bin_reach);
              }
            }));
    if (st.cancelled) {
      source.release_quantities();
      break;
    }
    source.commit_quantities(pass + 1 == q.passes() ? sig : sig + " pass " + std::to_string(pass));
    ++st.passes;
  }
  if (!st.cancelled && st.passes == size_t(q.passes()) && reach_bounded)
    st.node_reach = max_reach;
  st.resident_bytes = source.quantity_resident_bytes();
  st.spilled_bytes = source.quantity_spilled_bytes();
  st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return st;
}

void compute_particle_quantities(const Lattice& lattice, const ParticleQuantity& q,
                                 LatticeParticles& p) {
  const uint32_t ch = q.channels();
  std::vector<uint32_t> all(p.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = uint32_t(i);
  p.quantities.clear();
  p.quantity_channels = 0;
  for (int pass = 0; pass < q.passes(); ++pass) {
    std::vector<float> values(p.size() * ch);
    q.compute(pass, lattice, p, all, values);
    p.quantities.swap(values);
    p.quantity_channels = ch;
  }
}

std::vector<int64_t> pass_reach_bricks(const BrickPlan& plan, const ParticleQuantity& q) {
  std::vector<int64_t> r;
  for (int p = 0; p < q.passes(); ++p) {
    BrickPlan pp = plan;
    pp.halo.node_halo = 0;
    pp.halo.particle_reach = std::min(q.pass_reach(p), q.reach());
    r.push_back(pp.brick_reach());
  }
  return r;
}

}  // namespace surfstream
