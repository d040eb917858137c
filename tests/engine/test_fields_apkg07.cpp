// APKG07 (Adams et al. 2007, methods.md §3): plane exactness from exact distances for R = 2, 3,
// 4 Δp; the ZB05 initialisation's plane error does not grow with more sweeps; per-particle
// distances inside a brick equal one global pass; bricked == monolithic bit for bit; a lattice
// ball is a closed 2-manifold; the temporal carry is deterministic and changes frame 2; the
// fast sweeps (candidate lists, deep-interior shortcut) equal the reference bit for bit.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <map>
#include <random>

#include "engine/fields/adams.h"
#include "engine/pipeline/particle_pass.h"
#include "test_fields_harness.h"

using namespace surfstream;
using namespace surfstream::testing;

namespace {

// A lattice slab (spacing 1, r = 0.5): top layer at z = 0, `depth` layers, |x|,|y| ≤ n.
// Its top surface is the plane z = c = 0.5.
World plane_slab(int n, int depth) {
  World w;
  for (int k = 0; k < depth; ++k)
    for (int j = -n; j <= n; ++j)
      for (int i = -n; i <= n; ++i) w.p.push_back({double(i), double(j), -double(k)});
  return w;
}

struct PlaneError {
  double node = 0;  ///< max |φ − (z − c)| over nodes with |z − c| ≤ r/2
  double iso = 0;   ///< max |zero crossing − c| over the node columns
};

// Field of `field` on a central node box of the slab, from `init` (empty: ZB05 init).
PlaneError plane_error(const AdamsField& field, const World& w, std::vector<double> init_by_world) {
  const double dx = 0.125, c = 0.5, r = 0.5;
  Lattice lat;
  lat.dx = dx;
  LatticeParticles lp = to_lattice(w, lat);  // ids = world index
  sort_global_order(lat, lp);
  std::vector<double> init;
  if (!init_by_world.empty())
    for (size_t i = 0; i < lp.size(); ++i) init.push_back(init_by_world[size_t(lp.id[i])]);
  NodeBox box{{-8, -8, -4}, {8, 8, 12}};
  std::vector<float> phi(size_t(box.count()));
  FieldWorkspace ws;
  field.evaluate_with_init(lat, box, lp, init, phi, ws);
  PlaneError e;
  for (int64_t j = 0; j < box.size(1); ++j)
    for (int64_t i = 0; i < box.size(0); ++i) {
      double prev = 0;
      for (int64_t k = 0; k < box.size(2); ++k) {
        const double z = (box.lo[2] + k) * dx;
        const double v = phi[size_t((k * box.size(1) + j) * box.size(0) + i)];
        if (std::abs(z - c) <= 0.5 * r) e.node = std::max(e.node, std::abs(v - (z - c)));
        if (k > 0 && prev < 0 && v >= 0) {
          const double zc = z - dx + dx * (-prev) / (v - prev);
          e.iso = std::max(e.iso, std::abs(zc - c));
        }
        prev = v;
      }
    }
  return e;
}

}  // namespace

TEST_CASE("apkg07: exact plane distances reproduce the plane for R = 2, 3, 4 spacings",
          "[fields][apkg07]") {
  const double r = 0.5;
  World w = plane_slab(11, 11);
  std::vector<double> exact;
  for (auto& p : w.p) exact.push_back(0.5 - p[2]);  // distance to z = 0.5, positive inside
  for (double K : {4.0, 6.0, 8.0}) {  // R = K r = 2, 3, 4 Δp
    INFO("R = " << K * r << " spacings");
    AdamsSettings s;
    s.particle_radius = r;
    s.support_radius = K * r;
    s.d_cap = K * r + 2 * r;  // every particle a surface node sees keeps its exact distance
    for (int sweeps : {0, 2}) {
      s.sweeps = sweeps;
      AdamsField f(s);
      const PlaneError e = plane_error(f, w, exact);
      INFO("sweeps " << sweeps << ": node error " << e.node / r << " r, iso error "
                     << e.iso / r << " r");
      CHECK(e.node < 1e-3 * r);
      CHECK(e.iso < 1e-3 * r);
    }
  }
}

