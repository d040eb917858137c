// The reconstruct job. See reconstruct.h.
#include "io/reconstruct.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <map>
#include <memory>
#include <cmath>
#include <malloc.h>
#include <sys/resource.h>
#include <mutex>
#include <unordered_map>
#include <tbb/global_control.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/info.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include "engine/error.h"
#include "engine/fields/adams.h"
#include "engine/fields/field_factory.h"
#include "engine/smoothing/grid_smoothing.h"
#include "engine/smoothing/pde_reinit.h"
#include "engine/particle_bins.h"
#include "io/memory_budget.h"
#include "io/raw_mesh_spill.h"
#include "io/spill_bins.h"
#include "engine/pipeline.h"
#include "engine/mesh_smoothing_pass.h"
#include "engine/mesh/vertex_attributes.h"
#include "engine/quantization.h"
#include "engine/scenes.h"
#include "formats/draco_chunk.h"
#include "formats/vdb_field_writer.h"
#include "io/atomic_file.h"
#include "io/chunk_cache.h"
#include "io/input.h"
#include "io/journal.h"
#include "io/progress.h"

namespace surfstream {
namespace {
namespace fs = std::filesystem;

using Clock = std::chrono::steady_clock;

/// Share of the usable memory budget the binning buffers take (bytes of capacity): 1/16, i.e.
/// 61 MB under --memory-limit 1G, 750 MB under a 12 GB default.
constexpr uint64_t kBinBufferShare = 16;
/// The brick stage returns free heap pages to the system every this many bricks.
constexpr size_t kTrimEveryBricks = 64;
constexpr size_t kMmapThresholdBytes = size_t(1) << 20;
/// Draco's encoder takes about 4x the raw mesh: chunks over this many triangles are encoded
/// one at a time, so two of the largest never encode together (in a dam break 2.5 % of the
/// chunks, 7 % of the triangles; a full flat brick of 64 cells has ~8k).
constexpr size_t kLargeEncodeTriangles = 16384;

// SIGINT/SIGTERM: stop feeding bricks, let in-flight ones finish and be journaled, exit non-zero.
std::atomic<int> g_signal{0};
extern "C" void on_signal(int sig) { g_signal.store(sig); }

struct SignalGuard {
  struct sigaction old_int{}, old_term{};
  SignalGuard() {
    g_signal.store(0);
    struct sigaction sa{};
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, &old_int);
    sigaction(SIGTERM, &sa, &old_term);
  }
  ~SignalGuard() {
    sigaction(SIGINT, &old_int, nullptr);
    sigaction(SIGTERM, &old_term, nullptr);
  }
};

[[noreturn]] void interrupted(const std::string& where) {
  throw Error(Stage::output, std::string("interrupted by ") +
                                 (g_signal.load() == SIGINT ? "SIGINT" : "SIGTERM") + " " + where +
                                 "; rerun with --resume to continue");
}

/// Deterministic crash points for the crash-safety tests: SURFSTREAM_CRASH_AFTER=chunks:N
/// (or journal:N) kills the process with SIGKILL right after the N-th chunk (journal) write.
struct CrashPoint {
  std::string kind;
  long after = -1;
  std::atomic<long> count{0};
  CrashPoint() {
    if (const char* e = std::getenv("SURFSTREAM_CRASH_AFTER")) {
      std::string s(e);
      size_t c = s.find(':');
      if (c != std::string::npos) {
        kind = s.substr(0, c);
        after = std::atol(s.c_str() + c + 1);
      }
    }
  }
  void hit(const char* k) {
    if (after >= 0 && kind == k && ++count == after) ::raise(SIGKILL);
  }
};
double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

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

std::unique_ptr<ParticleReader> open_input(const std::string& path, const ReconstructOptions& o) {
  if (is_scene(path)) {
    SceneSpec s = parse_scene(path);
    s.radius = o.particle_radius;
    return std::make_unique<SceneReader>(s);
  }
  return open_particle_file(path, o.input_format);
}

/// The attributes a run carries (AttributeSet: velocity / density) from --attributes.
AttributeSet requested_attributes(const ReconstructOptions& o) {
  AttributeSet a;
  for (const std::string& n : o.attributes) {
    if (n == kVelocityAttribute) a.velocity = true;
    if (n == kDensityAttribute) a.density = true;
  }
  return a;
}

struct FrameInput {
  std::string source;
  std::unique_ptr<SpillBins> bins;
  uint64_t particles = 0, dropped_clip = 0, dropped_invalid = 0;
  std::array<double, 3> lo{}, hi{};  // world bbox of kept particles
  // Value range of the carried attributes over the kept particles: vx, vy, vz, density.
  std::array<float, 4> attr_lo{}, attr_hi{};
  double read_s = 0, bin_s = 0;
  bool ids = false;  // the input carries particle ids
};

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

/// Refuses up front when the disk clearly cannot hold the output: a low estimate of the
/// cache (4 bytes per particle; real scenes take 10–40) and, when the frame will spill, of
/// the spill files (6 bytes per particle, zstd of 20 raw; proportionally more with carried
/// attributes). ENOSPC later still fails cleanly.
void check_free_space(int64_t particles, const ReconstructOptions& o, const SpillSettings& spill,
                      size_t bytes_per_particle) {
  if (particles <= 0) return;
  auto free_at = [](fs::path p) -> uint64_t {
    std::error_code ec;
    while (!p.empty() && !fs::exists(p, ec)) p = p.parent_path();
    if (p.empty()) p = ".";
    struct statvfs sv {};
    if (statvfs(p.c_str(), &sv) != 0) return UINT64_MAX;
    return uint64_t(sv.f_bavail) * sv.f_frsize;
  };
  const uint64_t n = uint64_t(particles);
  const uint64_t cache_need = n * 4;
  const uint64_t raw = n * std::max<uint64_t>(20, bytes_per_particle);
  const uint64_t spill_need = raw > spill.buffer_budget ? raw * 6 / 20 : 0;
  const uint64_t out_free = free_at(fs::absolute(o.outdir));
  const uint64_t work_free = free_at(fs::absolute(spill.work_dir));
  if (out_free < cache_need + (out_free == work_free ? spill_need : 0))
    throw Error(Stage::output, o.outdir.string() + ": not enough free disk space (about " +
                                   format_size(cache_need + spill_need) + " needed, " +
                                   format_size(out_free) + " free)");
  if (work_free < spill_need)
    throw Error(Stage::output, spill.work_dir.string() + ": not enough free disk space for spill "
                                   "files (about " + format_size(spill_need) + " needed, " +
                                   format_size(work_free) + " free; use --work-dir)");
}

/// Stage "read + bin": one streaming pass over the input, routing each valid particle to its
/// home bin (spilled when the buffers exceed their budget) and recording the bounding box.
/// Three pipeline stages: read a block (serial), validate + convert + home-brick keys
/// (parallel), route into the bins (serial, in input order — so bins and spill files are the
/// same for any thread count). At most 2·threads + 1 blocks are alive (each ~2 MB at 64K).
FrameInput read_and_bin(const std::string& path, const ReconstructOptions& o,
                        const BrickPlan& plan, const SpillSettings& spill, int nthreads) {
  FrameInput f;
  f.source = path;
  const Lattice& lat = plan.lattice;
  auto reader = open_input(path, o);
  const bool with_id = reader->info().attributes.id;
  f.ids = with_id;
  const AttributeSet want = requested_attributes(o);
  auto missing = [&](const char* name) {
    return Error(Stage::input, path + ": attribute '" + std::string(name) +
                                   "' requested by --attributes is not in the input (" +
                                   reader->info().format + ")");
  };
  if (want.velocity && !reader->info().attributes.velocity) throw missing(kVelocityAttribute);
  if (want.density && !reader->info().attributes.density) throw missing(kDensityAttribute);
  check_free_space(reader->info().declared_count, o, spill,
                   lattice_particle_bytes({with_id, want.velocity, want.density}));
  f.bins = std::make_unique<SpillBins>(plan, spill,
                                       AttributeSet{with_id, want.velocity, want.density});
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
  tbb::parallel_pipeline(
        tokens,
        tbb::make_filter<void, Block*>(
            tbb::filter_mode::serial_in_order,
            [&](tbb::flow_control& fc) -> Block* {
              if (done_reading || g_signal.load()) {
                fc.stop();
                return nullptr;
              }
              Block* b = take();
              auto t0 = Clock::now();
              const size_t n = reader->read(b->in, o.block_particles);
              f.read_s += seconds_since(t0);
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
                  for (size_t i = 0; i < n; ++i) {
                    const double w[3] = {b.x[i], b.y[i], b.z[i]};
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
                  f.dropped_clip += blk->dropped_clip;
                  f.dropped_invalid += blk->dropped_invalid;
                  for (int a = 0; a < 3; ++a) {
                    f.lo[a] = std::min(f.lo[a], blk->lo[a]);
                    f.hi[a] = std::max(f.hi[a], blk->hi[a]);
                  }
                  give(blk);
                }));
  if (g_signal.load()) interrupted("while reading " + path);
  // Reading overlaps binning: "bin" is the rest of the pass's wall time, so read + bin is it.
  f.bin_s = std::max(0.0, seconds_since(t_pass) - f.read_s);
  if (f.dropped_invalid > 0 && !o.drop_invalid)
    throw Error(Stage::input, path + ": " + std::to_string(f.dropped_invalid) +
                                  " particles have NaN/Inf coordinates" +
                                  (want.velocity || want.density ? " or attributes" : "") +
                                  " (use --drop-invalid to skip them)");
  if (f.particles == 0)
    throw Error(Stage::input, path + ": no particles" +
                                  (f.dropped_clip ? " inside --clip-box" : std::string()));
  return f;
}

/// The memory plan of the brick stage: what one brick in flight can need at most.
struct BrickMemory {
  uint64_t per_brick = 0, node_bytes = 0, particle_bytes = 0, mesh_bytes = 0;
};

BrickMemory brick_memory(const BrickPlan& plan, const FieldMethod& field, size_t max_gather,
                         const FrameInput& f, AttributeSet attrs) {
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
  m.node_bytes = field.workspace_bytes(box) + uint64_t(box.count()) * (4 + 8);
  // Gathered particles plus the sort keys and permutation of the global order.
  // Per-particle quantities travel with the gathered particles (twice: gather + sort).
  const ParticleQuantity* pq = field.particle_quantity();
  const uint64_t quantity_bytes = pq ? 8ull * pq->channels() : 0;
  m.particle_bytes = uint64_t(max_gather) * (20 + 32 + 4 + field.bytes_per_gathered_particle() +
                                            quantity_bytes +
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
  const uint64_t face = uint64_t(std::max({cells[0] * cells[1], cells[1] * cells[2],
                                            cells[0] * cells[2]}));
  const uint64_t tris = 24ull * face;
  m.mesh_bytes = tris * (40 + 4 * attr_floats) * 5;
  m.per_brick = m.node_bytes + m.particle_bytes + m.mesh_bytes;
  return m;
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
  if (o.grid_smoothing < 0 || o.grid_smoothing > 64)
    throw Error(Stage::settings, "--grid-smoothing must be between 0 and 64 passes");
  if (o.pde_smoothing < 0 || o.pde_smoothing > 256)
    throw Error(Stage::settings, "--pde-smoothing must be between 0 and 256 iterations");
  auto one_of = [](const std::string& v, std::initializer_list<const char*> ok, const char* what) {
    for (const char* k : ok)
      if (v == k) return;
    std::string list;
    for (const char* k : ok) list += (list.empty() ? "" : ", ") + std::string(k);
    throw Error(Stage::settings, std::string(what) + " '" + v + "' is not one of: " + list);
  };
  one_of(o.grid_smoothing_mode, {"box", "gaussian", "min"}, "--grid-smoothing-mode");
  one_of(o.pde_sign, {"classic", "peng"}, "--pde-sign");
  one_of(o.normals, {"none", "field", "area", "grid", "sph"}, "--normals");
  if (o.normal_smoothing < 0 || o.normal_smoothing > 1000)
    throw Error(Stage::settings, "--normal-smoothing must be between 0 and 1000 iterations");
  if (o.normal_smoothing > 0 && o.normals == "none")
    throw Error(Stage::settings, "--normal-smoothing needs --normals (field, area, grid or sph)");
  if (o.mesh_smoothing < 0 || o.mesh_smoothing > 1000)
    throw Error(Stage::settings, "--mesh-smoothing must be between 0 and 1000 iterations");
  one_of(o.mesh_smoothing_method, {"laplacian", "taubin", "weighted"}, "--mesh-smoothing-method");
  if (o.constrained_smoothing < 0 || o.constrained_smoothing > 1000)
    throw Error(Stage::settings, "--constrained-smoothing must be between 0 and 1000 iterations");
  if (o.constrained_smoothing > 0 && o.mesh_smoothing > 0)
    throw Error(Stage::settings, "give either --mesh-smoothing or --constrained-smoothing");
  if (!(o.envelope_inner >= 0 && o.envelope_inner < o.envelope_outer && o.envelope_outer <= 8))
    throw Error(Stage::settings, "envelopes need 0 <= --envelope-inner < --envelope-outer <= 8");
  for (size_t i = 0; i < o.attributes.size(); ++i) {
    one_of(o.attributes[i], {kVelocityAttribute, kDensityAttribute}, "--attributes");
    for (size_t k = 0; k < i; ++k)
      if (o.attributes[k] == o.attributes[i])
        throw Error(Stage::settings, "--attributes names '" + o.attributes[i] + "' twice");
  }
}

/// The chunk records of a frame while its bricks run. A record is kept packed (56 B: brick
/// key, counts, hash and the float bounding box, in blocks of 1024 records) and becomes a
/// ChunkRecord (~200 B with its file name on the heap) only when the frame completes: at 100M
/// particles the frame's 8k records take ~0.45 MB instead of ~1.6 MB, and no per-record string
/// stays allocated among the bricks' buffers. A record the packing cannot hold exactly (a file
/// name other than chunk_file_name(frame, brick), a count over 32 bits, a box value that is
/// not a float, a brick outside the key range) is kept whole.
class FrameChunkRecords {
 public:
  explicit FrameChunkRecords(int64_t frame) : frame_(frame) {}

  void add(const ChunkRecord& c) {
    bytes_ += c.bytes;
    Packed p;
    p.key = pack_index3(c.brick);
    p.xxh64 = c.xxh64;
    p.bytes = c.bytes;
    p.vertices = uint32_t(c.vertices);
    p.triangles = uint32_t(c.triangles);
    bool exact = unpack_index3(p.key) == c.brick && p.vertices == c.vertices &&
                 p.triangles == c.triangles;
    for (int k = 0; k < 2; ++k)
      for (int a = 0; a < 3; ++a) {
        p.bbox[3 * k + a] = float(c.bbox[k][a]);
        exact = exact && double(p.bbox[3 * k + a]) == c.bbox[k][a];
      }
    if (!exact || c.file != chunk_file_name(frame_, c.brick)) {
      whole_.push_back(c);
      return;
    }
    if (n_ % kBlock == 0) blocks_.push_back(std::make_unique<Packed[]>(kBlock));
    blocks_[n_ / kBlock][n_ % kBlock] = p;
    ++n_;
  }
  size_t size() const { return n_ + whole_.size(); }
  /// Sum of the records' chunk bytes.
  uint64_t bytes() const { return bytes_; }
  /// Every record, unpacked (packed ones first, each group in the order added); empties this.
  std::vector<ChunkRecord> take() {
    std::vector<ChunkRecord> out;
    out.reserve(size());
    for (size_t i = 0; i < n_; ++i) {
      const Packed& p = blocks_[i / kBlock][i % kBlock];
      ChunkRecord& c = out.emplace_back();
      c.brick = unpack_index3(p.key);
      c.file = chunk_file_name(frame_, c.brick);
      c.vertices = p.vertices;
      c.triangles = p.triangles;
      c.bytes = p.bytes;
      for (int k = 0; k < 2; ++k)
        for (int a = 0; a < 3; ++a) c.bbox[k][a] = double(p.bbox[3 * k + a]);
      c.xxh64 = p.xxh64;
    }
    for (ChunkRecord& c : whole_) out.push_back(std::move(c));
    blocks_.clear();
    std::vector<ChunkRecord>().swap(whole_);
    n_ = 0;
    bytes_ = 0;
    return out;
  }

 private:
  struct Packed {
    uint64_t key, xxh64, bytes;
    uint32_t vertices, triangles;
    float bbox[6];  // lo x, y, z, hi x, y, z
  };
  static constexpr size_t kBlock = 1024;
  int64_t frame_;
  std::vector<std::unique_ptr<Packed[]>> blocks_;
  size_t n_ = 0;
  uint64_t bytes_ = 0;
  std::vector<ChunkRecord> whole_;
};

nlohmann::json quant_json(const Quantization& q) {
  return {{"origin", {q.origin[0], q.origin[1], q.origin[2]}},
          {"range", q.range},
          {"bits", q.bits},
          {"step", q.step}};
}

}  // namespace

/// The malloc heap at one moment (glibc mallinfo2, all arenas): bytes in use, free inside the
/// heaps (fragmentation; the trims give their whole pages back, so not all of it is resident),
/// and mmapped blocks. Sampled before each periodic trim, for --stats-json.
struct HeapSample {
  uint64_t in_use = 0, held_free = 0, mmapped = 0;
};
HeapSample heap_sample() {
  const struct mallinfo2 m = mallinfo2();
  return {uint64_t(m.uordblks), uint64_t(m.fordblks), uint64_t(m.hblkhd)};
}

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
                      {"draco_speed", kDefaultDracoSpeed},
                      {"grid_smoothing", o.grid_smoothing},
                      {"grid_smoothing_mode", o.grid_smoothing_mode},
                      {"pde_smoothing", o.pde_smoothing},
                      {"pde_sign", o.pde_sign},
                      {"normals", o.normals}};
  if (o.method == "ssp07") {
    j["ssp_t_low"] = o.method_options.ssp_t_low;
    j["ssp_t_high"] = o.method_options.ssp_t_high;
  }
  if (o.method == "apkg07") {
    j["apkg_sweeps"] = o.method_options.apkg_sweeps;
    j["apkg_d_cap_r"] = o.method_options.apkg_d_cap.value_or(o.kernel_radius);
    j["apkg_carry"] = o.method_options.apkg_carry;
  }
  if (o.method == "anisotropic") {
    const FieldOptions& a = o.method_options;
    j["aniso"] = {a.aniso_kr, a.aniso_kn, a.aniso_neighbors, a.aniso_lambda, a.aniso_ks,
                  a.aniso_max_stretch};
    if (!a.aniso_compensate) j["aniso_no_compensation"] = true;
  }
  if (o.clip_box) j["clip_box"] = {o.clip_box->lo, o.clip_box->hi};
  if (o.domain) j["domain"] = {o.domain->lo, o.domain->hi};
  if (!o.attributes.empty()) {  // only when on: caches made without them keep their hash
    const AttributeSet a = requested_attributes(o);
    nlohmann::json names = nlohmann::json::array();
    if (a.velocity) names.push_back(kVelocityAttribute);
    if (a.density) names.push_back(kDensityAttribute);
    j["attributes"] = names;
    j["attribute_bits"] = kAttributeQuantizationBits;
  }
  if (o.mesh_smoothing > 0) {  // only when on: caches made without it keep their hash
    j["mesh_smoothing"] = o.mesh_smoothing;
    j["mesh_smoothing_method"] = o.mesh_smoothing_method;
  }
  if (o.constrained_smoothing > 0) {  // likewise
    j["constrained_smoothing"] = o.constrained_smoothing;
    j["mesh_smoothing_method"] = o.mesh_smoothing_method;
    j["envelope"] = {o.envelope_inner, o.envelope_outer, kEnvelopeDisplacementCells,
                     kEnvelopeLambda};
  }
  // `area` used to mean the grid gradient: caches written then must not resume as face normals.
  if (o.normals == "area") j["area_normals"] = "faces";
  if (o.normal_smoothing > 0) j["normal_smoothing"] = o.normal_smoothing;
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
  FieldOptions fo = o.method_options;
  fo.method = o.method;
  fo.particle_radius = r;
  fo.kernel_radius = o.kernel_radius;
  fo.iso = o.iso;
  std::unique_ptr<FieldMethod> field = make_field(fo);
  BrickStages stages;
  stages.field = field.get();
  // Node stages, in order: grid smoothing, then PDE smoothing.
  std::optional<GridSmoothing> grid_smooth;
  std::optional<PdeReinit> pde;
  if (o.grid_smoothing > 0) {
    GridSmoothingSettings g;
    g.passes = o.grid_smoothing;
    g.mode = o.grid_smoothing_mode == "box"   ? GridSmoothingSettings::Mode::box
             : o.grid_smoothing_mode == "min" ? GridSmoothingSettings::Mode::min
                                              : GridSmoothingSettings::Mode::gaussian;
    grid_smooth.emplace(g);
    stages.node_stages.push_back(&*grid_smooth);
  }
  if (o.pde_smoothing > 0) {
    PdeReinitSettings ps;
    ps.iterations = o.pde_smoothing;
    ps.sign = o.pde_sign == "classic" ? PdeReinitSettings::Sign::classic
                                      : PdeReinitSettings::Sign::peng;
    pde.emplace(ps);
    stages.node_stages.push_back(&*pde);
  }
  stages.normals = o.normals == "field"  ? NormalMode::field
                   : o.normals == "area" ? NormalMode::area
                   : o.normals == "grid" ? NormalMode::grid
                   : o.normals == "sph"  ? NormalMode::sph
                                         : NormalMode::none;
  if (stages.normals == NormalMode::field && dynamic_cast<const AdamsField*>(field.get()))
    throw Error(Stage::settings, "--normals field: apkg07 has no analytic normals (use --normals "
                                 "area or sph)");
  stages.normal_support = o.kernel_radius * r;
  // Vertex attributes: Shepard-normalised cubic-spline weights with the field's kernel
  // support R = kernel_radius·r (vertex_attributes.h); the halo must gather every particle
  // within R of an owned vertex (derive_halo takes it into account).
  const AttributeSet want_attrs = requested_attributes(o);
  const bool with_attrs = want_attrs.velocity || want_attrs.density;
  if (with_attrs) stages.vertex_query_radius = o.kernel_radius * r;
  plan.halo = derive_halo(stages);
  // --field-vdb on a colour field: its distance estimate φ/|∇φ| takes central differences at
  // the owned nodes, one node beyond them (vdb_field_writer.h). Node values do not change.
  const bool field_vdb = !o.field_vdb.empty();
  const bool distance_field = o.method == "zb05" || o.method == "ssp07";
  if (field_vdb && !distance_field) plan.halo.node_halo += colour_gradient_halo();
  // Mesh smoothing runs as a second pass over the bricks' raw meshes (mesh_smoothing_pass.h);
  // its reach is a brick neighbourhood of mesh, not field halo, so plan.halo is unchanged.
  MeshSmoothingSettings mesh_smooth;
  mesh_smooth.iterations = o.mesh_smoothing;
  if (o.constrained_smoothing > 0) {  // constrained_smoothing.h: the pass gathers particles
    mesh_smooth.iterations = o.constrained_smoothing;
    mesh_smooth.envelope_inner = o.envelope_inner * r;
    mesh_smooth.envelope_outer = o.envelope_outer * r;
    mesh_smooth.max_displacement_cells = kEnvelopeDisplacementCells;
  }
  mesh_smooth.method = o.mesh_smoothing_method == "taubin"     ? MeshSmoothingMethod::taubin
                       : o.mesh_smoothing_method == "weighted" ? MeshSmoothingMethod::weighted
                                                               : MeshSmoothingMethod::laplacian;
  if (o.constrained_smoothing > 0 && mesh_smooth.method != MeshSmoothingMethod::taubin)
    mesh_smooth.lambda = kEnvelopeLambda;
  // Area normals and normal smoothing run in the same pass (they need the neighbours' meshes).
  mesh_smooth.area_normals = stages.normals == NormalMode::area;
  mesh_smooth.normal_smoothing = o.normal_smoothing;
  // What the hooks query on the gathered particles keeps the per-frame halo (run_bricks,
  // pipeline.h) from narrowing below it: the attribute fallback's nearest particle within the
  // whole particle reach (vertex_attributes.h), weighted-smoothing counts within K·r.
  if (with_attrs) stages.min_particle_reach = plan.halo.particle_reach;
  if (mesh_smooth.method == MeshSmoothingMethod::weighted)
    stages.min_particle_reach = std::max(stages.min_particle_reach,
                                         std::min(o.kernel_radius * r, plan.halo.particle_reach));

