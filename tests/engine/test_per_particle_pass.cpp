// The per-particle pass (particle_quantities.h): a quantity that depends on a particle's
// neighbours (here splashsurf's weighted neighbour count) is computed once per particle in a
// pass over the bins, stored beside each bin, and every brick's gather carries it — equal, bit
// for bit, to the monolithic computation over all particles, whatever the brick size and
// thread count; the brick halo needs only the kernel's own support.
#include <catch2/catch.hpp>

#include <tbb/global_control.h>

#include <map>
#include <random>

#include "engine/neighbor_grid.h"
#include "engine/particle_bins.h"
#include "engine/particle_quantities.h"
#include "engine/pipeline/particle_pass.h"

using namespace surfstream;

namespace {

LatticeParticles pass_scene() {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  LatticeParticles all;
  for (int i = 0; i < 12000; ++i) {
    all.x.push_back(0.5f * u(rng));
    all.y.push_back(0.3f * u(rng));
    all.z.push_back(0.4f * u(rng));
    all.id.push_back(i);
  }
  for (int i = 0; i < 30; ++i) {  // isolated droplets: count 0
    all.x.push_back(1.0f + 0.3f * i);
    all.y.push_back(0.0f);
    all.z.push_back(0.0f);
    all.id.push_back(100000 + i);
  }
  // Particles exactly on the brick faces of every tested brick size (Δx = 0.02).
  for (int b : {8, 16, 17})
    for (int s = -2; s <= 2; ++s) {
      all.x.push_back(float(b * s * 0.02));
      all.y.push_back(float(b * 0.02));
      all.z.push_back(0.1f);
      all.id.push_back(200000 + 10 * b + s);
    }
  return all;
}

/// A two-pass quantity (pass 1 averages pass 0's counts over the neighbours): exercises the
/// double-buffered passes.
class SmoothedCount final : public ParticleQuantity {
 public:
  explicit SmoothedCount(double R) : R_(R), count_(R) {}
  std::string signature() const override { return "test smoothed count"; }
  uint32_t channels() const override { return 1; }
  double reach() const override { return R_; }
  int passes() const override { return 2; }
  void compute(int pass, const Lattice& lat, const LatticeParticles& p,
               std::span<const uint32_t> targets, std::span<float> out) const override {
    if (pass == 0) return count_.compute(0, lat, p, targets, out);
    REQUIRE(p.quantity_channels == 1);
    NeighborGrid g;
    g.build(p, R_);
    std::vector<uint32_t> nb;
    for (size_t t = 0; t < targets.size(); ++t) {
      g.neighbors(targets[t], R_, nb);
      double s = 0;
      for (uint32_t j : nb) s += p.quantities[j];
      out[t] = float(s / double(nb.size()));
    }
  }

 private:
  double R_;
  WeightedNeighborCountQuantity count_;
};

}  // namespace

TEST_CASE("per-particle pass: every gather carries the monolithic quantities", "[perparticle]") {
  const double dx = 0.02, R = 0.08;
  const LatticeParticles all = pass_scene();
  BrickPlan base;
  base.lattice.dx = dx;
  const WeightedNeighborCountQuantity count(R);
  const SmoothedCount smoothed(R);
  for (const ParticleQuantity* q : {static_cast<const ParticleQuantity*>(&count),
                                    static_cast<const ParticleQuantity*>(&smoothed)}) {
    INFO(q->signature());
    // Monolithic reference over all particles in the global order.
    LatticeParticles sorted = all;
    sort_global_order(base.lattice, sorted);
    compute_particle_quantities(base.lattice, *q, sorted);
    REQUIRE(sorted.quantities.size() == sorted.size());
    std::map<int64_t, float> global;
    for (size_t i = 0; i < sorted.size(); ++i) global[sorted.id[i]] = sorted.quantities[i];
    if (q == &count) {
      CHECK(global.at(100003) == 0.0f);  // an isolated droplet
      // Spot-check the definition against a direct sum.
      NeighborGrid g;
      g.build(sorted, R);
      std::vector<uint32_t> scratch;
      CHECK(float(weighted_neighbor_count(g, 17, R, scratch)) == sorted.quantities[17]);
    }

    for (int B : {8, 16, 17})
      for (int threads : {1, 2}) {
        INFO("brick " << B << ", threads " << threads);
        tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
        BrickPlan plan = base;
        plan.brick_cells = B;
        plan.halo.particle_reach = R;  // the field's own support only
        InCoreBins bins(plan, all);
        const ParticlePassStats st = run_particle_pass(plan, bins, *q, 3);
        CHECK(st.bins == bins.bin_keys().size());
        CHECK(st.passes == size_t(q->passes()));
        CHECK(bins.quantity_signature() == q->signature());
        CHECK(run_particle_pass(plan, bins, *q, 3).passes == 0);  // attached: not redone
        size_t checked = 0;
        LatticeParticles p;
        for (size_t b = 0; b < bins.bricks().size(); ++b) {
          bins.gather(b, p);
          if (p.size() == 0) continue;
          REQUIRE(p.quantity_channels == 1);
          REQUIRE(p.quantities.size() == p.size());
          for (size_t i = 0; i < p.size(); ++i) REQUIRE(p.quantities[i] == global.at(p.id[i]));
          checked += p.size();
        }
        CHECK(checked > all.size());  // halo particles are seen by several bricks
      }
  }
}

