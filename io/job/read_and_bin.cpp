// The read-and-bin stage and the frame's quantization grids. See read_and_bin.h.
#include "io/job/read_and_bin.h"

#include <algorithm>
#include <cmath>
#include <mutex>
#include <tbb/parallel_pipeline.h>

#include "engine/error.h"
#include "engine/mesh/vertex_attributes.h"
#include "engine/scenes.h"
#include "io/input.h"
#include "io/job/free_space.h"
#include "io/job/memory_plan.h"
#include "io/job/signals.h"
#include "io/job/timing.h"

namespace surfstream {
namespace {

using Clock = JobClock;

/// The built-in scenes behind the ParticleReader interface.
class SceneReader final : public ParticleReader {
 public:
  explicit SceneReader(const SceneSpec& s) : gen_(s) {
    info_.format = "scene";
    info_.attributes.id = s.ids;
    info_.declared_count = int64_t(s.count);  // approximate: the shape is scaled to it
  }
  const ParticleFileInfo& info() const override { return info_; }
  size_t read(ParticleBlock& b, size_t max) override { return gen_.next(b, max); }

 private:
  SceneGenerator gen_;
  ParticleFileInfo info_;
};

/// A process's share of an input that only rank 0 reads: the header's info, no particles.
class NoParticles final : public ParticleReader {
 public:
  explicit NoParticles(const ParticleFileInfo& info) : info_(info) {}
  const ParticleFileInfo& info() const override { return info_; }
  size_t read(ParticleBlock& b, size_t) override {
    b.clear();
    return 0;
  }