  // Frames to process.
  const bool pattern = is_frame_pattern(o.input);
  if (pattern && !o.frames)
    throw Error(Stage::settings, "input '" + o.input + "' is a frame pattern: give --frames A:B");
  if (!o.merged.empty() && pattern && o.frames->count() > 1 && !is_frame_pattern(o.merged))
    throw Error(Stage::settings, "--merged needs a {} frame pattern for a sequence");
  if (field_vdb && pattern && o.frames->count() > 1 && !is_frame_pattern(o.field_vdb))
    throw Error(Stage::settings, "--field-vdb needs a {} frame pattern for a sequence");
  if (field_vdb && !field_vdb_supported())
    throw Error(Stage::settings, "--field-vdb: this build has no OpenVDB support");
  if (field_vdb) {  // fail before any work when the directory is missing
    const int64_t f0 = o.frames ? o.frames->first : 0;
    const fs::path first = is_frame_pattern(o.field_vdb) ? expand_frame_pattern(o.field_vdb, f0)
                                                         : o.field_vdb;
    std::error_code ec;
    if (!first.parent_path().empty() && !fs::is_directory(first.parent_path(), ec))
      throw Error(Stage::output, first.string() + ": directory does not exist");
  }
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

  // Memory plan: the limit minus the fixed start-up cost is shared by the binning buffers
  // (a sixteenth of it, counted by capacity), the decoded-bin cache and
  // the bricks in flight (whatever is left after the cache: at most 2 per thread).
  const uint64_t limit = o.memory_limit ? o.memory_limit : default_memory_limit();
  if (limit <= kFixedOverheadBytes + (8ull << 20))
    throw Error(Stage::settings, "--memory-limit " + format_size(limit) +
                                     " is below the fixed start-up cost; use at least " +
                                     format_size(kFixedOverheadBytes + (64ull << 20)));
  const uint64_t usable = limit - kFixedOverheadBytes;
  SpillSettings spill;
  spill.work_dir = o.work_dir.empty() ? fs::path(o.outdir.string() + ".surfstream-work")
                                      : o.work_dir / ("surfstream-work-" + std::to_string(getpid()));
  // Bin buffers (counted by capacity) get a sixteenth of the budget: larger buffers do not bin
  // faster. A frame that spilled at all is spilled whole when binning ends (below), so every
  // input too large for the buffers sits on one memory plateau: peak RSS no longer grows with
  // the particle count (bench/bench_ooc.sh).
  spill.buffer_budget = usable / kBinBufferShare;
  spill.cache_budget = std::min<uint64_t>(64ull << 20, usable / 8);
  spill.keep_work = o.keep_work;

