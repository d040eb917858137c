// memory_plan.h — how a frame shares the memory budget. The limit minus the fixed start-up cost
// is shared by the binning buffers (settings.h), the decoded-bin cache, the --field-vdb grid,
// the bricks in flight (at most 2 per thread, each bounded by BrickMemory), the method's
// cross-frame state (FieldMethod::frame_state_bytes), the resident bins and the per-particle
// quantities, in that order. Every buffer counts; what does not fit spills.
#pragma once
#include <cstdint>
#include <string>

#include "engine/fields/field.h"
#include "engine/pipeline/mesh_smoothing_pass.h"
#include "io/job/read_and_bin.h"
#include "io/job/settings.h"

namespace surfstream {

/// What one brick in flight can need at most.
struct BrickMemory {
  uint64_t per_brick = 0, node_bytes = 0, particle_bytes = 0, mesh_bytes = 0;
  uint64_t mesh_triangles = 0;  ///< the triangles mesh_bytes covers, with Draco's encoder
};

/// The bound for the frame's bricks: node workspace, gathered particles (with quantities and
/// attributes), the owned mesh and Draco's encoder.
/// `node_stage_floats`: the node stages' working copies, floats per node (the largest stage).
BrickMemory brick_memory(const BrickPlan& plan, const FieldMethod& field, size_t max_gather,
                         const FrameInput& f, AttributeSet attrs, int node_stage_floats = 0);

struct FrameMemoryPlan {
  BrickMemory brick;
  uint64_t vdb_reserve = 0;      ///< the --field-vdb grid's share
  uint64_t room = 0;             ///< usable − decoded-bin cache − vdb_reserve
  size_t in_flight = 1;          ///< bricks in flight allowed
  uint64_t state_bytes = 0;      ///< the method's cross-frame state (0 = none)
  uint64_t carried_bytes = 0;    ///< the job's carried state (--temporal, spray history), budgeted
  bool state_fits = false;       ///< it fits beside the bricks in flight
  uint64_t after_bricks = 0;     ///< what the bricks and the state leave
  uint64_t quantity_budget = 0;  ///< the per-particle quantities' resident + LRU bytes
  /// The frame spilled, or its method state does not fit (FrameStart::out_of_core).
  bool out_of_core = false;
};

/// Before any input is read: Error(Stage::settings) when the limit cannot hold the fixed
/// costs and the smallest brick any input could give (one particle). Larger bricks are
/// bounded by plan_frame_memory once binning knows the largest gather.
void check_memory_before_input(const JobSettings& s, const BrickPlan& plan,
                               const FieldMethod& field);

/// Error(Stage::settings) when --memory-limit cannot hold --temporal's state (`state_bytes`:
/// the previous frame's and the next one's) beside the binning buffers while `frame` is read.
/// Called before reading when the header gives the particle count, after it otherwise.
/// `scratch_bytes`: the filter's solve scratch, alive before the binning buffers are.
void check_carried_state_while_reading(const JobSettings& s, uint64_t state_bytes,
                                       const std::string& frame, uint64_t scratch_bytes = 0);

/// Plans the frame after read_and_bin: finishes the bins (a spilled frame flushed whole, an
/// in-core one trimmed to what the bricks leave), fixes the heap policy out of core, sets up
/// the per-particle quantities' storage (resident share, spill files in the work directory).
/// `carried_bytes`: the job's cross-frame state held through the frame (--temporal's filter,
/// the spray history), taken off the top. Throws Error(Stage::settings) when the limit cannot
/// hold it and one brick.
FrameMemoryPlan plan_frame_memory(const JobSettings& s, const BrickPlan& plan,
                                  const FieldMethod& field, const FrameInput& in,
                                  uint64_t carried_bytes = 0);

/// The most the frame's budgeted buffers held at once (the stats' budget_high_water_bytes).
uint64_t budget_high_water(const FrameMemoryPlan& m, const SpillBins& bins, const PipelineStats& ps,
                           const SmoothedRunStats& smoothed);

/// The malloc heap at one moment (glibc mallinfo2, all arenas): bytes in use, free inside the
/// heaps (fragmentation; the trims give their whole pages back, so not all of it is resident),
/// and mmapped blocks. Sampled before each periodic trim, for --stats-json.
struct HeapSample {
  uint64_t in_use = 0, held_free = 0, mmapped = 0;
};
HeapSample heap_sample();

/// Returns free heap pages to the system (malloc_trim).
void trim_heap();

}  // namespace surfstream
