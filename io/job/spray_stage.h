// spray_stage.h — stage "spray" of a frame (--spray): classifies the binned particles
// (engine/spray_classification.h), writes each owner brick's spray particles as one Draco point
// chunk (positions on the frame's quantization grid, radius, velocity / id when carried; points
// sorted by (z, y, x, id), so the bytes do not depend on input order or spilling) and, with
// --spray remove, hands the brick stage a view of the bins without them. A resumed frame
// classifies again and rewrites the same chunks. Memory: the classification's per-bin labels
// and boundary particles, plus the spray particles. With hysteresis and a previous frame the
// particles are classified a second time at the rejoin link (spray_hysteresis.h's Schmitt
// trigger), one classification at a time.
#pragma once
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <nlohmann/json.hpp>
#include <vector>

#include "engine/quantization.h"
#include "engine/spray_classification.h"
#include "engine/spray_hysteresis.h"
#include "io/chunk_cache.h"
#include "io/job/settings.h"
#include "io/spill_bins.h"

namespace surfstream {

struct SprayFrame {
  std::unique_ptr<SprayClassification> classes;
  std::unique_ptr<SprayFilteredSource> filtered;  ///< the bins without spray (remove mode)
  std::vector<ChunkRecord> points;                ///< one per owner brick holding spray
  uint64_t written = 0;                           ///< points in the chunks
  uint64_t raw_spray = 0;                         ///< before hysteresis
  uint64_t loose_candidates = 0;  ///< particles not attached at the rejoin link (when classified)
  std::optional<HysteresisStats> hysteresis;      ///< when applied
  std::string hysteresis_note;                    ///< why not, when asked for and not applied
  double seconds = 0;
  nlohmann::json stats() const;
  /// Adds the frame's spray figures to the job's totals.
  void add_totals(ReconstructSummary& sum) const;
};

/// The job's "spray" stats (with --spray): the settings and the totals.
nlohmann::json spray_run_stats(const ReconstructOptions& o, const JobSettings& s,
                               const ReconstructSummary& sum);

/// Runs the stage for frame `frame`; interrupted() on a signal. With `history` (hysteresis,
/// K = s.spray.hysteresis) and particle ids the classes are stabilised by id and `history`
/// advances to this frame; without ids the raw classes are used (stats say so).
/// `own` (optional, per bin of `bins`: an MPI rank's bins): only those bins' point chunks are
/// written and only their particles advance `history`.
SprayFrame run_spray_stage(const JobSettings& s, SpillBins& bins, const Quantization& q,
                           ChunkCacheWriter& cache, int64_t frame, SprayHistory* history,
                           bool ids, const std::vector<bool>* own = nullptr);

}  // namespace surfstream