  ReconstructSummary sum;
  nlohmann::json frame_stats = nlohmann::json::array();
  std::unique_ptr<ChunkCacheWriter> cache;
  std::optional<Quantization> seq_q;
  if (o.domain) seq_q = make_quantization(plan.lattice, o.domain->lo, o.domain->hi);
  ProgressLine progress(o.quiet);
  SignalGuard signals;
  CrashPoint crash;

  // Resuming: reopen the cache now (refusing other parameters) and keep its sequence grid.
  if (o.resume && fs::exists(o.outdir / kManifestFileName)) {
    cache = std::make_unique<ChunkCacheWriter>(o.outdir, false, header, true);
    if (!seq_q && !cache->manifest().frames.empty())
      seq_q = cache->manifest().frames.front().quantization;
  }

  // apkg07 temporal carry (adams.h): the d_i of the previous frame processed in this run, by
  // particle id, initialise the next frame. It is kept only while frames run in core (no spill)
  // and the two id tables fit in the budget; out of core the carry is off (stats + a note).
  AdamsField* apkg = dynamic_cast<AdamsField*>(field.get());
  std::shared_ptr<const DistanceCarry> carry;

  for (auto& [index, path] : frames) {
    if (cache) {
      const FrameRecord* done_frame = cache->manifest().find_frame(index);
      if (done_frame && done_frame->complete) {
        ++sum.frames_resumed;
        carry.reset();  // a frame not computed in this run leaves no distances to carry
        continue;
      }
    }
    // Stage: read + bin (validate, clip, spill).
    FrameInput in;
    try {
      in = read_and_bin(path, o, plan, spill, nthreads);
    } catch (const Error& e) {
      if (!pattern || o.strict) throw;
      progress.clear();
      if (!o.quiet) std::fprintf(stderr, "surfstream: skipping frame %lld: %s\n",
                                 (long long)index, e.what());
      ++sum.frames_skipped;
      continue;
    }
    SpillBins& bins = *in.bins;
    // Stage: memory plan — bricks in flight within the budget, the rest for resident bins.
    auto t_plan = Clock::now();
    // A frame that spilled keeps nothing resident (the decoded-bin cache serves the gathers):
    // flush it whole now. Otherwise everything stays resident for the moment (trimmed to the
    // plan's budget below).
    const bool spilled = bins.stats().flushes > 0;
    bins.finish(spilled ? 0 : UINT64_MAX);
    BrickMemory bm = brick_memory(plan, *field, bins.max_gather(), in, want_attrs);
    // --field-vdb: the grid's share (what the frame's whole node box could need as leaves,
    // at most a quarter of the budget; the writer fails clearly past it) and, per brick in
    // flight, its band list (16 bytes per owned node at most).
    uint64_t vdb_reserve = 0;
    if (field_vdb) {
      NodeBox fb;
      for (int a = 0; a < 3; ++a) {
        const double reach = plan.halo.particle_reach / plan.lattice.dx + 2;
        fb.hi[a] = int64_t(std::ceil((in.hi[a] - in.lo[a]) / plan.lattice.dx + 2 * reach));
      }
      vdb_reserve = std::min<uint64_t>(field_vdb_bytes_bound(fb), usable / 4);
      bm.per_brick += uint64_t(plan.brick_cells) * plan.brick_cells * plan.brick_cells * 16;
    }
    const uint64_t min_limit =
        kFixedOverheadBytes + spill.cache_budget + vdb_reserve + bm.per_brick;
    if (limit < min_limit)
      throw Error(Stage::settings, "--memory-limit " + format_size(limit) +
                                       " is too small for one brick of this frame; the smallest "
                                       "workable limit is " + format_size(min_limit) +
                                       " (or use a smaller --brick-cells)");
    const uint64_t room = usable - spill.cache_budget - vdb_reserve;
    size_t in_flight = std::min<uint64_t>(size_t(2 * nthreads), room / bm.per_brick);
    in_flight = std::max<size_t>(in_flight, 1);
    // apkg07 carry: the previous table plus the recording (≤ 16 B per particle, ×2 for the
    // duplicates at brick faces and vector growth) must fit beside the bricks in flight.
    const uint64_t carry_bytes =
        apkg && in.ids && o.method_options.apkg_carry ? (carry ? carry->bytes() : 0) + in.particles * 16 * 2 : 0;
    bool carry_fits = carry_bytes > 0 && room > in_flight * bm.per_brick + carry_bytes;
    const uint64_t after_bricks = room - in_flight * bm.per_brick - (carry_fits ? carry_bytes : 0);
    // What the bricks in flight (and the carry) leave: resident bins, then the field's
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
      // number of bricks (at 100M particles, +19 MB of free but held heap against 10M: peak
      // +13 %). A fixed threshold keeps blocks of 1 MB and more in their own mappings, given
      // back when freed: +8.5 % from 10M to 100M, for ~8 % more system time (page faults).
      // In-core frames keep glibc's default (faster; their RSS is bounded by the frame).
      mallopt(M_MMAP_THRESHOLD, int(kMmapThresholdBytes));
    }
    // The field's per-particle quantities (particle_quantities.h; run_bricks computes them
    // first): resident in what the resident bins leave of their budget, the rest spilled
    // (compressed) to the work directory.
    // A spilled frame gives them a fixed share of what the bricks leave (an eighth resident, an
    // eighth for the LRU of spilled bins read back), so memory stays on the same plateau for
    // any input size; an in-core frame keeps them beside its bins. A multi-pass quantity holds
    // two stores at a time (the previous pass's and the one being written): each gets half.
    uint64_t quantity_budget = 0;
    if (const ParticleQuantity* pq = field->particle_quantity()) {
      const uint64_t want = in.particles * pq->channels() * sizeof(float);
      const uint64_t left = spilled ? after_bricks / 8
                            : resident_budget > bins.resident_bytes()
                                ? resident_budget - bins.resident_bytes()
                                : 0;
      const uint64_t lru = spilled ? std::min(want, after_bricks / 8) : 0;
      const uint64_t stores = pq->passes() > 1 ? 2 : 1;
      quantity_budget = std::min(want, left) + lru;
      bins.set_quantity_storage(
          {std::min(want, left) / stores,
           [&, n = size_t(0)]() mutable -> std::unique_ptr<RawMeshSpill> {
             return std::make_unique<RawMeshSpillFile>(
                 spill.work_dir, bins.bin_keys().size(), spill.zstd_level, spill.keep_work,
                 "quantities_" + std::to_string(n++) + ".spq");
           },
           lru / stores});
    }
    const double plan_s = seconds_since(t_plan);
    std::string carry_state = "n/a";
    if (apkg) {
      const bool spilled = bins.stats().flushes > 0;
      if (!o.method_options.apkg_carry) carry_state = "off: --apkg-no-carry";
      else if (!in.ids) carry_state = "off: no particle ids";
      else if (spilled || !carry_fits) carry_state = "off: out of core";
      else carry_state = carry ? "on" : "on: first frame";
      const bool on = carry_state.rfind("on", 0) == 0;
      apkg->set_carry(on ? carry : nullptr);
      apkg->set_recording(on);
      if (!on) carry.reset();
      if (!on && in.ids && o.method_options.apkg_carry && !o.quiet) {
        progress.clear();
        std::fprintf(stderr, "surfstream: frame %lld: apkg07 distance carry is off (out of "
                     "core); d_i start from the Zhu-Bridson initialisation\n", (long long)index);
      }
    }

