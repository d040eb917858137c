// The reconstruct job. See reconstruct.h.
#include "io/reconstruct.h"

#include <chrono>
#include <cmath>
#include <sys/resource.h>
#include <tbb/global_control.h>
#include <tbb/info.h>

#include "engine/error.h"
#include "engine/fields/field_factory.h"
#include "engine/particle_bins.h"
#include "engine/pipeline.h"
#include "engine/quantization.h"
#include "engine/scenes.h"
#include "formats/draco_chunk.h"
#include "io/chunk_cache.h"
#include "io/input.h"
#include "io/progress.h"

namespace surfstream {
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

/// The built-in scenes behind the ParticleReader interface.
class SceneReader final : public ParticleReader {
 public:
  explicit SceneReader(const SceneSpec& s) : gen_(s) { info_.format = "scene"; }
  const ParticleFileInfo& info() const override { return info_; }
  size_t read(ParticleBlock& b, size_t max) override { return gen_.next(b, max); }

 private:
  SceneGenerator gen_;
  ParticleFileInfo info_;
};

std::unique_ptr<ParticleReader> open_input(const std::string& path, const ReconstructOptions& o) {
  if (is_scene(path)) {
    SceneSpec s = parse_scene(path);
    s.radius = o.particle_radius;
    return std::make_unique<SceneReader>(s);
  }
  return open_particle_file(path, o.input_format);
}

struct FrameInput {
  std::string source;
  LatticeParticles particles;
  uint64_t dropped_clip = 0, dropped_invalid = 0;
  std::array<double, 3> lo{}, hi{};  // world bbox of kept particles
  double read_s = 0;
};

FrameInput read_frame(const std::string& path, const ReconstructOptions& o, const Lattice& lat) {
  auto t0 = Clock::now();
  FrameInput f;
  f.source = path;
  auto reader = open_input(path, o);
  ParticleBlock b;
  bool with_id = reader->info().attributes.id;
  for (int a = 0; a < 3; ++a) {
    f.lo[a] = INFINITY;
    f.hi[a] = -INFINITY;
  }
  LatticeParticles& p = f.particles;
  while (reader->read(b, o.block_particles) > 0) {
    with_id = with_id && !b.id.empty();
    for (size_t i = 0; i < b.size(); ++i) {
      const double w[3] = {b.x[i], b.y[i], b.z[i]};
      if (!std::isfinite(w[0]) || !std::isfinite(w[1]) || !std::isfinite(w[2])) {
        ++f.dropped_invalid;
        continue;
      }
      if (o.clip_box) {
        const Box3& c = *o.clip_box;
        bool in = true;
        for (int a = 0; a < 3; ++a) in = in && w[a] >= c.lo[a] && w[a] <= c.hi[a];
        if (!in) {
          ++f.dropped_clip;
          continue;
        }
      }
      for (int a = 0; a < 3; ++a) {
        f.lo[a] = std::min(f.lo[a], w[a]);
        f.hi[a] = std::max(f.hi[a], w[a]);
      }
      p.x.push_back(lat.to_rel(0, w[0]));
      p.y.push_back(lat.to_rel(1, w[1]));
      p.z.push_back(lat.to_rel(2, w[2]));
      if (with_id) p.id.push_back(b.id[i]);
    }
  }
  if (!with_id) p.id.clear();
  if (f.dropped_invalid > 0 && !o.drop_invalid)
    throw Error(Stage::input, path + ": " + std::to_string(f.dropped_invalid) +
                                  " particles have NaN/Inf coordinates (use --drop-invalid "
                                  "to skip them)");
  if (p.size() == 0)
    throw Error(Stage::input, path + ": no particles" +
                                  (f.dropped_clip ? " inside --clip-box" : std::string()));
  f.read_s = seconds_since(t0);
  return f;
}

/// Every lattice node the frame can touch must fit the documented edge-key range.
void check_lattice_range(const FrameInput& f, const BrickPlan& plan) {
  const Lattice& lat = plan.lattice;
  double pad = plan.halo.particle_reach + (plan.brick_cells + plan.halo.node_halo + 2) * lat.dx;
  for (int a = 0; a < 3; ++a) {
    double lo = (f.lo[a] - lat.anchor[a] - pad) / lat.dx;
    double hi = (f.hi[a] - lat.anchor[a] + pad) / lat.dx;
    if (!(lo > double(kMinNodeIndex)) || !(hi < double(kMaxNodeIndex)))
      throw Error(Stage::lattice,
                  f.source + ": particles span more than the lattice's ±2^19 cells around the "
                             "anchor; use --clip-box, a larger --cell-size or move --anchor");
  }
}

/// Quantization box of a frame: its particle box grown by R + 2Δx (vertices lie within
/// r + Δx of a particle) plus a sequence margin of 25% of the largest extent.
Quantization frame_quantization(const FrameInput& f, const BrickPlan& plan) {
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

void validate(const ReconstructOptions& o) {
  auto positive = [](double v) { return v > 0 && std::isfinite(v); };
  if (!positive(o.particle_radius))
    throw Error(Stage::settings, "--particle-radius must be a positive number");
  if (!positive(o.cell_size)) throw Error(Stage::settings, "--cell-size must be positive");
  if (!positive(o.kernel_radius)) throw Error(Stage::settings, "--kernel-radius must be positive");
  if (o.kernel_radius > 64) throw Error(Stage::settings, "--kernel-radius above 64 r is absurd");
  if (o.cell_size > o.kernel_radius)
    throw Error(Stage::settings, "--cell-size larger than --kernel-radius samples nothing");
  if (o.kernel_radius / o.cell_size > 256)
    throw Error(Stage::settings, "--kernel-radius / --cell-size above 256 cells is absurd");
  if (o.kernel_radius < 1.0 + std::sqrt(3.0) * o.cell_size)
    throw Error(Stage::settings,
                "--kernel-radius must be at least 1 + sqrt(3)·cell-size (in r) so every "
                "surface-crossing edge has two supported endpoints");
  if (o.brick_cells != 0 && (o.brick_cells < 4 || o.brick_cells > 1024))
    throw Error(Stage::settings, "--brick-cells must be between 4 and 1024");
  if (o.threads < 0 || o.threads > 4096) throw Error(Stage::settings, "--threads out of range");
  if (o.iso && !std::isfinite(*o.iso)) throw Error(Stage::settings, "--iso must be finite");
  for (const auto* b : {&o.clip_box, &o.domain})
    if (*b)
      for (int a = 0; a < 3; ++a)
        if (!((*b)->lo[a] < (*b)->hi[a]))
          throw Error(Stage::settings, "a box needs min < max on every axis");
  if (o.block_particles == 0) throw Error(Stage::settings, "block size must be positive");
}

nlohmann::json quant_json(const Quantization& q) {
  return {{"origin", {q.origin[0], q.origin[1], q.origin[2]}},
          {"range", q.range},
          {"bits", q.bits},
          {"step", q.step}};
}

}  // namespace

uint64_t peak_rss_bytes() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return uint64_t(u.ru_maxrss) * 1024;
}

