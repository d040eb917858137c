// Resolving and validating a job's settings. See settings.h.
#include "io/job/settings.h"

#include <tbb/info.h>
#include <unistd.h>

#include <cctype>
#include <cmath>
#include <filesystem>
#include <initializer_list>
#include <sstream>

#include "engine/error.h"
#include "engine/mesh/coarse_fit.h"
#include "engine/mesh/constrained_smoothing.h"
#include "engine/mesh/mesh_lod.h"
#include "engine/mesh/vertex_attributes.h"
#include "formats/vdb_field_writer.h"
#include "formats/hdf5_reader.h"
#include "formats/vtk_collection.h"
#include "io/memory_budget.h"
#include "io/sequence.h"

namespace surfstream {
namespace {
namespace fs = std::filesystem;

/// Share of the usable memory budget the binning buffers take (bytes of capacity): 1/16, i.e.
/// 61 MB under --memory-limit 1G, 750 MB under a 12 GB default.
constexpr uint64_t kBinBufferShare = 16;

// A .pvd input (by extension or --input-format pvd) is a sequence of its DataSets.
bool is_pvd_input(const ReconstructOptions& o) {
  if (o.input_format == "pvd") return true;
  if (!o.input_format.empty() || o.input.size() < 4) return false;
  std::string ext = o.input.substr(o.input.size() - 4);
  for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
  return ext == ".pvd";
}

// An H5Part input without --h5-path is the sequence of its Step#N groups.
bool is_h5part_input(const ReconstructOptions& o) {
  if (!o.h5_path.empty() || (!o.input_format.empty() && o.input_format != "hdf5") || o.input.size() < 7) return false;
  std::string ext = o.input.substr(o.input.size() - 7);
  for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
  return ext == ".h5part";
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
  one_of(o.sharp_gradients, {"grid", "field"}, "--sharp-gradients");
  if (!(o.sharp_features >= 0 && o.sharp_features < 180))
    throw Error(Stage::settings, "--sharp-features angle must be in (0, 180) degrees");
  if (o.normal_smoothing < 0 || o.normal_smoothing > 1000)
    throw Error(Stage::settings, "--normal-smoothing must be between 0 and 1000 iterations");
  if (o.normal_smoothing > 0 && o.normals == "none")
    throw Error(Stage::settings, "--normal-smoothing needs --normals (field, area, grid or sph)");
  if (o.lod < 0 || o.lod > kMaxLodLevels)
    throw Error(Stage::settings, "--lod must be between 0 and " + std::to_string(kMaxLodLevels));
  if (o.lod_region != 1 && o.lod_region != 2 && o.lod_region != 4 && o.lod_region != 8)
    throw Error(Stage::settings, "--lod-region must be 1, 2, 4 or 8 bricks");
  if (o.lod_region > 1 && o.lod == 0)
    throw Error(Stage::settings, "--lod-region needs --lod N");
  if (o.mesh_smoothing < 0 || o.mesh_smoothing > 1000)
    throw Error(Stage::settings, "--mesh-smoothing must be between 0 and 1000 iterations");
  one_of(o.mesh_smoothing_method, {"laplacian", "taubin", "weighted", "chebyshev"}, "--mesh-smoothing-method");
  if (o.constrained_smoothing < 0 || o.constrained_smoothing > 1000)
    throw Error(Stage::settings, "--constrained-smoothing must be between 0 and 1000 iterations");
  if (o.constrained_smoothing > 0 && o.mesh_smoothing > 0)
    throw Error(Stage::settings, "give either --mesh-smoothing or --constrained-smoothing");
  if (!(o.coarse_fit == 0 || (o.coarse_fit >= 4 && o.coarse_fit <= 128)))
    throw Error(Stage::settings, "--coarse-fit must be 0 (off) or between 4 and 128 (r)");
  if (o.coarse_fit > 0 && o.mesh_smoothing == 0 && o.constrained_smoothing == 0)
    throw Error(Stage::settings, "--coarse-fit needs --mesh-smoothing or --constrained-smoothing");
  if (!(o.envelope_inner >= 0 && o.envelope_inner < o.envelope_outer && o.envelope_outer <= 8))
    throw Error(Stage::settings, "envelopes need 0 <= --envelope-inner < --envelope-outer <= 8");
  if (o.temporal) {
    if (o.temporal_alpha && !(*o.temporal_alpha > 0 && *o.temporal_alpha <= 1))
      throw Error(Stage::settings, "--temporal-alpha must be in (0, 1]");
    if (!(o.temporal_beta >= 0 && o.temporal_beta < 1))
      throw Error(Stage::settings, "--temporal-beta must be in [0, 1)");
    if (!(o.temporal_gamma >= 0 && o.temporal_gamma < 1))
      throw Error(Stage::settings, "--temporal-gamma must be in [0, 1)");
    if (o.temporal_bound && !(*o.temporal_bound >= 0 && *o.temporal_bound <= 8))
      throw Error(Stage::settings, "--temporal-bound must be between 0 and 8 (multiples of r)");
    one_of(o.temporal_velocity, {"auto", "estimate", "input"}, "--temporal-velocity");
    one_of(o.temporal_predict, {"auto", "neighbours", "particle"}, "--temporal-predict");
    if (!(o.temporal_radius >= 1 && o.temporal_radius <= 32))
      throw Error(Stage::settings, "--temporal-radius must be between 1 and 32 (multiples of r)");
    if (o.temporal_velocity == "input" && !(o.fps && *o.fps > 0))
      throw Error(Stage::settings, "--temporal-velocity input needs --fps (Δt = step / fps)");
  }
  for (size_t i = 0; i < o.attributes.size(); ++i) {
    one_of(o.attributes[i], {kVelocityAttribute, kDensityAttribute}, "--attributes");
    for (size_t k = 0; k < i; ++k)
      if (o.attributes[k] == o.attributes[i])
        throw Error(Stage::settings, "--attributes names '" + o.attributes[i] + "' twice");
  }
}

}  // namespace

AttributeSet requested_attributes(const ReconstructOptions& o) {
  AttributeSet a;
  for (const std::string& n : o.attributes) {
    if (n == kVelocityAttribute) a.velocity = true;
    if (n == kDensityAttribute) a.density = true;
  }
  return a;
}

namespace {
// --boundary box:x0,y0,z0,x1,y1,z1 | --boundary-vdb FILE, --boundary-mode closed|open.
JobSettings::Boundary resolve_boundary(const ReconstructOptions& o, double r, double dx) {
  JobSettings::Boundary b;
  if (o.boundary_mode != "closed" && o.boundary_mode != "open")
    throw Error(Stage::settings, "--boundary-mode must be 'closed' or 'open'");
  if (o.boundary.empty() && o.boundary_vdb.empty()) return b;
  if (!o.boundary.empty() && !o.boundary_vdb.empty())
    throw Error(Stage::settings, "give --boundary or --boundary-vdb, not both");
  b.on = true;
  b.open = o.boundary_mode == "open";
  b.extension = 2.0 * r;  // one particle spacing: past the wall's first particle layer
  b.depth = 2.0 * dx;     // the cells the cut crosses inside the solid
  if (!o.boundary_vdb.empty()) {
    b.vdb = o.boundary_vdb;
    return b;
  }
  const std::string prefix = "box:";
  if (o.boundary.rfind(prefix, 0) != 0)
    throw Error(Stage::settings, "--boundary must be box:x0,y0,z0,x1,y1,z1");
  std::array<double, 6> v{};
  std::stringstream ss(o.boundary.substr(prefix.size()));
  std::string item;
  size_t n = 0;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    const double x = std::strtod(item.c_str(), &end);
    if (n >= 6 || item.empty() || *end != 0 || !std::isfinite(x))
      throw Error(Stage::settings, "--boundary must be box:x0,y0,z0,x1,y1,z1 (six numbers)");
    v[n++] = x;
  }
  if (n != 6) throw Error(Stage::settings, "--boundary must be box:x0,y0,z0,x1,y1,z1 (six numbers)");
  for (int a = 0; a < 3; ++a)
    if (!(v[size_t(a)] < v[size_t(a) + 3]))
      throw Error(Stage::settings, "--boundary box needs min < max on every axis");
  b.box = v;
  return b;
}
}  // namespace