    // Stage: quantization grid (the sequence's, unless this frame leaves it).
    if (!seq_q) seq_q = frame_quantization(in, plan);
    const Quantization q = frame_fits(in, plan, *seq_q) ? *seq_q : frame_quantization(in, plan);
    // The cache directory is created only once the first frame has been read successfully.
    if (!cache)
      cache = std::make_unique<ChunkCacheWriter>(o.outdir, o.overwrite, header, o.resume);
    // Resuming a frame: bricks with an intact journal line are not redone.
    FrameJournal journal(o.outdir, index);
    // (With --field-vdb every brick is recomputed: the grid needs each brick's field; the
    // chunks come out byte-identical.)
    const std::map<uint64_t, JournalEntry> done_before =
        o.resume && !field_vdb ? journal.load_valid() : std::map<uint64_t, JournalEntry>{};
    // A frame half done by an earlier run used that run's carried distances, which this run
    // does not have: finishing it would mix two initialisations across its seams.
    if (apkg && !done_before.empty() && carry_state.rfind("on", 0) == 0 &&
        index != frames.front().first)
      throw Error(Stage::settings,
                  "cannot resume frame " + std::to_string(index) + " of an apkg07 sequence "
                  "mid-frame: its bricks used distances carried from the previous frame; "
                  "remove the partial frame's chunks or rerun (or use --apkg-no-carry from the "
                  "start)");

