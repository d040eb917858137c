// Hidden throughput check (not in the default suite): every field method on the ~200k-particle
// "dambreak" scene, single-threaded, brick 32, Δx = 0.5 r, K = 4, through run_bricks.
// Run: surfstream_tests "[.fields_bench]" (optional env SURFSTREAM_BENCH_METHODS="zb05 sph").
#include <catch2/catch.hpp>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <ctime>
#include <sstream>

#include "engine/fields/field_factory.h"
#include "engine/particle_bins.h"
#include "engine/pipeline/brick_pipeline.h"
#include "engine/scenes.h"
#include "tbb/global_control.h"

using namespace surfstream;

TEST_CASE("fields: throughput on the dambreak scene", "[.fields_bench]") {
  SceneSpec spec;
  spec.name = "dambreak";
  spec.count = 200000;
  spec.radius = 0.01;
  SceneGenerator gen(spec);
  ParticleBlock all, block;
  while (gen.next(block, 1 << 16) > 0) {
    all.x.insert(all.x.end(), block.x.begin(), block.x.end());
    all.y.insert(all.y.end(), block.y.begin(), block.y.end());
    all.z.insert(all.z.end(), block.z.begin(), block.z.end());
  }
  const double r = spec.radius;
  BrickPlan plan;
  plan.lattice.dx = 0.5 * r;
  plan.lattice.anchor = {0, 0, 0};
  plan.brick_cells = 32;
  if (const char* b = std::getenv("SURFSTREAM_BENCH_BRICK")) plan.brick_cells = std::atoi(b);
  std::string methods = "zb05 ssp07 sph anisotropic apkg07";
  if (const char* m = std::getenv("SURFSTREAM_BENCH_METHODS")) methods = m;
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 1);
  double zb_rate = 0;
  std::istringstream in(methods);
  for (std::string method; in >> method;) {
    FieldOptions o;
    o.method = method;
    o.particle_radius = r;
    if (const char* m = std::getenv("SURFSTREAM_BENCH_MAX_STRETCH")) o.aniso_max_stretch = std::atof(m);
    std::unique_ptr<FieldMethod> field;
    try {
      field = make_field(o);
    } catch (const std::exception&) {
      continue;
    }
    BrickStages stages;
    stages.field = field.get();
    plan.halo = derive_halo(stages);
    LatticeParticles lp;
    for (size_t i = 0; i < all.size(); ++i) {
      lp.x.push_back(plan.lattice.to_rel(0, all.x[i]));
      lp.y.push_back(plan.lattice.to_rel(1, all.y[i]));
      lp.z.push_back(plan.lattice.to_rel(2, all.z[i]));
    }
    InCoreBins bins(plan, std::move(lp));
    // Process CPU time (the machine may be shared), best of two runs.
    auto cpu = [] {
      timespec t;
      clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
      return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
    };
    double s = 1e30;
    PipelineStats st;
    for (int rep = 0; rep < 2; ++rep) {
      const double t0 = cpu();
      st = run_bricks(plan, stages, bins, 4, {});
      s = std::min(s, cpu() - t0);
    }
    const double rate = double(all.size()) / s;
    if (method == "zb05") zb_rate = rate;
    std::printf("%-12s %8zu particles  %7.2f s  %9.0f particles/s  ratio %.2f  field(wall) %.2f s  "
                "gather(wall) %.2f s  mesh(wall) %.2f s  gathered %zu  triangles %zu  reach %.1f r\n",
                method.c_str(), all.size(), s, rate, zb_rate > 0 ? rate / zb_rate : 0.0,
                st.field_s, st.gather_s, st.mesh_s, st.gathered_particles, st.triangles,
                plan.halo.particle_reach / r);
  }
}

// Hidden: prints a hash of each method's mesh on a small scene, to compare the SSE and AVX2 row
// kernels across runs (SURFSTREAM_SIMD=sse): the hashes must be equal.
#include "test_fields_harness.h"
TEST_CASE("fields: mesh hash per method (compare SSE vs AVX2 runs)", "[.fields_hash]") {
  using namespace surfstream::testing;
  const double r = 0.05, dx = 0.5 * r;
  World w = bricks_scene(r, dx, 0.4, 21);
  for (const char* m : {"zb05", "ssp07", "sph", "anisotropic"}) {
    auto f = make_field(field_options(m, r));
    KeyedMesh km = reconstruct_field(w, *f, dx, 16);
    uint64_t h = 1469598103934665603ull;
    for (float v : km.positions) {
      uint32_t b;
      std::memcpy(&b, &v, 4);
      h = (h ^ b) * 1099511628211ull;
    }
    for (uint32_t i : km.indices) h = (h ^ i) * 1099511628211ull;
    std::printf("%-12s %zu triangles hash %016llx\n", m, km.triangles.size(),
                (unsigned long long)h);
  }
}