TEST_CASE("apkg07: from the ZB05 initialisation the plane error does not grow with sweeps",
          "[fields][apkg07]") {
  const double r = 0.5;
  World w = plane_slab(11, 11);
  AdamsSettings s;
  s.particle_radius = r;
  s.support_radius = 4 * r;
  std::vector<double> err;
  for (int sweeps : {0, 1, 2, 3}) {
    s.sweeps = sweeps;
    AdamsField f(s);
    const PlaneError e = plane_error(f, w, {});
    WARN("apkg07 plane from ZB05 init, R = 2 spacings, " << sweeps << " sweeps: iso off by "
                                                         << e.iso / r << " r");
    err.push_back(e.iso);
  }
  // Sweep 1 measures distances to the ZB05 surface (error ≈ ZB05's own, 0.12 r at R = 2Δp);
  // later sweeps keep that plane.
  CHECK(err[1] < 0.2 * r);
  CHECK(err[2] <= err[1] + 1e-6 * r);
  CHECK(err[3] <= err[2] + 1e-6 * r);
}

TEST_CASE("apkg07: brick-local per-particle distances equal one global pass", "[fields][apkg07]") {
  // Jittered slab with a spherical void and droplets: surface, interior, capped and medial
  // particles; bricks small enough that a brick gathers only part of the scene.
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  World w;
  for (int k = 0; k < 8; ++k)
    for (int j = -18; j <= 18; ++j)
      for (int i = -18; i <= 18; ++i) {
        if ((i - 2) * (i - 2) + (j + 1) * (j + 1) + (k - 4) * (k - 4) < 9) continue;
        w.p.push_back({i + 0.2 * u(rng), j + 0.2 * u(rng), -k + 0.2 * u(rng)});
      }
  for (int i = 0; i < 20; ++i) w.p.push_back({-15.0 + 1.7 * i, 3.0 * u(rng), 2.0 + 1.5 * u(rng)});
  AdamsSettings s;
  s.particle_radius = 0.5;
  s.support_radius = 2.0;  // K = 4
  s.d_cap = 1.0;           // 2 r: keeps the reach (10) below the scene size
  s.sweeps = 2;
  AdamsField field(s);
  const double R = s.support_radius, dx = 0.5;
  BrickPlan plan;
  plan.lattice.dx = dx;
  plan.brick_cells = 16;
  // The pipeline's halo is the node kernel's R: the d_i come from the per-particle pass.
  CHECK(field.halo().particle_reach == R);
  CHECK(field.particle_quantity()->reach() == Approx(R + 1.0 + 1.0));
  CHECK(field.particle_quantity()->passes() == 4);  // two per sweep; no carry, no init pass
  // A brick computing the d_i itself (evaluate_with_init) needs R + sweeps·L.
  plan.halo.particle_reach = field.particle_reach();
  REQUIRE(plan.halo.particle_reach == Approx(R + 2 * (R + 1.0 + 1.0)));

  LatticeParticles all = to_lattice(w, plan.lattice);
  LatticeParticles sorted = all;
  sort_global_order(plan.lattice, sorted);
  NeighborGrid g;
  g.build(sorted, R);
  std::vector<double> gd;
  apkg07_distances_reference(field.settings(), sorted, g, {}, DistanceZone{}, gd);
  std::map<int64_t, double> global;
  size_t capped = 0, zero = 0;
  for (size_t i = 0; i < sorted.size(); ++i) {
    global[sorted.id[i]] = gd[i];
    capped += gd[i] == s.d_cap;
    zero += gd[i] == 0.0;
  }
  CHECK(capped > 100);

  InCoreBins bins(plan, all);
  size_t checked = 0, bricks_partial = 0, boundary_differs = 0;
  LatticeParticles p;
  for (size_t b = 0; b < bins.bricks().size(); ++b) {
    bins.gather(b, p);
    if (p.size() == 0) continue;
    bricks_partial += p.size() < all.size();
    const NodeBox nb = plan.node_box(bins.bricks()[b]);
    DistanceZone zone;
    zone.all = false;
    for (int a = 0; a < 3; ++a) {
      zone.lo[a] = double(plan.lattice.rel(nb.lo[a]));
      zone.hi[a] = double(plan.lattice.rel(nb.hi[a]));
    }
    std::vector<double> d;
    apkg07_distances(field.settings(), p, {}, zone, d);
    for (size_t i = 0; i < p.size(); ++i) {
      bool needed = true;  // every particle a node of the box sees
      const double c[3] = {p.x[i], p.y[i], p.z[i]};
      for (int a = 0; a < 3; ++a) needed = needed && c[a] >= zone.lo[a] - R && c[a] <= zone.hi[a] + R;
      if (!needed) continue;
      REQUIRE(d[i] == global.at(p.id[i]));
      ++checked;
    }
    if (b % 7 == 0) {  // the zone matters: one unrestricted pass over the gather alone differs
      std::vector<double> whole;
      apkg07_distances(field.settings(), p, {}, DistanceZone{}, whole);
      for (size_t i = 0; i < p.size(); ++i) boundary_differs += whole[i] != global.at(p.id[i]);
    }
  }
  INFO("checked " << checked << ", partial bricks " << bricks_partial);
  CHECK(bricks_partial > 10);
  CHECK(checked > all.size());
  CHECK(boundary_differs > 0);

  // The per-particle pass (the pipeline's way) attaches exactly the global d_i to every
  // particle of every gather, with the brick halo R alone.
  for (int B : {8, 16, 17}) {
    INFO("pass, brick " << B);
    BrickPlan pp = plan;
    pp.brick_cells = B;
    pp.halo = field.halo();
    InCoreBins pb(pp, all);
    run_particle_pass(pp, pb, *field.particle_quantity(), 3);
    size_t seen = 0;
    for (size_t b = 0; b < pb.bricks().size(); ++b) {
      pb.gather(b, p);
      if (p.size() == 0) continue;
      REQUIRE(p.quantity_channels == 2);
      for (size_t i = 0; i < p.size(); ++i)
        REQUIRE(AdamsDistances::distance(p, i) == global.at(p.id[i]));
      seen += p.size();
    }
    CHECK(seen > all.size());
  }
}