    FrameRecord rec;
    HeapSample heap_high;  // highest in-use and held-free heap bytes seen at the periodic trims
    rec.index = index;
    rec.source = path;
    rec.particles = in.particles;
    rec.dropped_outside_clip = in.dropped_clip;
    rec.dropped_invalid = in.dropped_invalid;
    rec.quantization = q;
    rec.attributes = attribute_quantizations(want_attrs, in);
    const std::vector<AttributeQuantization>& attr_q = rec.attributes;
    VertexAttributeSettings va;
    va.velocity = want_attrs.velocity;
    va.density = want_attrs.density;
    va.support = o.kernel_radius * r;
    va.fallback_reach = plan.halo.particle_reach;
    // Fallback for a vertex no particle reaches: 0 clamped into the frame's value range.
    for (const AttributeQuantization& a : attr_q)
      for (int c = 0; c < a.components; ++c) {
        const float v = std::clamp(0.f, a.origin[c], in.attr_hi[a.name == kVelocityAttribute ? c : 3]);
        if (a.name == kVelocityAttribute) va.velocity_fallback[c] = v;
        else va.density_fallback = v;
      }
    const double bin_s = in.bin_s;
    std::vector<bool> skip(bins.bricks().size(), false);
    // Every brick adds one chunk record or one empty-brick entry. While the bricks run, chunks
    // are packed records (FrameChunkRecords: at 100M particles 8k records, ~0.45 MB) and
    // empty bricks are one flag per brick (40k bricks at 100M would be ~1 MB of Index3; most
    // bricks of a large frame are empty or interior, so nothing is reserved per brick); both go
    // into `rec` once the particles are freed.
    FrameChunkRecords frame_chunks(index);
    std::vector<bool> brick_empty(bins.bricks().size(), false);
    size_t resumed_bricks = 0;
    for (size_t i = 0; i < bins.bricks().size(); ++i) {
      auto it = done_before.find(pack_index3(bins.bricks()[i]));
      if (it == done_before.end()) continue;
      skip[i] = true;
      ++resumed_bricks;
      if (it->second.chunk) frame_chunks.add(*it->second.chunk);
      else brick_empty[i] = true;
      journal.append(it->second);  // the new journal stays complete for another resume
    }