bool temporal_neighbours(const ReconstructOptions& o) {
  if (o.temporal_predict == "auto")
    return !(o.fps && *o.fps > 0 && o.temporal_velocity != "estimate");
  return o.temporal_predict == "neighbours";
}

double temporal_alpha(const ReconstructOptions& o) {
  return o.temporal_alpha ? *o.temporal_alpha : temporal_neighbours(o) ? 0.03 : 0.35;
}

double temporal_bound(const ReconstructOptions& o) {
  return o.temporal_bound ? *o.temporal_bound : temporal_neighbours(o) ? 1.0 : 0.5;
}

JobSettings resolve_settings(const ReconstructOptions& o) {
  validate(o);
  JobSettings s;
  const double r = o.particle_radius;
  s.particle_radius = r;
  s.support_radius = o.kernel_radius * r;
  s.lattice.anchor = o.anchor;
  s.lattice.dx = o.cell_size * r;
  s.brick_cells = o.brick_cells ? o.brick_cells : kDefaultBrickCells;
  s.field = o.method_options;
  s.field.method = o.method;
  s.field.particle_radius = r;
  s.field.kernel_radius = o.kernel_radius;
  s.field.iso = o.iso;
  if (o.grid_smoothing > 0) {
    GridSmoothingSettings g;
    g.passes = o.grid_smoothing;
    g.mode = o.grid_smoothing_mode == "box"   ? GridSmoothingSettings::Mode::box
             : o.grid_smoothing_mode == "min" ? GridSmoothingSettings::Mode::min
                                              : GridSmoothingSettings::Mode::gaussian;
    s.grid_smoothing = g;
  }
  if (o.pde_smoothing > 0) {
    PdeReinitSettings p;
    p.iterations = o.pde_smoothing;
    p.sign =
        o.pde_sign == "classic" ? PdeReinitSettings::Sign::classic : PdeReinitSettings::Sign::peng;
    s.pde_smoothing = p;
  }
  s.normals = o.normals == "field"  ? NormalMode::field
              : o.normals == "area" ? NormalMode::area
              : o.normals == "grid" ? NormalMode::grid
              : o.normals == "sph"  ? NormalMode::sph
                                    : NormalMode::none;
  s.sharp_angle = o.sharp_features;
  s.sharp_analytic = o.sharp_features > 0 && o.sharp_gradients == "field";
  s.boundary = resolve_boundary(o, r, s.lattice.dx);
  MeshSmoothingSettings& m = s.mesh_smoothing;
  m.iterations = o.mesh_smoothing;
  if (o.constrained_smoothing > 0) {  // constrained_smoothing.h: the pass gathers particles
    m.iterations = o.constrained_smoothing;
    m.envelope_inner = o.envelope_inner * r;
    m.envelope_outer = o.envelope_outer * r;
    m.max_displacement_cells = kEnvelopeDisplacementCells;
  }
  m.method = o.mesh_smoothing_method == "taubin"     ? MeshSmoothingMethod::taubin
             : o.mesh_smoothing_method == "weighted" ? MeshSmoothingMethod::weighted
             : o.mesh_smoothing_method == "chebyshev" ? MeshSmoothingMethod::chebyshev
                                                     : MeshSmoothingMethod::laplacian;
  if (o.constrained_smoothing > 0 && m.method != MeshSmoothingMethod::taubin)
    m.lambda = kEnvelopeLambda;
  if (o.coarse_fit > 0) {  // coarse_fit.h, lattice units; C = 2 r, h = 2 r (the spacing)
    CoarseFitSettings& c = m.coarse;
    const double dx = s.lattice.dx;
    c.cell = std::max(1, int(std::lround(kCoarseFitCell * r / dx)));
    c.rho_max = o.coarse_fit * r / dx;
    c.rho_min = std::min(c.rho_max, kCoarseFitRhoMin * r / dx);
    c.rho0 = std::min(c.rho_max, kCoarseFitRho0 * r / dx);
    c.layer = kCoarseFitLayer * r / dx;
    c.misfit_lo = kCoarseFitMisfitLo;
    c.misfit_hi = kCoarseFitMisfitHi;
  }
  // Area normals and normal smoothing run in the mesh pass (they need the neighbours' meshes).
  m.area_normals = s.normals == NormalMode::area;
  m.normal_smoothing = o.normal_smoothing;
  s.attributes = requested_attributes(o);
  s.lod = o.lod;
  s.lod_region = o.lod_region;
  if (!o.spray.empty()) {
    if (o.spray != "remove" && o.spray != "keep")
      throw Error(Stage::settings, "--spray must be 'remove' or 'keep', not '" + o.spray + "'");
    if (o.spray_link < 0 || o.spray_link > 64 || !std::isfinite(o.spray_link))
      throw Error(Stage::settings, "--spray-link must be in (0, 64] multiples of r");
    if (o.spray_min_cluster > 1000000)
      throw Error(Stage::settings, "--spray-min-cluster above 10^6 is absurd");
    s.spray.on = true;
    s.spray.remove = o.spray == "remove";
    s.spray.link = (o.spray_link > 0 ? o.spray_link : o.kernel_radius) * r;
    s.spray.min_cluster = o.spray_min_cluster ? o.spray_min_cluster : kDefaultSprayMinCluster;
    if (o.spray_hysteresis < 1 || o.spray_hysteresis > 100)
      throw Error(Stage::settings, "--spray-hysteresis must be 1..100");
    s.spray.hysteresis = o.spray_hysteresis;
    const double link_r = o.spray_link > 0 ? o.spray_link : o.kernel_radius;
    if (o.spray_rejoin_link < 0 || o.spray_rejoin_link > link_r ||
        !std::isfinite(o.spray_rejoin_link))
      throw Error(Stage::settings,
                  "--spray-rejoin-link must be in (0, --spray-link] multiples of r");
    s.spray.rejoin_link =
        o.spray_rejoin_link > 0 ? o.spray_rejoin_link * r
                                : std::min(kDefaultSprayRejoinLink * r, s.spray.link);
  }
  s.threads = o.threads > 0 ? o.threads : tbb::info::default_concurrency();

  // Frames to process.
  s.pattern = is_frame_pattern(o.input);
  s.field_vdb = !o.field_vdb.empty();
  if (s.pattern && !o.frames)
    throw Error(Stage::settings, "input '" + o.input + "' is a frame pattern: give --frames A:B");
  if (!o.merged.empty() && s.pattern && o.frames->count() > 1 && !is_frame_pattern(o.merged))
    throw Error(Stage::settings, "--merged needs a {} frame pattern for a sequence");
  if (s.field_vdb && s.pattern && o.frames->count() > 1 && !is_frame_pattern(o.field_vdb))
    throw Error(Stage::settings, "--field-vdb needs a {} frame pattern for a sequence");
  if (s.field_vdb && !field_vdb_supported())
    throw Error(Stage::settings, "--field-vdb: this build has no OpenVDB support");
  if (s.field_vdb) {  // fail before any work when the directory is missing
    const int64_t f0 = o.frames ? o.frames->first : 0;
    const fs::path first =
        is_frame_pattern(o.field_vdb) ? expand_frame_pattern(o.field_vdb, f0) : o.field_vdb;
    std::error_code ec;
    if (!first.parent_path().empty() && !fs::is_directory(first.parent_path(), ec))
      throw Error(Stage::output, first.string() + ": directory does not exist");
  }
  if (s.pattern) {
    for (int64_t f = o.frames->first; f <= o.frames->last; f += o.frames->step)
      s.frames.push_back({f, expand_frame_pattern(o.input, f)});
  } else if (is_h5part_input(o)) {  // every Step#N group (N the frame index), or those --frames selects
    for (const H5PartStep& st : list_h5part_steps(o.input)) {
      const int64_t f = st.step;
      if (o.frames && (f < o.frames->first || f > o.frames->last || (f - o.frames->first) % o.frames->step)) continue;
      s.frames.push_back({f, o.input + "::Step#" + std::to_string(f)});
      if (st.time) s.frame_times.push_back({f, *st.time});
    }
    if (s.frames.empty()) throw Error(Stage::settings, o.input + ": no Step#N group (or none that --frames selects)");
    s.pattern = true;  // a sequence: a bad frame is skipped (unless --strict)
    if (s.frames.size() > 1 && !o.merged.empty() && !is_frame_pattern(o.merged))
      throw Error(Stage::settings, "--merged needs a {} frame pattern for a sequence");
  } else if (is_pvd_input(o)) {  // a ParaView time series: frame i is the i-th DataSet
    const std::vector<PvdEntry> e = read_pvd(o.input);
    for (int64_t f = 0; f < int64_t(e.size()); ++f) {
      if (o.frames && (f < o.frames->first || f > o.frames->last || (f - o.frames->first) % o.frames->step)) continue;
      s.frames.push_back({f, e[size_t(f)].file});
      s.frame_times.push_back({f, e[size_t(f)].time});
    }
    if (s.frames.empty()) throw Error(Stage::settings, o.input + ": --frames selects none of its " +
                                                           std::to_string(e.size()) + " frames");
    s.pattern = true;  // a sequence: a bad frame is skipped (unless --strict)
    if (s.frames.size() > 1 && !o.merged.empty() && !is_frame_pattern(o.merged))
      throw Error(Stage::settings, "--merged needs a {} frame pattern for a sequence");
  } else {
    s.frames.push_back({o.frames ? o.frames->first : 0, o.input});
  }

  // Memory: the limit minus the fixed start-up cost is shared by the binning buffers (a
  // sixteenth of it, counted by capacity: larger buffers do not bin faster), the decoded-bin
  // cache and the bricks in flight (memory_plan.h). A frame that spilled at all is spilled
  // whole when binning ends, so every input too large for the buffers sits on one memory
  // plateau: peak RSS no longer grows with the particle count (bench/bench_ooc.sh).
  s.memory_limit = o.memory_limit ? o.memory_limit : default_memory_limit();
  if (s.memory_limit <= kFixedOverheadBytes + (8ull << 20))
    throw Error(Stage::settings, "--memory-limit " + format_size(s.memory_limit) +
                                     " is below the fixed start-up cost; use at least " +
                                     format_size(kFixedOverheadBytes + (64ull << 20)));
  s.usable_memory = s.memory_limit - kFixedOverheadBytes;
  s.spill.work_dir = o.work_dir.empty()
                         ? fs::path(o.outdir.string() + ".surfstream-work")
                         : o.work_dir / ("surfstream-work-" + std::to_string(getpid()));
  s.spill.buffer_budget = s.usable_memory / kBinBufferShare;
  s.spill.cache_budget = std::min<uint64_t>(64ull << 20, s.usable_memory / 8);
  s.spill.keep_work = o.keep_work;
  s.frame_step = o.frames ? o.frames->step : 1;
  if (o.temporal) {
    TemporalSettings t;
    t.alpha = temporal_alpha(o);
    t.beta = o.temporal_beta;
    t.gamma = o.temporal_gamma;
    t.bound = temporal_bound(o) * r;
    const bool fps = o.fps && *o.fps > 0;
    const bool neighbours = temporal_neighbours(o);
    t.predict = neighbours ? TemporalSettings::Predict::neighbours
                           : TemporalSettings::Predict::particle;
    t.radius = o.temporal_radius * r;
    // Neighbours mode measures displacements by id (exact); auto uses velocities only for the
    // particle filter.
    if (o.temporal_velocity == "input" || (o.temporal_velocity == "auto" && fps && !neighbours))
      t.input_dt = double(s.frame_step) / *o.fps;
    t.require_input = o.temporal_velocity == "input";
    s.temporal = t;
  }
  return s;
}

}  // namespace surfstream