TEST_CASE("apkg07: bricked output equals monolithic output bit for bit",
          "[fields][apkg07][bricks]") {
  check_bricked_equals_monolithic("apkg07", 7);
}

TEST_CASE("apkg07: a lattice ball is a closed 2-manifold sphere", "[fields][apkg07]") {
  const double r = 0.05, dx = 0.5 * r, ball = 0.5;
  World w = from_scene_lattice(2 * r, ball, {0.013, -0.021, 0.007});
  auto field = make_field(field_options("apkg07", r));
  KeyedMesh m = reconstruct_field(w, *field, dx, 16);
  MeshReport rep = analyze_mesh(m.positions, m.indices);
  CHECK(rep.closed_manifold);
  CHECK(rep.euler == 2);
  CHECK(rep.components == 1);
  double lo = 1e9, hi = 0;
  for (auto& [k, q] : m.vertex) {
    const double d = std::sqrt(std::pow(q[0] - 0.013, 2) + std::pow(q[1] + 0.021, 2) +
                               std::pow(q[2] - 0.007, 2));
    lo = std::min(lo, d);
    hi = std::max(hi, d);
  }
  INFO("vertex radius in [" << lo / r << ", " << hi / r << "] r; lattice ball radius "
                            << ball / r << " r");
  CHECK(lo > ball - r);
  CHECK(hi < ball + 2.5 * r);
}