TEST_CASE("per-particle pass: a cancelled pass attaches nothing, and run_bricks stops",
          "[perparticle]") {
  const LatticeParticles all = pass_scene();
  BrickPlan plan;
  plan.lattice.dx = 0.02;
  plan.brick_cells = 8;
  plan.halo.particle_reach = 0.08;
  InCoreBins bins(plan, all);
  const WeightedNeighborCountQuantity q(0.08);
  int polls = 0;
  const ParticlePassStats st = run_particle_pass(plan, bins, q, 2, [&] { return ++polls > 5; });
  CHECK(st.cancelled);
  CHECK(bins.quantity_signature().empty());
  LatticeParticles p;
  bins.gather(0, p);
  CHECK(p.quantities.empty());
  // Uncancelled, the same source gets them.
  CHECK_FALSE(run_particle_pass(plan, bins, q, 2, [] { return false; }).cancelled);
  CHECK(bins.quantity_signature() == q.signature());
}

TEST_CASE("per-particle pass: one rank's bins and derived halo give the monolithic values",
          "[perparticle][mpi]") {
  // What an MPI rank does (io/mpi/exchange.h): it holds only the bins within brick_reach +
  // Σ_p r_p of its bricks and computes pass p only within brick_reach + Σ_{q>p} r_q; its
  // bricks' gathers then carry exactly the monolithic quantities. One brick less of depth
  // for the passes fails loudly (a gather meets a bin without values).
  const LatticeParticles all = pass_scene();
  BrickPlan plan;
  plan.lattice.dx = 0.02;
  plan.brick_cells = 8;
  plan.halo.particle_reach = 0.08;
  const WeightedNeighborCountQuantity count(0.08);
  const SmoothedCount smoothed(0.08);
  for (const ParticleQuantity* q : {static_cast<const ParticleQuantity*>(&count),
                                    static_cast<const ParticleQuantity*>(&smoothed)}) {
    INFO(q->signature());
    LatticeParticles sorted = all;
    sort_global_order(plan.lattice, sorted);
    compute_particle_quantities(plan.lattice, *q, sorted);
    std::map<int64_t, float> global;
    for (size_t i = 0; i < sorted.size(); ++i) global[sorted.id[i]] = sorted.quantities[i];
    const std::vector<int64_t> r = pass_reach_bricks(plan, *q);  // r_p in bricks
    int64_t total = plan.brick_reach();
    for (int64_t x : r) total += x;
    // The rank's bricks: x index below 0. Depth of a brick = its x distance from them (the
    // Chebyshev distance to the half-space).
    auto depth = [&](const Index3& b) { return std::max<int64_t>(0, b[0] + 1); };
    LatticeParticles held;
    for (size_t i = 0; i < all.size(); ++i)
      if (depth(home_brick(plan, all.x[i], all.y[i], all.z[i])) <= total)
        append_particle(span_of(all), i, held, true, false, false);
    REQUIRE(held.size() < all.size());
    for (int64_t slack : {0, 1}) {
      InCoreBins bins(plan, held);
      auto compute = [&](int pass, size_t i) {
        int64_t limit = plan.brick_reach() - slack;
        for (size_t p = size_t(pass) + 1; p < r.size(); ++p) limit += r[p];
        return depth(unpack_index3(bins.bin_keys()[i])) <= limit;
      };
      auto run = [&] {
        run_particle_pass(plan, bins, *q, 2, {}, compute);
        LatticeParticles p;
        size_t checked = 0;
        for (size_t b = 0; b < bins.bricks().size(); ++b) {
          if (depth(bins.bricks()[b]) > 0) continue;  // another rank's brick
          bins.gather(b, p);
          for (size_t i = 0; i < p.size(); ++i) REQUIRE(p.quantities[i] == global.at(p.id[i]));
          checked += p.size();
        }
        return checked;
      };
      if (slack == 0)
        CHECK(run() > 0);
      else
        CHECK_THROWS(run());
    }
  }
}
