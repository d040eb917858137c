// frame_carriers.h — stage "carriers" of a job: the cross-frame state carried from frame to
// frame (--temporal's TemporalFilter; --spray's hysteresis SprayHistory with K > 1). Per frame
// it decides where the state comes from (carried from the frame before, loaded from OUTDIR/state
// when that frame was completed by an earlier run, fresh for the job's first frame, reset on a
// gap), checks that --memory-limit holds it, writes it (carried_state.h) before the manifest
// marks the frame complete and removes the older files once it does. Cost: the carriers' own
// memory, one state file write per frame.
#pragma once
#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "engine/spray_hysteresis.h"
#include "engine/temporal_filter.h"
#include "io/chunk_cache.h"
#include "io/job/settings.h"
#include "io/job/shard.h"
#include "io/job/signals.h"
#include "io/progress.h"
#include "io/reconstruct.h"

namespace surfstream {

/// The job's carriers; the orchestrator calls one method per named point of each frame.
class FrameCarriers {
 public:
  FrameCarriers(const ReconstructOptions& o, const JobSettings& s);

  TemporalFilter* temporal() { return temporal_.get(); }  ///< null without --temporal
  SprayHistory* spray_history() { return spray_.get(); }  ///< null without hysteresis

  /// Before the first frame: refuses (Error(Stage::settings), one line) a range that starts
  /// after the sequence's start — the input has the frame before it — without that frame's
  /// state in the cache or OUTDIR/state (a job-array task run before its predecessor): its
  /// state would start fresh and the frames differ from one run over the sequence. Passes
  /// with --fresh-state (the user asks for the fresh start).
  void check_range_start(const ChunkCacheWriter* cache) const;
  /// Before frame `index` is read: brings in the state it starts from (kept, loaded from
  /// OUTDIR/state, fresh, or reset on a gap, which is reported on stderr).
  void begin_frame(int64_t index, const ChunkCacheWriter* cache, ProgressLine& progress);
  /// The frame was read (the temporal filter saw every particle): it finishes the filter's
  /// frame; the spray history advances in the spray stage.
  void frame_read(int64_t index, TemporalFrameStats& t);
  /// The frame could not be read: the half-built state is gone; the next frame sees a gap.
  void frame_failed();
  /// The carried state's resident bytes for the memory plan; Error(Stage::settings) when
  /// --memory-limit cannot hold it while frame `index` is read.
  uint64_t check_memory(int64_t index);
  /// Writes frame `index`'s state (durably), before the manifest marks the frame complete.
  void save(int64_t index, CrashPoint& crash);
  /// The frame is complete: the older state files go. Shards (`shard`): only frames before
  /// `index`, and only when this process composed the frame (`composed`): another shard may
  /// still be writing a later frame's file, and a shard resumes from its own last fragment's.
  void frame_completed(int64_t index, bool shard = false, bool composed = true);
  /// Shards resuming: this process's fragment of frame `index` is done, so OUTDIR/state holds
  /// that frame's state (written before the fragment) even while the manifest lacks it.
  void frame_on_disk(int64_t index) { on_disk_frame_ = index; }
  /// The frame's "temporal" stats (with --temporal).
  void add_frame_stats(nlohmann::json& frame_stats, const TemporalFrameStats& t) const;
  /// The job's "temporal_resets" (with --temporal).
  void add_run_stats(nlohmann::json& stats) const;
  /// Whether this process writes and removes OUTDIR/state files (default true; MPI ranks:
  /// rank 0 only, the others hold the same state).
  void set_state_writer(bool on) { writer_ = on; }
  /// MPI ranks exchanging the per-id state (--temporal by id, spray hysteresis;
  /// io/mpi/exchange.h): the carriers hold the ids rank `shard.index` owns; a loaded state
  /// keeps those, save() gathers every rank's on rank 0 (collective; rounds of at most
  /// `round_bytes`).
  void set_distributed(const ShardSpec& shard, uint64_t round_bytes) {
    dist_ = shard;
    dist_round_ = round_bytes;
  }

 private:
  void reset();

  const ReconstructOptions& o_;
  const JobSettings& s_;
  std::unique_ptr<TemporalFilter> temporal_;
  std::unique_ptr<SprayHistory> spray_;
  bool on_ = false;
  bool writer_ = true;
  std::optional<ShardSpec> dist_;
  uint64_t dist_round_ = 0;
  uint64_t state_hash_ = 0;
  static constexpr int64_t kNoFrame = INT64_MIN;
  int64_t carried_frame_ = kNoFrame;  ///< the frame whose end the carriers hold
  int64_t on_disk_frame_ = kNoFrame;  ///< frame_on_disk()
  size_t resets_ = 0;
  // This frame's figures, for its stats.
  std::string label_;
  uint64_t read_bytes_ = 0, carried_bytes_ = 0, file_bytes_ = 0, scratch_bytes_ = 0;
};

}  // namespace surfstream