TEST_CASE("apkg07: the id carry is deterministic and changes frame 2", "[fields][apkg07][carry]") {
  const double r = 0.05, dx = 0.5 * r;
  World f1 = bricks_scene(r, dx, 0.4, 7);
  World f2 = f1;  // frame 2: every particle moved a little, same ids (the world index)
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (auto& p : f2.p)
    for (double& c : p) c += 0.15 * r * u(rng) + 0.1 * r;
  AdamsSettings s;
  s.particle_radius = r;
  s.support_radius = 4 * r;
  s.sweeps = 1;  // one sweep: the initialisation still shows
  AdamsField field(s);

  // Frame 1, recording; the recorded table is the same for any brick size.
  std::map<int, DistanceCarry> tables;
  for (int b : {4096, 8, 17}) {
    field.set_recording(true);
    reconstruct_field(f1, field, dx, b, {0, 0, 0}, 2, true);
    tables[b] = field.take_recorded();
  }
  REQUIRE(tables[4096].id.size() == f1.p.size());  // every particle recorded in its home brick
  for (int b : {8, 17}) {
    CHECK(tables[b].id == tables[4096].id);
    CHECK(tables[b].d == tables[4096].d);
  }
  // Frame 2 with the carry: bricked == monolithic, and different from frame 2 alone.
  KeyedMesh alone = reconstruct_field(f2, field, dx, 4096, {0, 0, 0}, 1, true);
  field.set_carry(std::make_shared<const DistanceCarry>(tables[4096]));
  KeyedMesh mono = reconstruct_field(f2, field, dx, 4096, {0, 0, 0}, 1, true);
  CHECK_FALSE(mono == alone);
  for (int b : {8, 16, 17}) {
    INFO("brick " << b);
    CHECK(reconstruct_field(f2, field, dx, b, {0, 0, 0}, 2, true) == mono);
  }
  World sh = f2;  // shuffled input: ids travel with the particles
  std::vector<size_t> perm(f2.p.size());
  for (size_t i = 0; i < perm.size(); ++i) perm[i] = i;
  std::shuffle(perm.begin(), perm.end(), rng);
  // to_lattice numbers ids by position in the world, so shuffle through a permuted carry.
  DistanceCarry pc;
  {
    std::vector<std::pair<int64_t, double>> v;
    for (size_t i = 0; i < perm.size(); ++i) {
      sh.p[i] = f2.p[perm[i]];
      v.push_back({int64_t(i), tables[4096].find(int64_t(perm[i]))});
    }
    std::sort(v.begin(), v.end());
    for (auto& [id, d] : v) pc.id.push_back(id), pc.d.push_back(d);
  }
  field.set_carry(std::make_shared<const DistanceCarry>(pc));
  CHECK(reconstruct_field(sh, field, dx, 16, {0, 0, 0}, 2, true) == mono);
  field.set_carry(nullptr);
}

// Issue #18: the carry used to initialise the sweeps, which are no contraction (d + c is nearly
// a fixed point, convex parts shrink each sweep), so a sequence drifted away from the cold-start
// surface frame after frame. Now it relaxes the cold start towards the carried values: on a
// static scene the carried run gives the cold-start mesh in every frame, and on a moving one it
// stays between the carried values and the cold start.
TEST_CASE("apkg07: the carry converges to the cold-start surface, it does not drift",
          "[fields][apkg07][carry]") {
  const double r = 0.05, dx = 0.5 * r;
  World w = bricks_scene(r, dx, 0.4, 11);
  AdamsSettings s;
  s.particle_radius = r;
  s.support_radius = 4 * r;
  AdamsField field(s);
  const KeyedMesh cold = reconstruct_field(w, field, dx, 4096, {0, 0, 0}, 2, true);
  for (int frame = 0; frame < 4; ++frame) {
    field.set_recording(true);
    const KeyedMesh m = reconstruct_field(w, field, dx, 16, {0, 0, 0}, 2, true);
    INFO("frame " << frame);
    CHECK(m == cold);
    field.set_carry(std::make_shared<const DistanceCarry>(field.take_recorded()));
  }
  field.set_carry(nullptr);
}

