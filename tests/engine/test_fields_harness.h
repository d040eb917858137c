// Field-method variant of engine_helpers.h's reconstruct_keyed: runs any FieldMethod through
// the brick pipeline in core and stitches the owned meshes by global edge key (brick ≥ 4096:
// one brick covers the scene). Kept beside engine_helpers.h (not inside it) so concurrent edits
// of that header do not collide; it reuses its World / KeyedMesh / to_lattice.
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <string>

#include <catch2/catch.hpp>

#include "engine/fields/field_factory.h"
#include "engine/pipeline/particle_pass.h"
#include "engine_helpers.h"

namespace surfstream::testing {

inline KeyedMesh reconstruct_field(const World& w, const FieldMethod& field, double dx, int brick,
                                   std::array<double, 3> anchor = {0, 0, 0}, int threads = 2,
                                   bool with_ids = false, PipelineStats* stats = nullptr) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
  BrickPlan plan;
  plan.lattice.anchor = anchor;
  plan.lattice.dx = dx;
  plan.brick_cells = brick;
  if (brick >= 4096) plan.brick_origin = {-brick / 2, -brick / 2, -brick / 2};
  BrickStages stages;
  stages.field = &field;
  plan.halo = derive_halo(stages);
  LatticeParticles lp = to_lattice(w, plan.lattice);
  if (!with_ids) lp.id.clear();
  InCoreBins bins(plan, std::move(lp));
  KeyedMesh out;
  PipelineHooks hooks;
  hooks.emit = [&](BrickResult& b) {
    const BrickMesh& m = b.mesh;
    for (size_t v = 0; v < m.vertex_count(); ++v) {
      std::array<float, 3> pos{m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]};
      auto [it, fresh] = out.vertex.emplace(m.keys[v], pos);
      if (!fresh && it->second != pos) throw std::runtime_error("seam vertex differs");
    }
    for (size_t t = 0; t < m.triangle_count(); ++t) {
      std::array<uint64_t, 3> k{m.keys[m.triangles[3 * t]], m.keys[m.triangles[3 * t + 1]],
                                m.keys[m.triangles[3 * t + 2]]};
      std::rotate(k.begin(), std::min_element(k.begin(), k.end()), k.end());
      out.triangles.push_back(k);
    }
    if (!m.empty()) out.bricks_with_triangles++;
  };
  const PipelineStats ps = run_bricks(plan, stages, bins, 4, hooks);
  if (stats) *stats = ps;
  std::sort(out.triangles.begin(), out.triangles.end());
  std::map<uint64_t, uint32_t> index;
  for (auto& [k, p] : out.vertex) {
    index[k] = uint32_t(out.positions.size() / 3);
    out.positions.insert(out.positions.end(), p.begin(), p.end());
  }
  for (auto& t : out.triangles)
    for (uint64_t k : t) out.indices.push_back(index.at(k));
  return out;
}

/// Field values on an explicit node box from one evaluate() call (no pipeline, no clipping).
inline std::vector<float> evaluate_box(const FieldMethod& field, const World& w, double dx,
                                       const NodeBox& box) {
  Lattice lat;
  lat.dx = dx;
  LatticeParticles lp = to_lattice(w, lat);
  lp.id.clear();
  sort_global_order(lat, lp);
  // The per-particle quantities over the whole set (the monolithic reference of the pass).
  if (const ParticleQuantity* q = field.particle_quantity()) compute_particle_quantities(lat, *q, lp);
  std::vector<float> phi(size_t(box.count()));
  FieldWorkspace ws;
  field.evaluate(lat, box, lp, phi, ws);
  return phi;
}

inline FieldOptions field_options(const std::string& method, double r, double K = 4.0) {
  FieldOptions o;
  o.method = method;
  o.particle_radius = r;
  o.kernel_radius = K;
  return o;
}

/// A jittered lattice ball plus droplets and particles exactly on brick faces of every tested
/// brick size: the standard bricked == monolithic scene of the field tests.
inline World bricks_scene(double r, double dx, double ball, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  World w = from_scene_lattice(2 * r, ball, {0.11 * ball, 0.02 * ball, -0.05 * ball});
  for (auto& p : w.p)
    for (double& c : p) c += 0.2 * r * u(rng);
  for (int i = 0; i < 12; ++i)
    w.p.push_back({ball * 1.5 + 0.4 * r * i, 0.6 * ball * u(rng), 0.6 * ball * u(rng)});
  for (int b : {8, 16, 17})
    for (int s = -2; s <= 2; ++s) w.p.push_back({b * s * dx, 0.5 * ball, b * dx});
  return w;
}

/// The bricked == monolithic check every field method runs: bricks_scene(seed) at two anchors,
/// one brick vs bricks 8/16/17 on 2 threads (bit-identical keyed meshes, closed on one brick),
/// and shuffled input.
inline void check_bricked_equals_monolithic(const std::string& method, uint64_t seed) {
  const double r = 0.05, dx = 0.5 * r;
  World w = bricks_scene(r, dx, 0.4, seed);
  auto field = make_field(field_options(method, r));
  std::mt19937_64 rng(5);
  for (auto anchor : {std::array<double, 3>{0, 0, 0}, std::array<double, 3>{0.3711, -1.25, 5.1}}) {
    KeyedMesh mono = reconstruct_field(w, *field, dx, 4096, anchor, 1);
    REQUIRE(mono.bricks_with_triangles == 1);
    REQUIRE(mono.triangles.size() > 5000);
    CHECK(analyze_mesh(mono.positions, mono.indices).closed_manifold);
    for (int b : {8, 16, 17}) {
      INFO("brick " << b);
      KeyedMesh br = reconstruct_field(w, *field, dx, b, anchor, 2);
      CHECK(br.bricks_with_triangles > 1);
      CHECK(br == mono);
    }
    World sh = w;
    std::shuffle(sh.p.begin(), sh.p.end(), rng);
    CHECK(reconstruct_field(sh, *field, dx, 16, anchor, 1) == mono);
  }
}

}  // namespace surfstream::testing