 private:
  ParticleFileInfo info_;
};

std::unique_ptr<ParticleReader> open_input(const std::string& path, const std::string& format,
                                           double particle_radius, const ParticleInputOptions& opt) {
  if (is_scene(path)) {
    SceneSpec s = parse_scene(path);
    s.radius = particle_radius;
    return std::make_unique<SceneReader>(s);
  }
  return open_particle_file(path, format, opt);
}

}  // namespace

FrameInput read_and_bin(const std::string& path, const ReconstructOptions& o,
                        const JobSettings& s, const BrickPlan& plan, TemporalFilter* temporal,
                        const ReadShare* share) {
  const SpillSettings& spill = s.spill;
  const int nthreads = s.threads;
  FrameInput f;
  f.source = path;
  const Lattice& lat = plan.lattice;
  auto reader = open_input(path, o.input_format, s.particle_radius, {o.npz_key, o.h5_path});
  // This process's share of the input (MPI ranks): a byte range where the reader can seek,
  // else all of it on rank 0 and nothing elsewhere.
  auto select_share = [&](std::unique_ptr<ParticleReader> r) {
    if (share && share->ranks > 1) {
      const int64_t n = r->info().declared_count;
      const uint64_t first = n > 0 ? uint64_t(n) * share->rank / share->ranks : 0;
      const uint64_t last = n > 0 ? uint64_t(n) * (share->rank + 1) / share->ranks : 0;
      const bool ranged = n > 0 && r->select_range(first, last - first);
      f.read_mode = ranged ? "ranges" : "rank 0";
      if (!ranged && share->rank != 0) r = std::make_unique<NoParticles>(r->info());
    }
    return r;
  };
  reader = select_share(std::move(reader));
  // --temporal's neighbours mode reads the frame twice: the first pass only collects every
  // particle's (id, position, velocity) for the filter's solve (temporal_filter.h), the second
  // bins the filtered positions.
  const bool ids_only = share && share->ids_only;
  const bool two_pass = temporal && temporal->neighbours() && !ids_only;
  bool collecting = two_pass || ids_only;
  const bool with_id = reader->info().attributes.id;
  f.ids = with_id;
  AttributeSet want = s.attributes;
  auto missing = [&](const char* name) {
    return Error(Stage::input, path + ": attribute '" + std::string(name) +
                                   "' requested by --attributes is not in the input (" +
                                   reader->info().format + ")");
  };
  if (temporal && !with_id)
    throw Error(Stage::input, path + ": --temporal needs particle ids (an id attribute; " +
                                  reader->info().format + " input has none)");
  if (temporal && s.temporal->require_input && !reader->info().attributes.velocity)
    throw Error(Stage::input, path + ": --temporal-velocity input needs a velocity attribute");
  // --temporal predicts with the input's velocities when it has them (and --fps is given).
  const bool temporal_vin =
      temporal && s.temporal->input_dt > 0 && reader->info().attributes.velocity;
  if (want.velocity && !reader->info().attributes.velocity) throw missing(kVelocityAttribute);
  if (want.density && !reader->info().attributes.density) throw missing(kDensityAttribute);
  // Spray points carry the input's velocity (the surface's vertices only with --attributes).
  if (s.spray.on && reader->info().attributes.velocity) want.velocity = true;
  f.carried = {with_id, want.velocity, want.density};
  // The filter holds the previous frame's state and builds the next while reading: refused
  // before reading when the header gives the count (after it otherwise, by FrameCarriers).
  if (temporal && reader->info().declared_count > 0)
    check_carried_state_while_reading(
        s, temporal->resident_bytes() +
               uint64_t(reader->info().declared_count) * TemporalFilter::bytes_per_particle,
        path,
        temporal->neighbours() ? uint64_t(reader->info().declared_count) *
                                     TemporalFilter::solve_scratch_bytes_per_particle
                               : 0);
  check_free_space(reader->info().declared_count, o.outdir, spill,
                   lattice_particle_bytes({with_id, want.velocity, want.density}),
                   temporal ? TemporalFilter::state_file_bytes_per_particle : 0);
  auto make_bins = [&] {
    f.bins = std::make_unique<SpillBins>(plan, spill,
                                         AttributeSet{with_id, want.velocity, want.density});
  };
  if (!two_pass && !ids_only) make_bins();
  for (int a = 0; a < 3; ++a) {
    f.lo[a] = INFINITY;
    f.hi[a] = -INFINITY;
  }
  f.attr_lo.fill(INFINITY);
  f.attr_hi.fill(-INFINITY);
  // Every lattice node a particle can touch must fit the documented edge-key range.
  const double pad = plan.halo.particle_reach / lat.dx + plan.brick_cells + plan.halo.node_halo + 2;
  const double cell_lo = double(kMinNodeIndex) + pad, cell_hi = double(kMaxNodeIndex) - pad;

  struct Block {
    ParticleBlock in;
    LatticeParticles keep;
    std::vector<uint64_t> keys;
    uint64_t dropped_clip = 0, dropped_invalid = 0;
    std::array<double, 3> lo{}, hi{};
    std::array<float, 4> attr_lo{}, attr_hi{};  // vx, vy, vz, density of the kept particles
    std::vector<TemporalRecord> carry;          // --temporal: the kept particles' next state
    std::vector<int64_t> ids;                   // ids_only: the kept particles' ids
    TemporalFrameStats tstats;
    bool outside_lattice = false, missing_velocity = false, missing_density = false;
  };
  const size_t tokens = size_t(2 * std::max(nthreads, 1) + 1);
  std::vector<std::unique_ptr<Block>> owned;  // every block, freed on return or throw
  std::vector<Block*> free_blocks;
  std::mutex pool_mutex;
  auto take = [&]() -> Block* {
    std::lock_guard<std::mutex> lock(pool_mutex);
    if (free_blocks.empty()) return owned.emplace_back(std::make_unique<Block>()).get();
    Block* b = free_blocks.back();
    free_blocks.pop_back();
    return b;
  };
  auto give = [&](Block* b) {
    std::lock_guard<std::mutex> lock(pool_mutex);
    free_blocks.push_back(b);
  };
  bool done_reading = false;
  auto t_pass = Clock::now();
  auto run_pass = [&] {
    done_reading = false;
    tbb::parallel_pipeline(
          tokens,
          tbb::make_filter<void, Block*>(
              tbb::filter_mode::serial_in_order,
              [&](tbb::flow_control& fc) -> Block* {
                if (done_reading || stop_requested()) {
                  fc.stop();
                  return nullptr;
                }
                Block* b = take();
                auto t0 = Clock::now();
                const size_t n = reader->read(b->in, o.block_particles);
                f.read_s += seconds_since(t0);
                if (!collecting) f.read_particles += n;
                if (n == 0) {
                  give(b);
                  done_reading = true;
                  fc.stop();
                  return nullptr;
                }
                return b;
              }) &
              tbb::make_filter<Block*, Block*>(
                  tbb::filter_mode::parallel,
                  [&](Block* blk) -> Block* {
                    const ParticleBlock& b = blk->in;
                    LatticeParticles& keep = blk->keep;
                    keep.clear();
                    blk->dropped_clip = blk->dropped_invalid = 0;
                    blk->outside_lattice = false;
                    for (int a = 0; a < 3; ++a) {
                      blk->lo[a] = INFINITY;
                      blk->hi[a] = -INFINITY;
                    }
                    blk->attr_lo.fill(INFINITY);
                    blk->attr_hi.fill(-INFINITY);
                    const size_t n = b.size();
                    blk->missing_velocity = want.velocity && (b.vx.size() != n ||
                                                              b.vy.size() != n || b.vz.size() != n);
                    blk->missing_density = want.density && b.density.size() != n;
                    if (blk->missing_velocity || blk->missing_density) return blk;
                    const bool ids = with_id && !b.id.empty();
                    keep.x.reserve(n);
                    keep.y.reserve(n);
                    keep.z.reserve(n);
                    if (with_id) keep.id.reserve(n);
                    blk->carry.clear();
                    blk->ids.clear();
                    blk->tstats = {};
                    const bool vin = temporal_vin && b.vx.size() == n && b.vy.size() == n &&
                                     b.vz.size() == n;
                    for (size_t i = 0; i < n; ++i) {
                      double w[3] = {b.x[i], b.y[i], b.z[i]};
                      if (!std::isfinite(w[0]) || !std::isfinite(w[1]) || !std::isfinite(w[2]) ||
                          (want.velocity && !(std::isfinite(b.vx[i]) && std::isfinite(b.vy[i]) &&
                                              std::isfinite(b.vz[i]))) ||
                          (want.density && !std::isfinite(b.density[i]))) {
                        ++blk->dropped_invalid;
                        continue;
                      }
                      if (o.clip_box) {
                        const Box3& c = *o.clip_box;
                        bool in = true;
                        for (int a = 0; a < 3; ++a) in = in && w[a] >= c.lo[a] && w[a] <= c.hi[a];
                        if (!in) {
                          ++blk->dropped_clip;
                          continue;
                        }
                      }
                      if (ids_only) {  // the ids alone
                        blk->ids.push_back(ids ? b.id[i] : 0);
                        continue;
                      }
                      if (collecting) {  // first pass: the filter's input only
                        TemporalRecord& rec = blk->carry.emplace_back();
                        rec.id = ids ? b.id[i] : 0;
                        for (int a = 0; a < 3; ++a) rec.xr[a] = w[a];
                        if (vin) {
                          const float v[3] = {b.vx[i], b.vy[i], b.vz[i]};
                          for (int a = 0; a < 3; ++a) rec.v[a] = float(v[a] * s.temporal->input_dt);
                        }
                        continue;
                      }
                      if (two_pass) {
                        temporal->filtered_position(ids ? b.id[i] : 0, w);
                      } else if (temporal) {  // filtered by id before binning (temporal_filter.h)
                        const float v[3] = {vin ? b.vx[i] : 0.f, vin ? b.vy[i] : 0.f,
                                            vin ? b.vz[i] : 0.f};
                        TemporalRecord& rec = blk->carry.emplace_back();
                        const TemporalFilter::Result tr =
                            temporal->filter(ids ? b.id[i] : 0, w, vin ? v : nullptr, rec);
                        TemporalFrameStats& ts = blk->tstats;
                        ++(tr.carried ? ts.carried : ts.fresh);
                        ts.clamped += tr.clamped;
                        ts.sum_correction += tr.correction;
                      }
                      bool inside = true;
                      for (int a = 0; a < 3; ++a) {
                        const double cell = (w[a] - lat.anchor[a]) / lat.dx;
                        inside = inside && cell > cell_lo && cell < cell_hi;
                        blk->lo[a] = std::min(blk->lo[a], w[a]);
                        blk->hi[a] = std::max(blk->hi[a], w[a]);
                      }
                      if (!inside) {
                        blk->outside_lattice = true;
                        break;
                      }
                      keep.x.push_back(lat.to_rel(0, w[0]));
                      keep.y.push_back(lat.to_rel(1, w[1]));
                      keep.z.push_back(lat.to_rel(2, w[2]));
                      if (with_id) keep.id.push_back(ids ? b.id[i] : 0);
                      if (want.velocity) {
                        const float v[3] = {b.vx[i], b.vy[i], b.vz[i]};
                        for (int c = 0; c < 3; ++c) {
                          blk->attr_lo[c] = std::min(blk->attr_lo[c], v[c]);
                          blk->attr_hi[c] = std::max(blk->attr_hi[c], v[c]);
                        }
                        keep.vx.push_back(v[0]);
                        keep.vy.push_back(v[1]);
                        keep.vz.push_back(v[2]);
                      }
                      if (want.density) {
                        blk->attr_lo[3] = std::min(blk->attr_lo[3], b.density[i]);
                        blk->attr_hi[3] = std::max(blk->attr_hi[3], b.density[i]);
                        keep.density.push_back(b.density[i]);
                      }
                    }
                    blk->keys.resize(keep.size());
                    if (!blk->outside_lattice)
                      home_brick_keys(plan, keep.x.data(), keep.y.data(), keep.z.data(),
                                      keep.size(), blk->keys.data());
                    return blk;
                  }) &
              tbb::make_filter<Block*, void>(
                  tbb::filter_mode::serial_in_order, [&](Block* blk) {
                    if (blk->outside_lattice)
                      throw Error(Stage::lattice,
                                  path + ": particles span more than the lattice's ±2^19 cells "
                                         "around the anchor; use --clip-box, a larger "
                                         "--cell-size or move --anchor");
                    if (blk->missing_velocity) throw missing(kVelocityAttribute);
                    if (blk->missing_density) throw missing(kDensityAttribute);
                    if (ids_only) {
                      share->ids_only->insert(share->ids_only->end(), blk->ids.begin(),
                                              blk->ids.end());
                      give(blk);
                      return;
                    }
                    if (collecting) {
                      temporal->append(blk->carry);
                      give(blk);
                      return;
                    }
                    const LatticeParticles& keep = blk->keep;
                    if (want.velocity || want.density)
                      f.bins->add(keep, blk->keys.data());
                    else
                      f.bins->add(keep.x.data(), keep.y.data(), keep.z.data(),
                                  with_id ? keep.id.data() : nullptr, keep.size(),
                                  blk->keys.data());
                    for (int c = 0; c < 4; ++c) {
                      f.attr_lo[c] = std::min(f.attr_lo[c], blk->attr_lo[c]);
                      f.attr_hi[c] = std::max(f.attr_hi[c], blk->attr_hi[c]);
                    }
                    f.particles += keep.size();
                    if (temporal && !two_pass) {
                      temporal->append(blk->carry);
                      TemporalFrameStats& ts = f.temporal;
                      ts.carried += blk->tstats.carried;
                      ts.fresh += blk->tstats.fresh;
                      ts.clamped += blk->tstats.clamped;
                      ts.sum_correction += blk->tstats.sum_correction;
                    }
                    f.dropped_clip += blk->dropped_clip;
                    f.dropped_invalid += blk->dropped_invalid;
                    for (int a = 0; a < 3; ++a) {
                      f.lo[a] = std::min(f.lo[a], blk->lo[a]);
                      f.hi[a] = std::max(f.hi[a], blk->hi[a]);
                    }
                    give(blk);
                  }));
  };
  if (two_pass) {
    run_pass();
    if (stop_requested()) interrupted("while reading " + path);
    auto t_solve = Clock::now();
    temporal->solve(f.temporal);
    f.temporal.solve_s = seconds_since(t_solve);
    collecting = false;
    reader = select_share(
        open_input(path, o.input_format, s.particle_radius, {o.npz_key, o.h5_path}));
    make_bins();
  }
  run_pass();
  if (stop_requested()) interrupted("while reading " + path);
  if (ids_only) return f;
  // Reading overlaps binning: "bin" is the rest of the pass's wall time, so read + bin is it.
  f.bin_s = std::max(0.0, seconds_since(t_pass) - f.read_s);
  if (f.dropped_invalid > 0 && !o.drop_invalid)
    throw Error(Stage::input, path + ": " + std::to_string(f.dropped_invalid) +
                                  " particles have NaN/Inf coordinates" +
                                  (want.velocity || want.density ? " or attributes" : "") +
                                  " (use --drop-invalid to skip them)");
  if (f.particles == 0 && !share)
    throw Error(Stage::input, path + ": no particles" +
                                  (f.dropped_clip ? " inside --clip-box" : std::string()));
  return f;
}

/// The frame's quantization of each carried attribute (canonical order: velocity, density):
/// the binning pass saw every particle, and interpolated values stay inside their range.
std::vector<AttributeQuantization> attribute_quantizations(AttributeSet a, const FrameInput& f) {
  std::vector<AttributeQuantization> out;
  if (a.velocity)
    out.push_back(make_attribute_quantization(kVelocityAttribute, 3,
                                              {f.attr_lo[0], f.attr_lo[1], f.attr_lo[2]},
                                              {f.attr_hi[0], f.attr_hi[1], f.attr_hi[2]}));
  if (a.density)
    out.push_back(make_attribute_quantization(kDensityAttribute, 1, {f.attr_lo[3], 0.f, 0.f},
                                              {f.attr_hi[3], 0.f, 0.f}));
  return out;
}

/// Quantization box of a frame: its particle box grown by R + 2Δx (vertices lie within
/// r + Δx of a particle) plus a sequence margin of 25% of the largest extent.
Quantization frame_quantization(const FrameInput& f, const BrickPlan& plan) {
  // (f.lo, f.hi) is the world bbox of the kept particles.
  std::array<double, 3> lo, hi;
  double ext = 0;
  for (int a = 0; a < 3; ++a) ext = std::max(ext, f.hi[a] - f.lo[a]);
  double margin = plan.halo.particle_reach + 2 * plan.lattice.dx + 0.25 * ext;
  for (int a = 0; a < 3; ++a) {
    lo[a] = f.lo[a] - margin;
    hi[a] = f.hi[a] + margin;
  }
  return make_quantization(plan.lattice, lo, hi);
}

bool frame_fits(const FrameInput& f, const BrickPlan& plan, const Quantization& q) {
  std::array<double, 3> lo, hi;
  double m = plan.halo.particle_reach + 2 * plan.lattice.dx;
  for (int a = 0; a < 3; ++a) {
    lo[a] = f.lo[a] - m;
    hi[a] = f.hi[a] + m;
  }
  return contains(q, lo, hi);
}

}  // namespace surfstream
