// The reconstruct job (io/reconstruct.h): the orchestrator of its stages, which live beside it
// in io/job/ (docs/architecture.md has the picture).
#include "io/reconstruct.h"

#include <tbb/global_control.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>

#include "engine/error.h"
#include "io/chunk_cache.h"
#include "io/job/frame_bricks.h"
#include "io/job/frame_carriers.h"
#include "io/job/job_stats.h"
#include "io/job/lod_regions.h"
#include "io/job/manifest_parameters.h"
#include "io/job/memory_plan.h"
#include "io/job/read_and_bin.h"
#include "io/job/resume_check.h"
#include "io/job/settings.h"
#include "io/job/shard.h"
#include "io/mpi/exchange.h"
#include "io/mpi/mpi_session.h"
#include "io/job/signals.h"
#include "io/job/spray_stage.h"
#include "io/job/stages.h"
#include "io/job/timing.h"
#include "io/mesh_export.h"
#include "io/sequence.h"

namespace surfstream {
namespace fs = std::filesystem;

ReconstructSummary run_reconstruct(const ReconstructOptions& o) {
  // Stage: settings, resolved once (world units, enums, frames, memory limit, work directory).
  JobSettings settings = resolve_settings(o);
  const ShardSpec shard = resolve_shard(o, settings);  // --shard / mpirun rank: some bricks only
  if (shard.on()) settings.spill.work_dir += shard.tag();  // each shard spills on its own
  const JobSettings s = std::move(settings);
  const auto t_start = JobClock::now();
  std::optional<tbb::global_control> threads;
  if (o.threads > 0) threads.emplace(tbb::global_control::max_allowed_parallelism, o.threads);
  // Stage: the per-brick computation (field method, node stages, normals) and the brick plan.
  JobStages stages(s);
  FieldMethod& field = stages.field();
  const BrickPlan& plan = stages.plan();
  check_memory_before_input(s, plan, field);  // a limit no brick fits: refused before reading

  const ManifestHeader header = manifest_header(o, plan, field);

  ReconstructSummary sum;
  nlohmann::json frame_stats_list = nlohmann::json::array();
  std::unique_ptr<ChunkCacheWriter> cache;
  std::optional<Quantization> seq_q;
  if (o.domain) seq_q = make_quantization(plan.lattice, o.domain->lo, o.domain->hi);
  ProgressLine progress(o.quiet);
  SignalGuard signals;
  CrashPoint crash;

  // Stage: the carriers, the cross-frame state (--temporal, --spray hysteresis) kept in
  // OUTDIR/state (frame_carriers.h).
  FrameCarriers carriers(o, s);
  carriers.set_state_writer(!(shard.on() && mpi_world()) || shard.index == 0);

  // Resuming: reopen the cache now (refusing other parameters) and keep its sequence grid.
  if (o.resume && fs::exists(o.outdir / kManifestFileName)) {
    cache = std::make_unique<ChunkCacheWriter>(o.outdir, false, header, true);
    check_resumable(o, s, field, cache->manifest());  // options that cannot resume: now
    if (!seq_q && !cache->manifest().frames.empty())
      seq_q = cache->manifest().frames.front().quantization;
  }

  carriers.check_range_start(cache.get());  // a job-array range without its predecessor's state
  if (shard.on()) mpi_barrier();  // MPI: every rank has seen the cache as it was at the start
  // MPI ranks exchange particles (io/mpi/exchange.h) unless the options span the frame.
  const bool exchange = shard.on() && mpi_world() && o.shard.empty() && exchange_supported(s);
  // --temporal (by id alone) and spray hysteresis under the exchange: each rank keeps the
  // state of the ids it owns.
  if (exchange && (carriers.temporal() || carriers.spray_history()))
    carriers.set_distributed(shard, state_round_bytes(s, size_t(shard.count)));
  for (const auto& [index, path] : s.frames) {
    if (cache) {
      const FrameRecord* done_frame = cache->manifest().find_frame(index);
      if (done_frame && done_frame->complete) {
        ++sum.frames_resumed;
        field.skip_frame();  // a frame not computed in this run leaves no state to carry
        continue;
      }
    }
    bool fragment = shard.on() && o.resume && fragment_done(o.outdir, header, index, shard);
    if (exchange) {  // the ranks skip a frame together or compute it together
      uint64_t missing = shard.on() && o.resume ? !fragment : 1;
      mpi_sum(&missing, 1);
      fragment = missing == 0;
    }
    if (fragment) {
      if (!cache) cache = std::make_unique<ChunkCacheWriter>(o.outdir, false, header, true, true);
      // It may have died before composing (the merged levels: what the bricks leave).
      finish_shard_frame(*cache, index, shard, s.usable_memory - s.spill.cache_budget);
      carriers.frame_on_disk(index);  // its state was written before the fragment
      ++sum.frames_resumed;
      field.skip_frame();
      continue;
    }
    // Stage: the carriers' state this frame starts from (kept, loaded, fresh, reset on a gap).
    carriers.begin_frame(index, cache.get(), progress);
    // Stage: read + bin (validate, clip, filter by id with --temporal, spill). A bad frame of
    // a sequence is skipped.
    FrameInput in;
    std::optional<DistributedFrame> dist;
    try {
      if (exchange) {
        dist.emplace(read_and_exchange(path, o, s, stages, shard, carriers.temporal()));
        in = std::move(dist->input);
      } else {
        in = read_and_bin(path, o, s, plan, carriers.temporal());
      }
      carriers.frame_read(index, in.temporal);
    } catch (const Interrupted&) {
      throw;  // a signal stops the job; it is not a bad frame to skip
    } catch (const Error& e) {
      carriers.frame_failed();
      // Exchanging ranks agree on a bad frame (read_and_exchange): an input error is every
      // rank's, and they skip it together; anything else stops them all.
      if (!s.pattern || o.strict || (exchange && e.stage() != Stage::input)) throw;
      progress.clear();
      if (!o.quiet)
        std::fprintf(stderr, "surfstream: skipping frame %lld: %s\n", (long long)index, e.what());
      ++sum.frames_skipped;
      continue;
    }
    SpillBins& bins = *in.bins;

    // Stage: memory plan (the carriers' state, bricks in flight, resident bins, quantities),
    // then the method's cross-frame state (begin_frame: e.g. apkg07's distance carry, off out
    // of core).
    const auto t_plan = JobClock::now();
    const uint64_t carried_bytes = carriers.check_memory(index);
    const FrameMemoryPlan mem = plan_frame_memory(s, plan, field, in, carried_bytes);
    const double plan_s = seconds_since(t_plan);
    bool out_of_core = mem.out_of_core;
    if (dist) {  // the ranks agree (a method's cross-frame state is on everywhere or nowhere),
      uint64_t any = out_of_core ? 1 : 0;  // and apkg07's carry goes to the ranks holding its ids
      mpi_sum(&any, 1);
      out_of_core = any > 0;
      HeldIds held(bins);  // built only if the carry asks, freed here (not in the memory plan)
      dist->stats.carry_bytes =
          exchange_carry(field, held, in.ids, out_of_core, dist->stats.round_bytes, shard);
    }
    const FrameState state = field.begin_frame({in.ids, out_of_core});
    if (!state.note.empty() && !o.quiet) {
      progress.clear();
      std::fprintf(stderr, "surfstream: frame %lld: %s\n", (long long)index, state.note.c_str());
    }

    // Stage: quantization grid (the sequence's, unless this frame leaves it).
    if (!seq_q) seq_q = frame_quantization(in, plan);
    const Quantization q = frame_fits(in, plan, *seq_q) ? *seq_q : frame_quantization(in, plan);
    // The cache directory is created only once the first frame has been read successfully.
    if (!cache)
      cache = std::make_unique<ChunkCacheWriter>(o.outdir, o.overwrite, header,
                                                 o.resume || shard.on(), shard.on());
    // Resuming a frame: bricks with an intact journal line are not redone. (With --field-vdb
    // every brick is recomputed: the grid needs each brick's field; the chunks come out
    // byte-identical.)
    FrameJournal journal(o.outdir, index, shard.on() ? shard.tag() : std::string());
    std::map<uint64_t, JournalEntry> done_before =
        o.resume && !s.field_vdb ? journal.load_valid() : std::map<uint64_t, JournalEntry>{};
    // A frame half done by an earlier run used that run's carried state, which this run does
    // not have: finishing it would mix two initialisations across its seams.
    if (state.carried && !done_before.empty() && index != s.frames.front().first)
      throw Error(Stage::settings,
                  "cannot resume frame " + std::to_string(index) + " " + state.no_mid_frame_resume);
    // The next frame carries state recorded by every brick of this one: recompute them all.
    if (state.carried && index != s.frames.back().first) done_before.clear();

    FrameRecord rec;
    rec.index = index;
    rec.source = path;
    for (const auto& [fi, t] : s.frame_times)
      if (fi == index) rec.time = t;
    rec.particles = in.particles;
    rec.dropped_outside_clip = in.dropped_clip;
    rec.dropped_invalid = in.dropped_invalid;
    rec.quantization = q;
    rec.attributes = attribute_quantizations(s.attributes, in);

    // Stage: spray (--spray): classify, write the point chunks, and with `remove` the bricks
    // gather without the spray particles.
    std::optional<SprayFrame> spray;
    if (s.spray.on) {
      SprayHistory* history = carriers.spray_history();
      if (dist) {  // exchanging: this rank's bins' point chunks; the history by id
        SprayHistory local;
        const bool by_id = history && in.ids;
        if (by_id) {
          HeldIds held(bins);
          dist->stats.state_bytes +=
              fetch_spray_history(*history, held, dist->stats.round_bytes, shard, local);
        }
        spray = run_spray_stage(s, bins, q, *cache, index, by_id ? &local : history, in.ids,
                                &dist->owned_bins);
        if (by_id)
          dist->stats.state_bytes +=
              route_spray_history(local, dist->stats.round_bytes, shard, *history);
      } else {
        spray = run_spray_stage(s, bins, q, *cache, index, history, in.ids);
      }
      rec.points = spray->points;
    }

    // Stage: bricks (gather → field → node stages → marching cubes → attributes), the mesh
    // pass when asked for, then encode → write chunk → journal, streamed brick by brick.
    FrameBricks frame{o,     s,           stages, in,      mem,   q,       rec.attributes,
                            index, done_before, *cache, journal, crash, progress,
                            spray && spray->filtered ? spray->filtered.get() : nullptr};
    const std::vector<bool> owned = dist ? dist->owned : shard_bricks(bins, shard);
    if (shard.on()) frame.owned = &owned;
    if (dist) {  // this rank's bricks, their rings, and the per-particle pass's bins only
      frame.needed = &dist->needed;
      frame.pass_bins = &dist->pass_bins;
      frame.reduce_node_reach = reduce_node_reach;
    }
    FrameBricksResult bricks = run_frame_bricks(frame);

    // Stage: complete the frame (manifest rewritten atomically).
    const auto t_done = JobClock::now();
    field.end_frame(bricks.resumed_bricks > 0);
    const size_t nchunks = bricks.chunks.size();
    const uint64_t frame_bytes = bricks.chunks.bytes();
    // The particles are not needed any more: free them (and the decoded-bin cache) before the
    // manifest's records and JSON are built.
    bins.release_particles();
    trim_heap();
    rec.chunks = bricks.chunks.take();  // the manifest keeps every frame's records
    nlohmann::json region_stats;
    // --lod-region: merged levels from the written chunks (sharded: by the composer, which
    // has every shard's chunks; compose_shard_frame).
    if (s.lod > 0 && s.lod_region > 1 && !shard.on()) {
      const auto t_regions = JobClock::now();
      rec.regions = write_lod_regions(*cache, index, rec.chunks, q, rec.attributes,
                                      {.levels = s.lod, .bricks = s.lod_region,
                                       .dx = plan.lattice.dx, .budget = mem.room});
      trim_heap();
      region_stats = {{"regions", rec.regions.size()}, {"bricks", s.lod_region},
                      {"seconds", seconds_since(t_regions)}};
    }
    const std::vector<bool>& empty = bricks.brick_empty;
    rec.empty_bricks.reserve(size_t(std::count(empty.begin(), empty.end(), true)));
    for (size_t i = 0; i < empty.size(); ++i)
      if (empty[i]) rec.empty_bricks.push_back(bins.bricks()[i]);
    carriers.save(index, crash);  // before the manifest marks the frame complete
    bool composed = true;
    if (shard.on())
      composed = complete_shard_frame(*cache, rec, shard, mem.room);  // the fragment; the last composes
    else
      cache->complete_frame(std::move(rec));
    carriers.frame_completed(index, shard.on(), composed);
    journal.remove();
    progress.clear();
    if (!o.merged.empty())
      export_mesh(o.outdir, index,
                  is_frame_pattern(o.merged) ? expand_frame_pattern(o.merged, index) : o.merged);

    // Stage: the frame's stats.
    ++sum.frames_done;
    const SpillStats spill_stats = bins.stats();
    const uint64_t budget_high = budget_high_water(mem, bins, bricks.pipeline, bricks.smoothed);
    const uint64_t resident_bin_bytes = bins.resident_bytes();
    bins.cleanup();
    sum.particles += in.particles;
    sum.triangles += bricks.pipeline.triangles;
    sum.vertices += bricks.pipeline.vertices;
    sum.chunks += nchunks;
    sum.bytes += frame_bytes;
    nlohmann::json fs_json =
        frame_stats({frame, bricks, state, path, spill_stats, resident_bin_bytes, budget_high,
                     nchunks, frame_bytes, plan_s, seconds_since(t_done)});
    carriers.add_frame_stats(fs_json, in.temporal);
    if (shard.on())
      fs_json["shard"] = {{"index", shard.index},
                          {"count", shard.count},
                          {"bricks", std::count(owned.begin(), owned.end(), true)},
                          {"of_bricks", owned.size()}};
    if (dist) fs_json["exchange"] = dist->stats.json();
    if (!region_stats.is_null()) fs_json["lod_regions"] = std::move(region_stats);
    if (spray) {
      fs_json["spray"] = spray->stats();
      spray->add_totals(sum);
    }
    frame_stats_list.push_back(std::move(fs_json));
  }
  if (sum.frames_done == 0 && sum.frames_resumed == 0)
    throw Error(Stage::input, "no frame could be read from '" + o.input + "'");

  // The work directory is this run's own (OUTDIR.surfstream-work, or a per-process folder
  // under --work-dir): every spill file is gone by now, and the directory goes too.
  // remove() never deletes a non-empty directory.
  if (!o.keep_work) {
    std::error_code ec;
    fs::remove(s.spill.work_dir, ec);
  }
  sum.stats = run_stats(o, s, sum, std::move(frame_stats_list), seconds_since(t_start));
  if (s.spray.on) sum.stats["spray"] = spray_run_stats(o, s, sum);
  carriers.add_run_stats(sum.stats);
  return sum;
}

}  // namespace surfstream
