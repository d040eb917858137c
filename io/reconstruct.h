// reconstruct.h — the `surfstream reconstruct` job: frames in, a Draco chunk cache out.
// Stages per frame: read + bin (spilled past the memory budget) → memory plan → bricks
// (gather → field → node stages → marching cubes) → mesh pass → encode → write chunks →
// complete the frame in the manifest (io/job/, docs/architecture.md). Every chunk of a frame
// shares one quantization grid (the sequence's when the domain is known).
#pragma once
#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/fields/field_factory.h"
#include "io/sequence.h"

namespace surfstream {

struct Box3 {
  std::array<double, 3> lo{0, 0, 0}, hi{0, 0, 0};
};

/// Every option of a reconstruction. Lengths are world units unless stated as multiples of r.
struct ReconstructOptions {
  std::string input;               ///< file, frame pattern ("f_{:04}.bgeo") or "scene:NAME[:N]"
  std::filesystem::path outdir;    ///< the cache directory
  std::string input_format;        ///< overrides detection ("" = detect)
  std::string npz_key;             ///< --npz-key: the .npz member with the positions ("" = by name)
  std::string h5_path;             ///< --h5-path: HDF5 group or N×3 dataset ("" = every Step#N)
  std::optional<FrameRange> frames;///< required for patterns
  bool strict = false;             ///< a missing/unreadable frame of a sequence is fatal
  double particle_radius = 0;      ///< r, world units, > 0 (required)
  std::string method = "zb05";     ///< field method
  double kernel_radius = 4.0;      ///< support R in multiples of r (splashsurf -l 2 == 4)
  double cell_size = 0.5;          ///< Δx in multiples of r
  std::optional<double> iso;       ///< iso value; default per method (zb05/ssp07: 0, sph: 0.6)
  /// Method-specific options (ssp07 thresholds, anisotropic parameters; field_factory.h). Its
  /// method / particle_radius / kernel_radius / iso are taken from the fields above.
  FieldOptions method_options;
  int brick_cells = 0;             ///< B; 0 = default (kDefaultBrickCells)
  int grid_smoothing = 0;          ///< passes of node-grid smoothing before meshing
  std::string grid_smoothing_mode = "gaussian";  ///< box | gaussian | min
  int pde_smoothing = 0;           ///< Foster–Fedkiw reinitialisation iterations
  std::string pde_sign = "peng";   ///< classic | peng
  /// none | field | area (area-weighted face normals, final positions) | grid (node-grid
  /// gradient at the vertex) | sph
  std::string normals = "none";
  int normal_smoothing = 0;        ///< normal smoothing iterations K (0 = off), 0..1000
  double sharp_features = 0;       ///< Extended MC feature angle θ_sharp in degrees (0 = off)
  std::string sharp_gradients = "grid";  ///< Hermite normals: grid | field (analytic gradient)
  std::string boundary;            ///< solid boundary "box:x0,y0,z0,x1,y1,z1" (fluid inside)
  std::string boundary_vdb;        ///< solid boundary: OpenVDB level set (negative in solid)
  std::string boundary_mode = "closed";  ///< closed (keep wall faces) | open (drop them)
  int lod = 0;                     ///< coarser levels of detail per chunk (0 = off), 0..8
  /// --lod-region R: levels 1..lod merged per R×R×R bricks (1 = per brick), 1, 2, 4 or 8
  int lod_region = 1;
  int mesh_smoothing = 0;          ///< mesh smoothing iterations N (0 = off), 0..1000
  std::string mesh_smoothing_method = "laplacian";  ///< laplacian | taubin | weighted | chebyshev
  /// Constrained smoothing (constrained_smoothing.h): N mesh-smoothing steps (method above),
  /// each followed by the projection into the particles' envelope band (0 = off), 0..1000;
  /// excludes mesh_smoothing.
  int constrained_smoothing = 0;
  double envelope_inner = 0.5;     ///< r_in in multiples of r, [0, envelope_outer)
  double envelope_outer = 2.0;     ///< r_out in multiples of r, (envelope_inner, 8]
  /// The two-level smoother's coarse stage (coarse_fit.h): the largest fit radius in multiples
  /// of r (0 = off; 32 measured), with mesh or constrained smoothing.
  double coarse_fit = 0.0;
  /// Particle attributes interpolated onto the vertices and stored in the chunks
  /// (vertex_attributes.h): any of "velocity", "density" (each at most once). Empty = none.
  std::vector<std::string> attributes;
  int threads = 0;                 ///< 0 = all cores
  std::array<double, 3> anchor{0, 0, 0};  ///< world position of lattice node (0,0,0)
  std::optional<Box3> clip_box;    ///< particles outside are dropped and counted
  std::optional<Box3> domain;      ///< quantization box for the whole sequence
  bool drop_invalid = false;       ///< skip NaN/Inf particles instead of failing
  bool overwrite = false;          ///< replace an existing cache in outdir
  bool resume = false;             ///< continue an interrupted run / extend a sequence
  /// --temporal / spray hysteresis: let a range that starts after the sequence's start (no
  /// state of the frame before it) start fresh instead of refusing (false)
  bool fresh_state = false;
  std::string merged;              ///< also write the welded mesh (.ply/.obj; may hold {})
  /// Also write the field's narrow band as an OpenVDB level set (formats/vdb_field_writer.h;
  /// may hold {} per frame, required for a sequence). Resuming an interrupted frame with it
  /// recomputes all of the frame's bricks (the grid needs every brick's field).
  std::string field_vdb;
  /// Spray extraction (engine/spray_classification.h): "" off, "remove" (spray particles leave
  /// the surface's field and become point chunks), "keep" (point chunks, the field keeps them).
  std::string spray;
  uint32_t spray_min_cluster = 0;  ///< clusters with fewer particles are spray; 0 = default
  double spray_link = 0;           ///< link distance, multiples of r; 0 = the kernel support
  /// A particle's class changes only after the other class held K consecutive frames (by id;
  /// 1 = off). Needs ids; carried in OUTDIR/state (section "spray").
  uint32_t spray_hysteresis = 2;
  /// With hysteresis, spray rejoins the fluid only when attached at this shorter link (multiples
  /// of r, ≤ --spray-link; 0 = kDefaultSprayRejoinLink, at most the link).
  double spray_rejoin_link = 0;
  std::string stats_json;          ///< write machine-readable stats here
  bool quiet = false;              ///< no progress line
  std::optional<std::string> units, up_axis;
  std::optional<double> fps;
  uint64_t memory_limit = 0;        ///< bytes; 0 = default_memory_limit() (memory_budget.h)
  std::filesystem::path work_dir;  ///< spill directory ("" = next to outdir)
  bool keep_work = false;          ///< keep spill files after the run
  /// --temporal: per-particle position filtering by id across frames (temporal_filter.h);
  /// needs ids. Carried in OUTDIR/state/ (carried_state.h).
  bool temporal = false;
  /// weight of the measured position, (0, 1]; unset: 0.03 (neighbours), 0.35 (particle)
  std::optional<double> temporal_alpha;
  double temporal_beta = 0.05;     ///< weight of the velocity (trend) correction, [0, 1)
  double temporal_gamma = 0;       ///< weight of the acceleration correction, [0, 1); 0 = off
  /// max |filtered − measured| position, multiples of r; unset: 1 (neighbours), 0.5 (particle)
  std::optional<double> temporal_bound;
  /// What predicts a particle's position: neighbours (the affine motion fitted to the
  /// neighbours' displacements) | particle (its own alpha-beta trend, or its input velocity)
  /// | auto (particle when --fps is given and the velocity is not "estimate", else neighbours)
  std::string temporal_predict = "auto";
  double temporal_radius = 10;     ///< neighbours: the fit's support radius, multiples of r
  /// What predicts a particle's next position: auto (input when the input has velocities and
  /// --fps is given, else estimate) | estimate (the trend of the filtered positions) | input
  /// (the velocity attribute, Δt = step / --fps; required)
  std::string temporal_velocity = "auto";
  /// --shard I/N | auto: run only shard I of N's bricks (io/job/shard.h); "" = all of them
  /// (under mpirun with more than one rank: the rank's shard).
  std::string shard;
  size_t block_particles = size_t(1) << 16;  ///< reader block size (64K fits in cache)
};

/// Default brick size (cells per edge), chosen by bench/brick_size.sh (docs/history.md).
inline constexpr int kDefaultBrickCells = 64;

struct ReconstructSummary {
  size_t frames_done = 0, frames_skipped = 0, frames_resumed = 0;
  uint64_t particles = 0, triangles = 0, vertices = 0, chunks = 0, bytes = 0;
  uint64_t spray_particles = 0, spray_points_written = 0, spray_merged = 0;  ///< --spray
  nlohmann::json stats;  ///< what --stats-json writes
};

/// Runs the job. Throws surfstream::Error (one-line message) on bad input or settings.
ReconstructSummary run_reconstruct(const ReconstructOptions& options);

/// Peak resident set size of this process in bytes.
uint64_t peak_rss_bytes();

}  // namespace surfstream
