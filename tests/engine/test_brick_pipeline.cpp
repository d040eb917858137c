// run_bricks with waiting bricks (PipelineHooks::waiting_bricks): finished bricks that freed
// their mesh may wait for emission beyond max_in_flight; emission stays in brick order, the
// bricks computed at once stay within max_in_flight, and every brick's mesh is the same.
#include <catch2/catch.hpp>
#include <tbb/global_control.h>

#include <mutex>
#include <vector>

#include "engine/fields/zhu_bridson.h"
#include "engine_helpers.h"

namespace surfstream::testing {
namespace {

struct Emitted {
  std::vector<size_t> order;
  std::vector<size_t> triangles;
  PipelineStats stats;
};

Emitted run(size_t waiting, size_t in_flight, int threads) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
  // A ball of radius 1.2 sampled at 0.8 r, r = 0.1, cells of r/2, bricks of 8 cells (~500).
  const ZhuBridsonField field({0.1, 0.4, 0.0});
  BrickPlan plan;
  plan.brick_cells = 8;
  plan.lattice = Lattice{{0, 0, 0}, 0.05};
  BrickStages stages;
  stages.field = &field;
  plan.halo = derive_halo(stages);
  InCoreBins bins(plan, to_lattice(from_scene_lattice(0.08, 1.2, {0, 0, 0}), plan.lattice));
  Emitted out;
  std::mutex m;
  std::vector<size_t> finished(bins.bricks().size(), 0);
  PipelineHooks hooks;
  hooks.waiting_bricks = waiting;
  hooks.finish = [&](BrickResult& b) {  // as the reconstruct job's: the mesh goes here
    std::lock_guard<std::mutex> lock(m);
    finished[b.index] = b.mesh.triangle_count();
    b.mesh = BrickMesh();
  };
  hooks.emit = [&](BrickResult& b) {
    out.order.push_back(b.index);
    out.triangles.push_back(finished[b.index]);
    CHECK(b.triangles == finished[b.index]);
  };
  out.stats = run_bricks(plan, stages, bins, in_flight, hooks);
  return out;
}

}  // namespace

TEST_CASE("brick pipeline: waiting bricks keep the order and the bricks computed at once",
          "[brick_pipeline]") {
  const Emitted plain = run(0, 4, 2);
  const Emitted waiting = run(64, 2, 2);
  REQUIRE(plain.order.size() > 100);
  for (size_t i = 0; i < waiting.order.size(); ++i) REQUIRE(waiting.order[i] == i);
  CHECK(waiting.triangles == plain.triangles);
  CHECK(waiting.stats.triangles == plain.stats.triangles);
  CHECK(waiting.stats.triangles > 0);
  // Counted while computed: at most the threads, within the plan's bricks in flight.
  CHECK(waiting.stats.max_in_flight <= 2);
  CHECK(waiting.stats.max_in_flight >= 1);
  // Fewer slots than threads: no waiting bricks (each brick computed keeps its slot).
  const Emitted one = run(64, 1, 2);
  CHECK(one.stats.max_in_flight == 1);
  CHECK(one.triangles == plain.triangles);
}

}  // namespace surfstream::testing