    // Stage: bricks → chunks.
    auto t_bricks = Clock::now();
    const size_t total = bins.bricks().size();
    size_t done = 0;
    uint64_t frame_bytes = 0;
    const std::string label = "frame " + std::to_string(index);
    // Encoding and writing run in parallel; records are collected in brick order. A written
    // chunk's record waits here (bounded by the bricks in flight) until emit takes it.
    std::mutex written_mutex;
    std::unordered_map<size_t, ChunkRecord> written;
    PipelineHooks hooks;
    if (with_attrs)  // with mesh smoothing: pass 1, at the raw marching-cubes positions
      hooks.meshed = [&](BrickResult& b, const LatticeParticles& gathered) {
        if (!b.mesh.empty()) interpolate_vertex_attributes(plan.lattice, gathered, va, b.mesh);
      };
    std::mutex large_encode;
    hooks.finish = [&](BrickResult& b) {
      if (b.mesh.empty()) return;
      {
        std::unique_lock<std::mutex> one_large;
        if (b.mesh.triangle_count() > kLargeEncodeTriangles)
          one_large = std::unique_lock<std::mutex>(large_encode);
        b.payload = encode_draco_chunk(b.mesh, q, kDefaultDracoSpeed, attr_q);
      }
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
      ChunkRecord c = cache->write_chunk(index, b.brick, b.payload, b.mesh.vertex_count(),
                                         b.mesh.triangle_count(), box);
      {
        std::lock_guard<std::mutex> lock(written_mutex);
        written.emplace(b.index, std::move(c));
      }
      // The chunk is on disk: its mesh and payload go now, not when the brick's turn to be
      // emitted comes (behind a slow brick, up to in-flight − threads finished bricks wait,
      // often large ones next to each other).
      b.mesh = BrickMesh();
      std::vector<uint8_t>().swap(b.payload);
      crash.hit("chunks");
    };
    hooks.skip = [&](size_t i) { return bool(skip[i]); };
    std::unique_ptr<FieldVdbWriter> vdb;
    if (field_vdb) {
      FieldVdbSettings vs;
      vs.dx = plan.lattice.dx;
      vs.anchor = plan.lattice.anchor;
      vs.distance_field = distance_field;
      vs.iso = field->iso();
      vs.outside_value = field->outside_value();
      vs.method = o.method;
      vs.particle_radius = r;
      vs.memory_budget = vdb_reserve;
      vdb = std::make_unique<FieldVdbWriter>(vs);
      hooks.nodes = [&](const Index3&, const BrickNodes& n) { vdb->add(n.box, n.phi, n.owned); };
    }
    hooks.cancelled = [&] { return g_signal.load() != 0; };
    hooks.emit = [&](BrickResult& b) {
      ++done;
      if (b.triangles == 0) {
        brick_empty[b.index] = true;
        journal.append({b.brick, std::nullopt});
      } else {
        ChunkRecord c;
        {
          std::lock_guard<std::mutex> lock(written_mutex);
          auto w = written.find(b.index);
          c = std::move(w->second);
          written.erase(w);
        }
        journal.append({b.brick, c});
        frame_bytes += c.bytes;
        frame_chunks.add(c);
      }
      crash.hit("journal");
      // Freed gathers, decoded bins and meshes of different sizes, from every thread, leave
      // free pages scattered through the heaps; hand them back now and then so RSS tracks
      // what is allocated (a few ms per call).
      if (done % kTrimEveryBricks == 0) {
        const HeapSample h = heap_sample();
        heap_high.in_use = std::max(heap_high.in_use, h.in_use + h.mmapped);
        heap_high.held_free = std::max(heap_high.held_free, h.held_free);
        malloc_trim(0);
      }
      progress.update(label, done, total, uint64_t(double(rec.particles) * done / total));
    };
    // With mesh smoothing the same hooks run in pass 2, on the smoothed owned meshes.
    SmoothedRunStats smoothed;
    PipelineStats ps;
    if (!needs_mesh_pass(mesh_smooth)) {
      ps = run_bricks(plan, stages, bins, in_flight, hooks);
    } else {
      const double count_radius = std::min(o.kernel_radius * r, plan.halo.particle_reach);
      // The raw-mesh store shares the room left after the resident bins with pass 1's bricks
      // in flight; what does not fit spills (compressed) to the work directory.
      const uint64_t taken = bins.resident_bytes() + quantity_budget;
      const uint64_t budget = room > taken ? room - taken : 0;
      const uint64_t pass1 = in_flight * bm.per_brick;
      RawMeshSpillFile raw_spill(spill.work_dir, bins.bricks().size(), spill.zstd_level,
                                 spill.keep_work);
      smoothed = run_bricks_smoothed(plan, stages, bins, mesh_smooth, count_radius, q, in_flight,
                                     budget, hooks, budget > pass1 ? budget - pass1 : 0,
                                     &raw_spill, [&] {
                                       // Pass 2 gathers only for constrained smoothing:
                                       // else give the particles' pages (and pass 1's freed
                                       // node grids) back before it starts.
                                       if (constrained_smoothing(mesh_smooth))
                                         bins.release_quantities();
                                       else
                                         bins.release_particles();
                                       malloc_trim(0);
                                     });
      ps = smoothed.pipeline;
    }
    const double bricks_s = seconds_since(t_bricks);
    if (ps.cancelled || g_signal.load())
      interrupted("in frame " + std::to_string(index) + " after " +
                  std::to_string(ps.bricks + resumed_bricks) + " of " + std::to_string(total) +
                  " bricks");

