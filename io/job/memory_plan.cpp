// The memory plan of a frame. See memory_plan.h.
#include "io/job/memory_plan.h"

#include <malloc.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "engine/error.h"
#include "formats/vdb_field_writer.h"
#include "io/memory_budget.h"
#include "io/record_spill_file.h"

namespace surfstream {
namespace {

constexpr size_t kMmapThresholdBytes = size_t(1) << 20;

}  // namespace

BrickMemory brick_memory(const BrickPlan& plan, const FieldMethod& field, size_t max_gather,
                         const FrameInput& f, AttributeSet attrs, int node_stage_floats) {
  // Carried attributes: 4 B per float per gathered particle (twice: gather + sort permutation),
  // a neighbour grid (~12 B per particle) for the interpolation, and per vertex their floats
  // in the mesh and Draco's encoder.
  const uint64_t attr_floats = (attrs.velocity ? 3 : 0) + (attrs.density ? 1 : 0);
  BrickMemory m;
  // A brick's node box, clipped (as the pipeline does) to the frame's particles plus reach.
  NodeBox box = plan.node_box({0, 0, 0});
  int64_t cells[3];
  for (int a = 0; a < 3; ++a) {
    const double reach = plan.halo.particle_reach / plan.lattice.dx + plan.halo.node_halo + 2;
    const int64_t span = int64_t(std::ceil((f.hi[a] - f.lo[a]) / plan.lattice.dx + 2 * reach));
    box.hi[a] = box.lo[a] + std::min<int64_t>(box.size(a) - 1, span);
    cells[a] = std::min<int64_t>(plan.brick_cells, span);
  }
  // Field workspace + φ + the marching-cubes edge list.
  m.node_bytes = field.workspace_bytes(box) + uint64_t(box.count()) * (4 + 8 + 4 * node_stage_floats);
  // Gathered particles plus the sort keys and permutation of the global order.
  // Per-particle quantities travel with the gathered particles (twice: gather + sort).
  const ParticleQuantity* pq = field.particle_quantity();
  const uint64_t quantity_bytes = pq ? 8ull * pq->channels() : 0;
  m.particle_bytes =
      uint64_t(max_gather) * (20 + 32 + 4 + field.bytes_per_gathered_particle() + quantity_bytes +
                              (attr_floats ? 8 * attr_floats + 12 : 0));
  // The per-particle pass gathers its quantity's reach around a bin (the same bins in flight):
  // when that exceeds the brick halo, scale by the volume ratio of the two gathers.
  if (pq && pq->reach() > plan.halo.particle_reach) {
    const double w = plan.brick_cells * plan.lattice.dx;
    const double ratio = (w + 2 * pq->reach()) / (w + 2 * plan.halo.particle_reach);
    m.particle_bytes = uint64_t(double(m.particle_bytes) * ratio * ratio * ratio);
  }
  // Owned mesh: a surface crossing the brick ~24 B² triangles (folded sheets included), at
  // ~40 B per triangle with its vertices, plus Draco's encoder at ~4× the raw mesh.
  const uint64_t face =
      uint64_t(std::max({cells[0] * cells[1], cells[1] * cells[2], cells[0] * cells[2]}));
  const uint64_t tris = 24ull * face;
  m.mesh_bytes = tris * (40 + 4 * attr_floats) * 5;
  m.mesh_triangles = tris;
  m.per_brick = m.node_bytes + m.particle_bytes + m.mesh_bytes;
  return m;
}

namespace {

// The bound for one brick of the frame: brick_memory, plus under --field-vdb its band list
// (16 bytes per owned node at most); and the grid's share (what the frame's whole node box
// could need as leaves, at most a quarter of the budget; the writer fails clearly past it).
BrickMemory frame_brick_memory(const JobSettings& s, const BrickPlan& plan, const FieldMethod& field,
                               size_t max_gather, const FrameInput& in, uint64_t* vdb_reserve) {
  // The node stages run one after another on the brick's grid; the largest working copy
  // counts: grid smoothing 2 floats per node, PDE reinitialisation 5, the solid boundary 1
  // (its cut mesher's per-node cut value and wall flag after it: 5 bytes, 2 floats' room).
  const int stage_floats = std::max({s.grid_smoothing ? 2 : 0, s.pde_smoothing ? 5 : 0,
                                     s.boundary.on ? 2 : 0});
  BrickMemory b = brick_memory(plan, field, max_gather, in, s.attributes, stage_floats);
  *vdb_reserve = 0;
  if (s.field_vdb) {
    NodeBox fb;
    for (int a = 0; a < 3; ++a) {
      const double reach = plan.halo.particle_reach / plan.lattice.dx + 2;
      fb.hi[a] = int64_t(std::ceil((in.hi[a] - in.lo[a]) / plan.lattice.dx + 2 * reach));
    }
    *vdb_reserve = std::min<uint64_t>(field_vdb_bytes_bound(fb), s.usable_memory / 4);
    b.per_brick += uint64_t(plan.brick_cells) * plan.brick_cells * plan.brick_cells * 16;
  }
  // --lod: meshoptimizer's working arrays, the topology checks and the error grids, a level
  // mesh and its encoder (the level-0 payload is freed first): about the owned mesh again.
  if (s.lod > 0 && s.lod_region <= 1) {  // --lod-region: after the bricks (lod_regions.h)
    const uint64_t lod_bytes = b.mesh_bytes;
    b.mesh_bytes += lod_bytes;
    b.per_brick += lod_bytes;
  }
  return b;
}

void require_one_brick(const JobSettings& s, uint64_t per_brick, uint64_t vdb_reserve,
                       const char* which, uint64_t carried_bytes = 0) {
  const uint64_t min_limit =
      kFixedOverheadBytes + s.spill.cache_budget + vdb_reserve + per_brick + carried_bytes;
  if (carried_bytes > 0 && s.memory_limit < min_limit)
    throw Error(Stage::settings,
                "--memory-limit " + format_size(s.memory_limit) +
                    " cannot hold the carried state (--temporal, --spray hysteresis) of this "
                    "frame (" + format_size(carried_bytes) + ") and one brick; the smallest "
                    "workable limit is " + format_size(min_limit));
  if (s.memory_limit < min_limit)
    throw Error(Stage::settings, "--memory-limit " + format_size(s.memory_limit) +
                                     " is too small for one brick of " + which +
                                     "; the smallest workable limit is " + format_size(min_limit) +
                                     " (or use a smaller --brick-cells)");
}

}  // namespace

void check_carried_state_while_reading(const JobSettings& s, uint64_t state_bytes,
                                       const std::string& frame, uint64_t scratch_bytes) {
  const uint64_t need =
      state_bytes + std::max(scratch_bytes, s.spill.buffer_budget) + kFixedOverheadBytes;
  if (need > s.memory_limit)
    throw Error(Stage::settings,
                "--memory-limit " + format_size(s.memory_limit) + " cannot hold --temporal's "
                "state while frame " + frame + " is read (" + format_size(state_bytes) +
                "); use at least " + format_size(need + (64ull << 20)));
}

void check_memory_before_input(const JobSettings& s, const BrickPlan& plan,
                               const FieldMethod& field) {
  // The smallest brick any input can give: one particle (a frame's bbox a point), so the
  // node box is clipped to the particle's reach; its mesh and field workspace alone.
  FrameInput point;
  uint64_t vdb_reserve = 0;
  const BrickMemory b = frame_brick_memory(s, plan, field, 1, point, &vdb_reserve);
  require_one_brick(s, b.per_brick, vdb_reserve, "any input (checked before reading)");
}

FrameMemoryPlan plan_frame_memory(const JobSettings& s, const BrickPlan& plan,
                                  const FieldMethod& field, const FrameInput& in,
                                  uint64_t carried_bytes) {
  SpillBins& bins = *in.bins;
  const SpillSettings& spill = s.spill;
  const uint64_t usable = s.usable_memory;
  FrameMemoryPlan m;
  // A frame that spilled keeps nothing resident (the decoded-bin cache serves the gathers):
  // flush it whole now. Otherwise everything stays resident for the moment (trimmed to the
  // plan's budget below).
  const bool spilled = bins.stats().flushes > 0;
  bins.finish(spilled ? 0 : UINT64_MAX);
  m.brick = frame_brick_memory(s, plan, field, bins.max_gather(), in, &m.vdb_reserve);
  m.carried_bytes = carried_bytes;
  require_one_brick(s, m.brick.per_brick, m.vdb_reserve, "this frame", carried_bytes);
  m.room = usable - spill.cache_budget - m.vdb_reserve - carried_bytes;
  m.in_flight = std::min<uint64_t>(size_t(2 * s.threads), m.room / m.brick.per_brick);
  m.in_flight = std::max<size_t>(m.in_flight, 1);
  // The method's cross-frame state (apkg07's carry) must fit beside the bricks in flight.
  m.state_bytes = field.frame_state_bytes(in.particles, in.ids);
  m.state_fits = m.state_bytes > 0 && m.room > m.in_flight * m.brick.per_brick + m.state_bytes;
  const uint64_t after_bricks =
      m.room - m.in_flight * m.brick.per_brick - (m.state_fits ? m.state_bytes : 0);
  // What the bricks in flight (and the state) leave: resident bins, then the field's
  // per-particle quantities (below).
  const uint64_t resident_budget = after_bricks;
  // A spilled frame's binning heap goes back to the system: the brick stage's memory is
  // then the same for 10M particles as for 100M.
  if (!spilled) bins.finish(resident_budget);
  if (spilled) {
    malloc_trim(0);
    // Out of core, a fixed heap policy from here on: glibc raises its mmap threshold each
    // time a large block is freed, after which the per-brick buffers (node grids, gathers,
    // meshes: 1-30 MB) come from the heaps and leave them fragmented, so RSS crept with the
    // number of bricks. A fixed threshold keeps blocks of 1 MB and more in their own
    // mappings, given back when freed (docs/history.md). In-core frames keep glibc's default
    // (faster; their RSS is bounded by the frame).
    mallopt(M_MMAP_THRESHOLD, int(kMmapThresholdBytes));
  }
  // The field's per-particle quantities (particle_quantities.h; run_bricks computes them
  // first): resident in what the resident bins leave of their budget, the rest spilled
  // (compressed) to the work directory.
  // A spilled frame gives them a fixed share of what the bricks leave (an eighth resident, an
  // eighth for the LRU of spilled bins read back), so memory stays on the same plateau for
  // any input size; an in-core frame keeps them beside its bins. A multi-pass quantity holds
  // two stores at a time (the previous pass's and the one being written): each gets half.
  if (const ParticleQuantity* pq = field.particle_quantity()) {
    const uint64_t want = in.particles * pq->channels() * sizeof(float);
    const uint64_t left = spilled ? after_bricks / 8
                          : resident_budget > bins.resident_bytes()
                              ? resident_budget - bins.resident_bytes()
                              : 0;
    const uint64_t lru = spilled ? std::min(want, after_bricks / 8) : 0;
    const uint64_t stores = pq->passes() > 1 ? 2 : 1;
    m.quantity_budget = std::min(want, left) + lru;
    bins.set_quantity_storage(
        {std::min(want, left) / stores,
         [&spill, &bins, n = size_t(0)]() mutable -> std::unique_ptr<RecordSpill> {
           return std::make_unique<RecordSpillFile>(spill.work_dir, bins.bin_keys().size(),
                                                    spill.zstd_level, spill.keep_work,
                                                    "quantities_" + std::to_string(n++) + ".spq");
         },
         lru / stores});
  }
  m.after_bricks = after_bricks;
  m.out_of_core = bins.stats().flushes > 0 || !m.state_fits;
  return m;
}

uint64_t budget_high_water(const FrameMemoryPlan& m, const SpillBins& bins, const PipelineStats& ps,
                           const SmoothedRunStats& smoothed) {
  const SpillStats ss = bins.stats();
  return kFixedOverheadBytes +
         std::max<uint64_t>(ss.buffer_high_water * 2,
                            bins.resident_bytes() + ss.table_bytes + ss.cache_high_water +
                                m.quantity_budget + ps.max_in_flight * m.brick.per_brick +
                                (m.state_fits ? m.state_bytes : 0) + m.vdb_reserve +
                                smoothed.store_bytes +
                                smoothed.second_in_flight * smoothed.pass_bytes_per_group);
}

HeapSample heap_sample() {
  const struct mallinfo2 i = mallinfo2();
  return {uint64_t(i.uordblks), uint64_t(i.fordblks), uint64_t(i.hblkhd)};
}

void trim_heap() { malloc_trim(0); }

}  // namespace surfstream
