// job_stats.h — what --stats-json writes: per frame its counts, memory plan and high-water
// marks, spill figures, per-stage times, the method's frame state and the mesh pass; per run
// the totals. Keys are stable (tools and benchmarks read them); values are measurements.
#pragma once
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>

#include "engine/quantization.h"
#include "io/job/frame_bricks.h"

namespace surfstream {

/// One frame's figures, gathered by the orchestrator once the frame is complete.
struct FrameStatsInput {
  const FrameBricks& frame;         ///< the frame's inputs: options, settings, input, plan, grid
  const FrameBricksResult& bricks;  ///< what the brick stage did
  const FrameState& state;          ///< the method's cross-frame state
  const std::string& source;
  const SpillStats& spill;
  uint64_t resident_bin_bytes, budget_high;
  size_t chunks;
  uint64_t bytes;
  double plan_s, complete_s;
};
nlohmann::json frame_stats(const FrameStatsInput& f);

/// The run's stats: totals of `sum`, the frames' stats, timings and peak RSS.
nlohmann::json run_stats(const ReconstructOptions& o, const JobSettings& s,
                         const ReconstructSummary& sum, nlohmann::json frames, double total_s);

nlohmann::json quant_json(const Quantization& q);

/// --temporal's figures for one frame: where its state came from (fresh, carried, loaded,
/// reset_gap), particles carried / new / clamped, mean correction (r), state bytes.
nlohmann::json temporal_frame_stats(const TemporalFrameStats& t, const std::string& state,
                                    uint64_t resident_bytes, uint64_t read_high_water_bytes,
                                    uint64_t file_bytes, double particle_radius);

}  // namespace surfstream
