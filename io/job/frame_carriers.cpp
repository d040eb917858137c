// The job's cross-frame carriers. See frame_carriers.h.
#include "io/job/frame_carriers.h"

#include <cstdio>
#include <exception>
#include <filesystem>
#include <vector>

#include "engine/error.h"
#include "io/job/carried_state.h"
#include "io/job/job_stats.h"
#include "io/job/manifest_parameters.h"
#include "io/job/memory_plan.h"
#include "io/mpi/exchange.h"
#include "io/sequence.h"

namespace surfstream {

FrameCarriers::FrameCarriers(const ReconstructOptions& o, const JobSettings& s) : o_(o), s_(s) {
  if (s.temporal) temporal_ = std::make_unique<TemporalFilter>(*s.temporal);
  // --spray hysteresis (K > 1): the per-id classes (spray_hysteresis.h), section "spray".
  if (s.spray.on && s.spray.hysteresis > 1) spray_ = std::make_unique<SprayHistory>();
  on_ = temporal_ || spray_;
  state_hash_ = carried_state_hash(o);
}

void FrameCarriers::reset() {
  if (temporal_) temporal_->reset();
  if (spray_) *spray_ = SprayHistory();
}

void FrameCarriers::check_range_start(const ChunkCacheWriter* cache) const {
  if (!on_ || o_.fresh_state || s_.frames.empty() || !is_frame_pattern(o_.input)) return;
  const int64_t first = s_.frames.front().first, pred = first - s_.frame_step;
  if (pred < 0) return;
  std::error_code ec;
  if (!std::filesystem::exists(expand_frame_pattern(o_.input, pred), ec)) return;  // the start, or a gap
  const FrameRecord* rec = cache ? cache->manifest().find_frame(pred) : nullptr;
  if ((rec && rec->complete) || std::filesystem::exists(carried_state_path(o_.outdir, pred), ec)) return;
  const char* what = temporal_ && spray_ ? "--temporal and --spray-hysteresis carry"
                     : temporal_         ? "--temporal carries"
                                         : "--spray-hysteresis carries";
  throw Error(Stage::settings,
              std::string(what) + " state from frame to frame, but the run starts at frame " +
                  std::to_string(first) + " and the cache has no state of frame " + std::to_string(pred) +
                  " (the input has it): run the frames before it first (chain ranges with --resume) or "
                  "pass --fresh-state to start fresh");
}

void FrameCarriers::begin_frame(int64_t index, const ChunkCacheWriter* cache,
                                ProgressLine& progress) {
  label_.clear();
  read_bytes_ = carried_bytes_ = file_bytes_ = scratch_bytes_ = 0;
  if (!on_) return;
  // The carried state this frame starts from: the previous frame's (kept, or loaded from
  // OUTDIR/state when that frame was completed by an earlier run); none for the job's first
  // frame; a gap (the previous frame missing or skipped) resets it.
  const int64_t pred = index - s_.frame_step;
  const FrameRecord* pred_rec = cache ? cache->manifest().find_frame(pred) : nullptr;
  if (carried_frame_ != kNoFrame && carried_frame_ == pred) {
    label_ = "carried";
  } else if ((pred_rec && pred_rec->complete) || on_disk_frame_ == pred) {
    const CarriedState st = read_carried_state(o_.outdir, pred, state_hash_);
    auto section = [&](const char* name) -> const std::vector<uint8_t>& {
      const auto sec = st.sections.find(name);
      if (sec == st.sections.end())
        throw Error(Stage::resume, carried_state_path(o_.outdir, pred).string() + ": no " +
                                       name + " section in the state file");
      return sec->second;
    };
    try {
      if (temporal_) temporal_->load(section("temporal"));
      if (temporal_ && dist_) {  // this rank keeps the ids it owns
        std::vector<TemporalRecord> all = temporal_->take_previous();
        std::erase_if(all, [&](const TemporalRecord& r) {
          return state_owner(r.id, size_t(dist_->count)) != size_t(dist_->index);
        });
        all.shrink_to_fit();
        temporal_->set_previous(std::move(all));
      }
      if (spray_) *spray_ = decode_spray_history(section("spray"));
      if (spray_ && dist_)  // this rank keeps the ids it owns
        std::erase_if(spray_->state, [&](const auto& e) {
          return state_owner(e.first, size_t(dist_->count)) != size_t(dist_->index);
        });
    } catch (const Error&) {
      throw;
    } catch (const std::exception& e) {
      throw Error(Stage::resume, carried_state_path(o_.outdir, pred).string() +
                                     ": corrupt state section (" + e.what() + ")");
    }
    label_ = "loaded";
  } else if (index == s_.frames.front().first) {
    reset();
    label_ = "fresh";
  } else {
    reset();
    label_ = "reset_gap";
    ++resets_;
    progress.clear();
    const char* what = temporal_ && spray_ ? "temporal state and spray hysteresis"
                       : temporal_         ? "temporal state"
                                           : "spray hysteresis";
    std::fprintf(stderr,
                 "surfstream: frame %lld: %s reset: frame %lld is missing "
                 "(a gap in the sequence)\n",
                 (long long)index, what, (long long)pred);
  }
}

void FrameCarriers::frame_read(int64_t index, TemporalFrameStats& t) {
  if (temporal_) {
    read_bytes_ = temporal_->resident_bytes();
    scratch_bytes_ = temporal_->scratch_bytes();
    temporal_->finish_frame(t);
  }
  if (on_) carried_frame_ = index;
}

void FrameCarriers::frame_failed() {
  if (!on_) return;
  reset();
  carried_frame_ = kNoFrame;
}

uint64_t FrameCarriers::check_memory(int64_t index) {
  carried_bytes_ = temporal_ ? temporal_->resident_bytes() : 0;
  // Already refused before reading where the input's header gives the particle count.
  if (temporal_)
    check_carried_state_while_reading(s_, read_bytes_, std::to_string(index), scratch_bytes_);
  return carried_bytes_ + (spray_ ? spray_history_bytes(*spray_) : 0);
}

void FrameCarriers::save(int64_t index, CrashPoint& crash) {
  // The carried state goes to disk (durably) before the manifest marks the frame complete; the
  // previous frame's file only once it is (a crash between the two resumes from either).
  if (!on_) return;
  std::vector<TemporalRecord> gathered;  // distributed: every rank's owned records, on rank 0
  if (temporal_ && dist_)
    gathered = gather_temporal_state(temporal_->previous(), dist_round_, *dist_);
  SprayHistory spray_all;  // distributed: every rank's owned entries, on rank 0
  if (spray_ && dist_) spray_all = gather_spray_history(*spray_, dist_round_, *dist_);
  if (!writer_) return;  // MPI ranks but rank 0: rank 0 writes the same bytes
  CarriedState cs;
  cs.frame = index;
  cs.params_hash = state_hash_;
  if (temporal_)
    cs.sections["temporal"] =
        dist_ ? TemporalFilter::save_records(gathered) : temporal_->save();
  if (spray_) cs.sections["spray"] = encode_spray_history(dist_ ? spray_all : *spray_);
  file_bytes_ = write_carried_state(o_.outdir, cs);
  crash.hit("state");
}

void FrameCarriers::frame_completed(int64_t index, bool shard, bool composed) {
  if (!on_ || !writer_) return;
  if (!shard)
    remove_other_carried_states(o_.outdir, index);
  else if (composed)
    remove_older_carried_states(o_.outdir, index);
}

void FrameCarriers::add_frame_stats(nlohmann::json& frame_stats,
                                    const TemporalFrameStats& t) const {
  if (temporal_)
    frame_stats["temporal"] = temporal_frame_stats(t, label_, carried_bytes_, read_bytes_,
                                                   file_bytes_, s_.particle_radius);
}

void FrameCarriers::add_run_stats(nlohmann::json& stats) const {
  if (temporal_) stats["temporal_resets"] = resets_;
}

}  // namespace surfstream
