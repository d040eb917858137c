// frame_bricks.h — the brick stage of one frame: every brick is gathered, its field computed,
// the node stages run, marching cubes meshes it (brick_pipeline.h); with mesh smoothing, area
// normals or normal smoothing the mesh pass follows (mesh_smoothing_pass.h); each owned mesh
// gets its vertex attributes, is Draco-encoded on the frame's quantization grid and written as
// one chunk (--lod: plus one per coarser level, mesh_lod.h), and its record is journaled in
// brick order (bricks journaled by an interrupted run are replayed, not recomputed). With
// --field-vdb the final node values also go into the frame's level set, written once the
// bricks are done (before the frame is marked complete).
#pragma once
#include <cstdint>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <vector>

#include "engine/quantization.h"
#include "io/chunk_cache.h"
#include "io/job/chunk_records.h"
#include "io/job/memory_plan.h"
#include "io/job/read_and_bin.h"
#include "io/job/signals.h"
#include "io/job/stages.h"
#include "io/journal.h"
#include "io/progress.h"

namespace surfstream {

/// Everything the brick stage of a frame reads or writes.
struct FrameBricks {
  const ReconstructOptions& options;
  const JobSettings& settings;
  const JobStages& stages;
  const FrameInput& input;
  const FrameMemoryPlan& memory;
  const Quantization& quantization;
  const std::vector<AttributeQuantization>& attributes;
  int64_t index;                                        ///< the frame
  const std::map<uint64_t, JournalEntry>& done_before;  ///< bricks journaled by an earlier run
  ChunkCacheWriter& cache;
  FrameJournal& journal;
  CrashPoint& crash;
  ProgressLine& progress;
  /// Where the bricks gather (default: the input's bins; --spray remove: without spray).
  BrickSource* source = nullptr;
  /// --shard: per brick of the input's bins, whether this shard computes it (null: all).
  const std::vector<bool>* owned = nullptr;
  /// MPI exchange (io/mpi/exchange.h; null / empty otherwise): per brick, whether it is meshed
  /// here (with mesh smoothing pass 1 skips the others); per pass of the per-particle pass,
  /// per bin, whether it is computed here; the ranks' combined node reach.
  const std::vector<bool>* needed = nullptr;
  const std::vector<std::vector<bool>>* pass_bins = nullptr;
  std::function<double(double)> reduce_node_reach;
};

struct FrameBricksResult {
  explicit FrameBricksResult(int64_t frame) : chunks(frame) {}
  PipelineStats pipeline;
  SmoothedRunStats smoothed;      ///< the mesh pass (all zero without one)
  HeapSample heap_high;           ///< highest in-use / held-free heap seen at the trims
  FrameChunkRecords chunks;       ///< every non-empty brick's record
  std::vector<bool> brick_empty;  ///< per brick of the source: produced no triangle
  size_t resumed_bricks = 0;      ///< bricks replayed from the journal
  double bricks_s = 0;            ///< wall time of the brick stage
  nlohmann::json vdb_stats;       ///< --field-vdb's stats (null without)
};

/// Runs the stage; interrupted() on a signal.
FrameBricksResult run_frame_bricks(const FrameBricks& c);

}  // namespace surfstream