    // Stage: the field grid, after the frame's chunks and before the frame is marked complete
    // (a failure leaves no complete frame).
    auto t_vdb = Clock::now();
    nlohmann::json vdb_stats;
    if (vdb) {
      const std::string out = is_frame_pattern(o.field_vdb)
                                  ? expand_frame_pattern(o.field_vdb, index)
                                  : o.field_vdb;
      write_file_atomic_by_name(out, [&](const fs::path& tmp) { vdb->write(tmp.string()); });
      vdb_stats = {{"path", out},
                   {"active_voxels", vdb->active_voxels()},
                   {"grid_bytes", vdb->memory_bytes()},
                   {"grid_mem_usage_bytes", vdb->vdb_mem_usage()},
                   {"reserved_bytes", vdb_reserve},
                   {"band_width", vdb->band_width()},
                   {"seconds", seconds_since(t_vdb)}};
      vdb.reset();
    }

    // Stage: complete the frame (manifest rewritten atomically).
    auto t_done = Clock::now();
    const size_t nchunks = frame_chunks.size();
    if (apkg) {
      const bool partial = resumed_bricks > 0;  // skipped bricks recorded nothing
      DistanceCarry next = apkg->take_recorded();
      apkg->set_carry(nullptr);
      if (carry_state.rfind("on", 0) == 0 && !partial)
        carry = std::make_shared<const DistanceCarry>(std::move(next));
      else
        carry.reset();
    }
    frame_bytes = frame_chunks.bytes();
    // The particles are not needed any more: free them (and the decoded-bin cache) before the
    // manifest's records and JSON are built.
    bins.release_particles();
    malloc_trim(0);
    rec.chunks = frame_chunks.take();  // the manifest keeps every frame's records
    rec.empty_bricks.reserve(size_t(std::count(brick_empty.begin(), brick_empty.end(), true)));
    for (size_t i = 0; i < brick_empty.size(); ++i)
      if (brick_empty[i]) rec.empty_bricks.push_back(bins.bricks()[i]);
    cache->complete_frame(std::move(rec));
    journal.remove();
    progress.clear();
    if (!o.merged.empty()) {
      std::string out = is_frame_pattern(o.merged) ? expand_frame_pattern(o.merged, index)
                                                   : o.merged;
      export_mesh(o.outdir, index, out);
    }
    ++sum.frames_done;
    const SpillStats ss = bins.stats();
    const uint64_t budget_high = kFixedOverheadBytes +
                                 std::max<uint64_t>(ss.buffer_high_water * 2,
                                                    bins.resident_bytes() + ss.table_bytes +
                                                        ss.cache_high_water +
                                                        quantity_budget +
                                                        ps.max_in_flight * bm.per_brick +
                                                        (carry_fits ? carry_bytes : 0) +
                                                        vdb_reserve +
                                                        smoothed.store_bytes +
                                                        smoothed.second_in_flight *
                                                            smoothed.pass_bytes_per_group);
    bins.cleanup();
    sum.particles += in.particles;
    sum.triangles += ps.triangles;
    sum.vertices += ps.vertices;
    sum.chunks += nchunks;
    sum.bytes += frame_bytes;
    frame_stats.push_back({{"index", index},
                           {"source", path},
                           {"particles", in.particles},
                           {"memory",
                            {{"limit_bytes", limit},
                             {"budget_high_water_bytes", budget_high},
                             {"per_brick_bytes", bm.per_brick},
                             {"bricks_in_flight_allowed", in_flight},
                             {"resident_bin_bytes", bins.resident_bytes()},
                             {"bin_buffer_high_water_bytes", ss.buffer_high_water},
                             {"bin_table_bytes", ss.table_bytes},
                             {"decoded_cache_high_water_bytes", ss.cache_high_water},
                             {"heap_in_use_high_water_bytes", heap_high.in_use},
                             {"heap_held_free_high_water_bytes", heap_high.held_free}}},
                           {"spill",
                            {{"flushes", ss.flushes},
                             {"raw_bytes", ss.raw_bytes},
                             {"spilled_bytes", ss.spilled_bytes},
                             {"bytes_per_particle",
                              in.particles ? double(ss.spilled_bytes) / in.particles : 0.0},
                             {"bins", ss.bins},
                             {"max_bin_particles", ss.max_bin},
                             {"max_gather_particles", ss.max_gather}}},
                           {"dropped_outside_clip", in.dropped_clip},
                           {"dropped_invalid", in.dropped_invalid},
                           {"bricks", ps.bricks},
                           {"bricks_resumed", resumed_bricks},
                           {"bricks_with_triangles", ps.bricks_with_triangles},
                           {"chunks", nchunks},
                           {"triangles", ps.triangles},
                           {"vertices", ps.vertices},
                           {"bytes", frame_bytes},
                           {"max_bricks_in_flight", ps.max_in_flight},
                           {"gathered_particles", ps.gathered_particles},
                           {"particle_pass",
                            {{"quantity", field->particle_quantity()
                                              ? field->particle_quantity()->signature()
                                              : std::string("none")},
                             {"bins", ps.particle_pass.bins},
                             {"passes", ps.particle_pass.passes},
                             {"max_gather_particles", ps.particle_pass.max_gather},
                             {"resident_bytes", ps.particle_pass.resident_bytes},
                             {"spilled_bytes", ps.particle_pass.spilled_bytes},
                             {"node_reach", ps.particle_pass.node_reach},
                             {"seconds", ps.particle_pass.seconds}}},
                           {"bound_particle_reach", plan.halo.particle_reach},
                           {"brick_particle_reach", ps.particle_reach},
                           {"quantization", quant_json(q)},
                           {"seconds",
                            {{"read", in.read_s},
                             {"plan", plan_s},
                             {"bin", bin_s},
                             {"bricks_wall", bricks_s},
                             {"gather_cpu", ps.gather_s},
                             {"field_cpu", ps.field_s},
                             {"mesh_cpu", ps.mesh_s},
                             {"encode_write_cpu", ps.finish_s},
                             {"write", ps.emit_s},
                             {"complete", seconds_since(t_done)}}}});
    if (apkg) frame_stats.back()["apkg07_carry"] = carry_state;
    if (!vdb_stats.is_null()) frame_stats.back()["field_vdb"] = vdb_stats;
    if (needs_mesh_pass(mesh_smooth))
      frame_stats.back()["mesh_smoothing"] = {
          {"iterations", mesh_smooth.iterations},
          {"method", o.mesh_smoothing_method},
          {"constrained", constrained_smoothing(mesh_smooth)},
          {"area_normals", mesh_smooth.area_normals},
          {"normal_smoothing", mesh_smooth.normal_smoothing},
          {"ring_bricks", mesh_ring_bricks(mesh_smooth, plan.brick_cells)},
          {"raw_store_bytes", smoothed.store_bytes},
          {"raw_store_total_bytes", smoothed.store_total_bytes},
          {"raw_store_spilled_bytes", smoothed.store_spilled_bytes},
          {"raw_store_spilled_bricks", smoothed.store_spilled_records},
          {"group_bricks", smoothed.group_bricks},
          {"pass_bytes_per_group", smoothed.pass_bytes_per_group},
          {"groups_in_flight", smoothed.second_in_flight},
          {"max_local_vertices", smoothed.max_local_vertices},
          {"reverted_vertices", smoothed.reverted},
          {"smooth_cpu_s", smoothed.smooth_s},
          {"first_pass_wall_s", smoothed.first_pass_wall_s},
          {"second_pass_wall_s", smoothed.second_pass_wall_s},
          {"second_pass_smooth_cpu_s", smoothed.second_pass_smooth_s},
          {"groups", smoothed.groups},
          {"second_pass_groups", smoothed.second_pass_groups}};
  }
  if (sum.frames_done == 0 && sum.frames_resumed == 0)
    throw Error(Stage::input, "no frame could be read from '" + o.input + "'");

  // The work directory is this run's own (OUTDIR.surfstream-work, or a per-process folder
  // under --work-dir): every spill file is gone by now, and the directory goes too. (A
  // multi-pass quantity's second store found the directory made by the first and so left it
  // behind, empty, after every apkg07 run.) remove() never deletes a non-empty directory.
  if (!o.keep_work) {
    std::error_code ec;
    fs::remove(spill.work_dir, ec);
  }
  const double total_s = seconds_since(t_start);
  sum.stats = {{"surfstream_stats_version", 1},
               {"input", o.input},
               {"outdir", o.outdir.string()},
               {"threads", nthreads},
               {"brick_cells", plan.brick_cells},
               {"cell_size", plan.lattice.dx},
               {"frames_done", sum.frames_done},
               {"frames_skipped", sum.frames_skipped},
               {"frames_resumed", sum.frames_resumed},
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