TEST_CASE("apkg07: the fast sweeps equal the reference computation bit for bit",
          "[fields][apkg07]") {
  // A jittered block deep enough for capped interiors (the deep-interior shortcut), with a
  // void, a thin sheet and isolated droplets (medial and tentative particles), d_cap = R (the
  // default, where the shortcut applies) and d_cap < R (where it does not); from the ZB05
  // initialisation and from a carried one (every interior particle starting at the cap).
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  World w;
  for (int k = 0; k < 18; ++k)
    for (int j = 0; j < 18; ++j)
      for (int i = 0; i < 18; ++i) {
        if ((i - 6) * (i - 6) + (j - 11) * (j - 11) + (k - 9) * (k - 9) < 5) continue;
        w.p.push_back({i + 0.3 * u(rng), j + 0.3 * u(rng), k + 0.3 * u(rng)});
      }
  for (int j = 0; j < 10; ++j)
    for (int i = 0; i < 10; ++i) w.p.push_back({22.0 + i, 3.0 + j, 5.0});  // a one-layer sheet
  for (int i = 0; i < 6; ++i) w.p.push_back({-6.0 - 5.0 * i, 4.0 * u(rng), 9.0 + u(rng)});
  Lattice lat;
  lat.dx = 0.25;
  LatticeParticles p = to_lattice(w, lat);
  sort_global_order(lat, p);
  for (double cap : {0.0, 1.5}) {
    for (int sweeps : {1, 3}) {
      AdamsSettings s;
      s.particle_radius = 0.5;
      s.support_radius = 2.0;
      s.d_cap = cap;  // 0: R
      s.sweeps = sweeps;
      AdamsField field(s);
      NeighborGrid g;
      g.build(p, s.support_radius);
      std::vector<double> carried;  // previous frame's values as the initialisation
      apkg07_distances_reference(field.settings(), p, g, {}, DistanceZone{}, carried);
      for (bool carry : {false, true}) {
        INFO("cap " << cap << ", sweeps " << sweeps << ", carry " << carry);
        std::span<const double> init;
        if (carry) init = carried;
        std::vector<double> ref, fast;
        apkg07_distances_reference(field.settings(), p, g, init, DistanceZone{}, ref);
        DistanceCounts counts;
        apkg07_distances(field.settings(), p, init, DistanceZone{}, fast, &counts);
        REQUIRE(fast.size() == ref.size());
        size_t differ = 0, capped = 0;
        for (size_t i = 0; i < ref.size(); ++i) {
          differ += std::memcmp(&fast[i], &ref[i], sizeof(double)) != 0;
          capped += ref[i] == field.settings().d_cap;
        }
        CHECK(differ == 0);
        CHECK(capped > 200);
        CHECK(counts.kinds == size_t(sweeps) * p.size());
        // The shortcut needs d_cap ≥ R and capped neighbourhoods: after one sweep or a carry.
        if (cap == 0.0 && (carry || sweeps > 1)) CHECK(counts.deep_interior > 10);
        else CHECK(counts.deep_interior == 0);
        // A zone (the pass's way) agrees too.
        DistanceZone zone;
        zone.all = false;
        for (int a = 0; a < 3; ++a) zone.lo[a] = 3.0, zone.hi[a] = 6.0;
        std::vector<double> zr, zf;
        apkg07_distances_reference(field.settings(), p, g, init, zone, zr);
        apkg07_distances(field.settings(), p, init, zone, zf);
        CHECK(std::memcmp(zr.data(), zf.data(), zr.size() * sizeof(double)) == 0);

        // The per-particle pass (kinds and propagation passes from the cold start) attaches
        // the reference values to every gathered particle; with a carry, the cold values
        // relaxed towards the carried ones: d_cold + α (d_prev − d_cold).
        if (cap != 0.0) continue;
        std::vector<double> expect;
        apkg07_distances_reference(field.settings(), p, g, {}, DistanceZone{}, expect);
        if (carry) {
          const double alpha = field.settings().carry_weight;
          REQUIRE(alpha > 0.0);
          for (size_t i = 0; i < p.size(); ++i)
            expect[i] = std::clamp(expect[i] + alpha * (carried[i] - expect[i]), 0.0,
                                   field.settings().d_cap);
          std::vector<std::pair<int64_t, double>> v;
          for (size_t i = 0; i < p.size(); ++i) v.push_back({p.id[i], carried[i]});
          std::sort(v.begin(), v.end());
          auto table = std::make_shared<DistanceCarry>();
          for (auto& [id, dv] : v) table->id.push_back(id), table->d.push_back(dv);
          field.set_carry(table);
        }
        const ParticleQuantity& q = *field.particle_quantity();
        CHECK(q.passes() == 2 * sweeps);
        std::map<int64_t, double> by_id;
        for (size_t i = 0; i < p.size(); ++i) by_id[p.id[i]] = expect[i];
        BrickPlan plan;
        plan.lattice = lat;
        plan.brick_cells = 12;  // 3 units: many bins, each gathering part of the scene
        plan.halo = field.halo();
        InCoreBins bins(plan, to_lattice(w, lat));
        run_particle_pass(plan, bins, q, 2);
        size_t seen = 0, mismatched = 0;
        LatticeParticles gp;
        for (size_t b = 0; b < bins.bricks().size(); ++b) {
          bins.gather(b, gp);
          for (size_t i = 0; i < gp.size(); ++i) {
            const double dv = AdamsDistances::distance(gp, i), rv = by_id.at(gp.id[i]);
            mismatched += std::memcmp(&dv, &rv, sizeof dv) != 0;
          }
          seen += gp.size();
        }
        CHECK(seen > p.size());
        CHECK(mismatched == 0);
        field.set_carry(nullptr);
      }
    }
  }
}
