// The per-particle pass mechanism: a quantity that depends on a particle's neighbours (here
// splashsurf's weighted neighbour count) is computed inside each brick from its two-support
// gather, in the global particle order, and comes out bit-identical to the one global pass for
// every particle any brick needs — whatever the brick size.
#include <catch2/catch.hpp>

#include <map>
#include <random>

#include "engine/neighbor_grid.h"
#include "engine/particle_bins.h"

using namespace surfstream;

TEST_CASE("per-particle pass: brick-local weighted neighbour counts equal the global pass",
          "[perparticle]") {
  const double dx = 0.02, R = 0.08;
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
  BrickPlan base;
  base.lattice.dx = dx;
  // Global pass over all particles in the global order.
  LatticeParticles sorted = all;
  sort_global_order(base.lattice, sorted);
  NeighborGrid g;
  g.build(sorted, R);
  std::vector<uint32_t> scratch;
  std::map<int64_t, double> global;
  for (size_t i = 0; i < sorted.size(); ++i)
    global[sorted.id[i]] = weighted_neighbor_count(g, i, R, scratch);
  CHECK(global.at(100003) == 0.0);

  for (int B : {8, 16, 17}) {
    INFO("brick " << B);
    BrickPlan plan = base;
    plan.brick_cells = B;
    plan.halo.particle_reach = R + R;  // the field's support + the quantity's neighbourhood
    InCoreBins bins(plan, all);
    size_t checked = 0;
    LatticeParticles p;
    for (size_t b = 0; b < bins.bricks().size(); ++b) {
      bins.gather(b, p);
      if (p.size() == 0) continue;
      NeighborGrid lg;
      lg.build(p, R);
      // The particles this brick's nodes can see: within one support R of its node box.
      const NodeBox nb = plan.node_box(bins.bricks()[b]);
      for (size_t i = 0; i < p.size(); ++i) {
        bool needed = true;
        const float c[3] = {p.x[i], p.y[i], p.z[i]};
        for (int a = 0; a < 3; ++a)
          needed = needed && c[a] >= nb.lo[a] * dx - R && c[a] <= nb.hi[a] * dx + R;
        if (!needed) continue;
        REQUIRE(weighted_neighbor_count(lg, i, R, scratch) == global.at(p.id[i]));
        ++checked;
      }
    }
    CHECK(checked > all.size());  // halo particles are checked in several bricks
  }
}
