// settings.h — a reconstruct job's settings, resolved once at the edge: the CLI's options (lengths
// in multiples of r, names of modes) become world units and enums here, every option is
// validated here with a one-line Error(Stage::settings), and the stages read this struct.
// Nothing downstream multiplies by r again (the field factory resolves its own FieldScale from
// the same FieldOptions, field_factory.h).
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "engine/fields/field_factory.h"
#include "engine/lattice.h"
#include "engine/mesh/mesh_smoothing.h"
#include "engine/mesh/vertex_normals.h"
#include "engine/node_stages/grid_smoothing.h"
#include "engine/node_stages/pde_reinit.h"
#include "engine/particles.h"
#include "engine/temporal_filter.h"
#include "io/reconstruct.h"
#include "io/spill_bins.h"

namespace surfstream {

struct JobSettings {
  double particle_radius = 0;  ///< r, world units
  /// R = kernel_radius · r, world units: the kernel support the SPH normals, the vertex
  /// attributes and the weighted smoothing's neighbour counts use.
  double support_radius = 0;
  Lattice lattice;  ///< anchor and Δx = cell_size · r
  int brick_cells = kDefaultBrickCells;
  FieldOptions field;                                   ///< the method and its options (make_field)
  std::optional<GridSmoothingSettings> grid_smoothing;  ///< first node stage (passes > 0)
  std::optional<PdeReinitSettings> pde_smoothing;       ///< second node stage (iterations > 0)
  NormalMode normals = NormalMode::none;
  double sharp_angle = 0;  ///< --sharp-features θ_sharp, degrees (0 = plain marching cubes)
  bool sharp_analytic = false;  ///< --sharp-gradients field: the method's analytic Hermite normals
  /// --boundary / --boundary-vdb (solid_boundary.h): the box (world units) or the VDB path,
  /// open mode, and the extension distance and depth (world units).
  struct Boundary {
    bool on = false;
    std::optional<std::array<double, 6>> box;
    std::string vdb;
    bool open = false;
    double extension = 0, depth = 0;
  } boundary;
  /// The mesh pass: position smoothing, area normals and normal smoothing.
  MeshSmoothingSettings mesh_smoothing;
  AttributeSet attributes;  ///< what --attributes carries onto the vertices (id unused)
  int lod = 0;              ///< --lod: coarser levels per chunk (engine/mesh/mesh_lod.h)
  int lod_region = 1;       ///< --lod-region: levels merged per R³ bricks (io/job/lod_regions.h)
  int threads = 1;          ///< worker threads (0 resolved to all cores)
  bool pattern = false;     ///< the input is a frame pattern
  std::vector<std::pair<int64_t, std::string>> frames;  ///< (index, path) to process
  std::vector<std::pair<int64_t, double>> frame_times;  ///< (index, time) of a .pvd's frames
  bool field_vdb = false;                               ///< --field-vdb asked for
  uint64_t memory_limit = 0;   ///< bytes (default_memory_limit() when not given)
  uint64_t usable_memory = 0;  ///< the limit minus the fixed start-up cost
  SpillSettings spill;         ///< work directory and the binning budgets
  /// --spray: classification on (link distance in world units), and whether spray leaves the
  /// surface's field.
  struct Spray {
    bool on = false;
    bool remove = true;
    double link = 0;           ///< world units
    uint32_t min_cluster = 0;  ///< N
    uint32_t hysteresis = 2;   ///< K (1: off)
    double rejoin_link = 0;    ///< L_in ≤ link, world units (== link: no spatial hysteresis)
  } spray;
  /// --temporal: the position filter's settings in world units (bound), none when off.
  std::optional<TemporalSettings> temporal;
  int64_t frame_step = 1;      ///< the frame range's step (a gap is a missing predecessor)
};

/// Default --spray-min-cluster (chosen on the shared dam break, docs/quality.md).
inline constexpr uint32_t kDefaultSprayMinCluster = 16;
/// Default --spray-rejoin-link, multiples of r (docs/quality.md): a spray particle rejoins when
/// it is in a cluster of N at 2.5 r, about touching distance (2 r) plus a margin.
inline constexpr double kDefaultSprayRejoinLink = 2.5;

/// Validates every option (Error(Stage::settings) or, for a missing output directory,
/// Error(Stage::output)) and resolves them.
JobSettings resolve_settings(const ReconstructOptions& options);

/// --temporal: whether the neighbours' motion predicts (--temporal-predict, auto resolved:
/// particle when --fps is given and --temporal-velocity is not estimate), and the alpha used.
bool temporal_neighbours(const ReconstructOptions& options);
double temporal_alpha(const ReconstructOptions& options);
double temporal_bound(const ReconstructOptions& options);  ///< multiples of r

/// The attributes --attributes names (AttributeSet::id is false).
AttributeSet requested_attributes(const ReconstructOptions& options);

}  // namespace surfstream
