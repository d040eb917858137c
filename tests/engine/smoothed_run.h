// Shared helper for mesh-smoothing tests: both passes of a smoothed frame in core
// (run_bricks_smoothed), the owned meshes stitched by edge key into one mesh (seam vertices and
// normals must agree, else it throws).
#pragma once
#include <algorithm>
#include <map>
#include <stdexcept>

#include "engine/pipeline/mesh_smoothing_pass.h"
#include "engine_helpers.h"

namespace surfstream::testing {

/// field_method: the field (default zb05, support 4 r).
inline KeyedMesh smoothed_keyed(const World& w, double r, int brick,
                                const MeshSmoothingSettings& s, size_t* reverted = nullptr,
                                uint64_t store_budget = UINT64_MAX, RecordSpill* spill = nullptr,
                                SmoothedRunStats* stats = nullptr,
                                NormalMode normals = NormalMode::none,
                                const FieldMethod* field_method = nullptr) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 2);
  BrickPlan plan;
  plan.lattice.anchor = {-0.0371, 0.0113, -0.0052};
  plan.lattice.dx = 0.5 * r;
  plan.brick_cells = brick;
  if (brick >= 4096) plan.brick_origin = {-brick / 2, -brick / 2, -brick / 2};
  ZhuBridsonField field({r, 4 * r, 0.0});
  BrickStages stages;
  stages.field = field_method ? field_method : &field;
  stages.normals = normals;
  stages.normal_support = 4 * r;
  plan.halo = derive_halo(stages);
  InCoreBins bins(plan, to_lattice(w, plan.lattice));
  std::array<double, 3> lo{1e9, 1e9, 1e9}, hi{-1e9, -1e9, -1e9};
  for (auto& p : w.p)
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], p[a] - 0.1);
      hi[a] = std::max(hi[a], p[a] + 0.1);
    }
  const Quantization q = make_quantization(plan.lattice, lo, hi);
  KeyedMesh out;
  PipelineHooks hooks;
  hooks.emit = [&](BrickResult& b) {
    add_keyed(out, b.mesh);
  };
  SmoothedRunStats st = run_bricks_smoothed(plan, stages, bins, s, 4 * r, q, 4,
                                            uint64_t(1) << 32, hooks, store_budget, spill);
  if (reverted) *reverted = st.reverted;
  if (stats) *stats = st;
  finish_keyed(out);
  return out;
}


}  // namespace surfstream::testing