nlohmann::json output_parameters(const ReconstructOptions& o) {
  nlohmann::json j = {{"method", o.method},
                      {"particle_radius", o.particle_radius},
                      {"kernel_radius_r", o.kernel_radius},
                      {"cell_size_r", o.cell_size},
                      {"iso", o.iso ? *o.iso : 0.0},
                      {"brick_cells", o.brick_cells ? o.brick_cells : kDefaultBrickCells},
                      {"anchor", o.anchor},
                      {"drop_invalid", o.drop_invalid},
                      {"min_edge_fraction", MeshingSettings{}.min_edge_fraction},
                      {"draco_speed", kDefaultDracoSpeed}};
  if (o.clip_box) j["clip_box"] = {o.clip_box->lo, o.clip_box->hi};
  if (o.domain) j["domain"] = {o.domain->lo, o.domain->hi};
  return j;
}

ReconstructSummary run_reconstruct(const ReconstructOptions& o) {
  validate(o);
  auto t_start = Clock::now();
  std::optional<tbb::global_control> threads;
  if (o.threads > 0) threads.emplace(tbb::global_control::max_allowed_parallelism, o.threads);
  const int nthreads = o.threads > 0 ? o.threads : tbb::info::default_concurrency();

  // Stage: settings → lattice, field and brick plan.
  const double r = o.particle_radius;
  BrickPlan plan;
  plan.lattice.anchor = o.anchor;
  plan.lattice.dx = o.cell_size * r;
  plan.brick_cells = o.brick_cells ? o.brick_cells : kDefaultBrickCells;
  std::unique_ptr<FieldMethod> field =
      make_field(FieldOptions{o.method, r, o.kernel_radius, o.iso});
  BrickStages stages;
  stages.field = field.get();
  plan.halo = derive_halo(stages);

  // Frames to process.
  const bool pattern = is_frame_pattern(o.input);
  if (pattern && !o.frames)
    throw Error(Stage::settings, "input '" + o.input + "' is a frame pattern: give --frames A:B");
  if (!o.merged.empty() && pattern && o.frames->count() > 1 && !is_frame_pattern(o.merged))
    throw Error(Stage::settings, "--merged needs a {} frame pattern for a sequence");
  std::vector<std::pair<int64_t, std::string>> frames;
  if (pattern) {
    for (int64_t f = o.frames->first; f <= o.frames->last; f += o.frames->step)
      frames.push_back({f, expand_frame_pattern(o.input, f)});
  } else {
    frames.push_back({o.frames ? o.frames->first : 0, o.input});
  }

  ManifestHeader header;
  header.units = o.units;
  header.up_axis = o.up_axis;
  header.fps = o.fps;
  header.lattice = plan.lattice;
  header.brick_cells = plan.brick_cells;
  header.method = o.method;
  header.parameters = output_parameters(o);

  ReconstructSummary sum;
  nlohmann::json frame_stats = nlohmann::json::array();
  std::unique_ptr<ChunkCacheWriter> cache;
  std::optional<Quantization> seq_q;
  if (o.domain) seq_q = make_quantization(plan.lattice, o.domain->lo, o.domain->hi);
  ProgressLine progress(o.quiet);

  for (auto& [index, path] : frames) {
    // Stage: read (validate, clip).
    FrameInput in;
    try {
      in = read_frame(path, o, plan.lattice);
      check_lattice_range(in, plan);
    } catch (const Error& e) {
      if (!pattern || o.strict) throw;
      progress.clear();
      if (!o.quiet) std::fprintf(stderr, "surfstream: skipping frame %lld: %s\n",
                                 (long long)index, e.what());
      ++sum.frames_skipped;
      continue;
    }
    // Stage: quantization grid (the sequence's, unless this frame leaves it).
    if (!seq_q) seq_q = frame_quantization(in, plan);
    const Quantization q = frame_fits(in, plan, *seq_q) ? *seq_q : frame_quantization(in, plan);
    // The cache directory is created only once the first frame has been read successfully.
    if (!cache) cache = std::make_unique<ChunkCacheWriter>(o.outdir, o.overwrite, header);

    // Stage: bin.
    auto t_bin = Clock::now();
    FrameRecord rec;
    rec.index = index;
    rec.source = path;
    rec.particles = in.particles.size();
    rec.dropped_outside_clip = in.dropped_clip;
    rec.dropped_invalid = in.dropped_invalid;
    rec.quantization = q;
    InCoreBins bins(plan, std::move(in.particles));
    const double bin_s = seconds_since(t_bin);

    // Stage: bricks → chunks.
    auto t_bricks = Clock::now();
    const size_t total = bins.bricks().size();
    size_t done = 0;
    uint64_t frame_bytes = 0;
    const std::string label = "frame " + std::to_string(index);
    // Encoding and writing run in parallel; records are collected in brick order.
    std::vector<std::optional<ChunkRecord>> written(total);
    PipelineHooks hooks;
    hooks.finish = [&](BrickResult& b) {
      if (b.mesh.empty()) return;
      b.payload = encode_draco_chunk(b.mesh, q);
      BBox box;
      for (int a = 0; a < 3; ++a) {
        box[0][a] = INFINITY;
        box[1][a] = -INFINITY;
      }
      for (size_t v = 0; v < b.mesh.vertex_count(); ++v)
        for (int a = 0; a < 3; ++a) {
          box[0][a] = std::min(box[0][a], double(b.mesh.positions[3 * v + a]));
          box[1][a] = std::max(box[1][a], double(b.mesh.positions[3 * v + a]));
        }
      written[b.index] = cache->write_chunk(index, b.brick, b.payload, b.mesh.vertex_count(),
                                            b.mesh.triangle_count(), box);
    };
    hooks.emit = [&](BrickResult& b) {
      ++done;
      if (b.mesh.empty()) {
        rec.empty_bricks.push_back(b.brick);
      } else {
        rec.chunks.push_back(std::move(*written[b.index]));
        frame_bytes += b.payload.size();
      }
      progress.update(label, done, total, uint64_t(double(rec.particles) * done / total));
    };
    PipelineStats ps = run_bricks(plan, stages, bins, size_t(2 * nthreads), hooks);
    const double bricks_s = seconds_since(t_bricks);

    // Stage: complete the frame (manifest rewritten atomically).
    auto t_done = Clock::now();
    const size_t nchunks = rec.chunks.size();
    cache->complete_frame(std::move(rec));
    progress.clear();
    if (!o.merged.empty()) {
      std::string out = is_frame_pattern(o.merged) ? expand_frame_pattern(o.merged, index)
                                                   : o.merged;
      export_mesh(o.outdir, index, out);
    }
    ++sum.frames_done;
    sum.particles += bins.particle_count();
    sum.triangles += ps.triangles;
    sum.vertices += ps.vertices;
    sum.chunks += nchunks;
    sum.bytes += frame_bytes;
    frame_stats.push_back({{"index", index},
                           {"source", path},
                           {"particles", bins.particle_count()},
                           {"dropped_outside_clip", in.dropped_clip},
                           {"dropped_invalid", in.dropped_invalid},
                           {"bricks", ps.bricks},
                           {"bricks_with_triangles", ps.bricks_with_triangles},
                           {"chunks", nchunks},
                           {"triangles", ps.triangles},
                           {"vertices", ps.vertices},
                           {"bytes", frame_bytes},
                           {"max_bricks_in_flight", ps.max_in_flight},
                           {"gathered_particles", ps.gathered_particles},
                           {"quantization", quant_json(q)},
                           {"seconds",
                            {{"read", in.read_s},
                             {"bin", bin_s},
                             {"bricks_wall", bricks_s},
                             {"gather_cpu", ps.gather_s},
                             {"field_cpu", ps.field_s},
                             {"mesh_cpu", ps.mesh_s},
                             {"encode_write_cpu", ps.finish_s},
                             {"write", ps.emit_s},
                             {"complete", seconds_since(t_done)}}}});
  }
  if (sum.frames_done == 0)
    throw Error(Stage::input, "no frame could be read from '" + o.input + "'");

  const double total_s = seconds_since(t_start);
  sum.stats = {{"surfstream_stats_version", 1},
               {"input", o.input},
               {"outdir", o.outdir.string()},
               {"threads", nthreads},
               {"brick_cells", plan.brick_cells},
               {"cell_size", plan.lattice.dx},
               {"frames_done", sum.frames_done},
               {"frames_skipped", sum.frames_skipped},
               {"particles", sum.particles},
               {"triangles", sum.triangles},
               {"vertices", sum.vertices},
               {"chunks", sum.chunks},
               {"bytes", sum.bytes},
               {"bytes_per_triangle", sum.triangles ? double(sum.bytes) / sum.triangles : 0.0},
               {"seconds_total", total_s},
               {"particles_per_second", total_s > 0 ? sum.particles / total_s : 0.0},
               {"peak_rss_bytes", peak_rss_bytes()},
               {"frames", frame_stats}};
  return sum;
}

}  // namespace surfstream
