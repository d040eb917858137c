// brick_pipeline.h — the per-brick stages of one frame: gather → field → marching cubes → finish.
// Bricks run in a TBB parallel_pipeline with at most `max_in_flight` bricks alive (plus, with
// PipelineHooks::waiting_bricks, finished ones that freed their mesh); `emit` sees
// finished bricks serially in brick order, so output never depends on thread count. Every
// brick runs the same code path; node values are bit-identical wherever a node is computed.
#pragma once
#include <atomic>
#include <cstdint>
#include <functional>
#include <span>
#include <vector>

#include "engine/fields/field.h"
#include "engine/mesh/marching_cubes.h"
#include "engine/mesh/vertex_normals.h"
#include "engine/particle_bins.h"
#include "engine/node_stages/node_stage.h"
#include "engine/node_stages/solid_boundary.h"
#include "engine/pipeline/particle_pass.h"

namespace surfstream {

/// One brick's results, passed from the parallel stages to the serial emit stage.
struct BrickResult {
  size_t index = 0;          ///< position in BrickSource::bricks()
  Index3 brick{0, 0, 0};
  size_t particles = 0;      ///< particles gathered (own + halo)
  BrickMesh mesh;            ///< owned triangles, canonical order
  std::vector<uint8_t> payload;  ///< filled by `finish` (e.g. the encoded chunk)
  /// The mesh's counts as `finish` got it (BrickFeeder::finish records them): what the emit
  /// stage counts, so a `finish` that has written the chunk may free the mesh and payload
  /// instead of holding them while the brick waits for its turn to be emitted.
  size_t vertices = 0, triangles = 0;
};

/// A brick's final node values (after the node stages: exactly what marching cubes meshes).
/// Every lattice node is owned by exactly one brick: brick b owns the nodes
/// [first_cell(b), first_cell(b) + B) per axis (each node is the lower corner of one owned cell).
struct BrickNodes {
  NodeBox box;                  ///< nodes the values cover (the node box clipped to the reach
                                ///< of the gathered particles; nodes outside hold outside_value)
  std::span<const float> phi;   ///< box.count() values, x fastest
  NodeBox owned;                ///< the brick's owned nodes within box (inclusive, never empty)
};

struct PipelineHooks {
  /// Runs in parallel right after the node stages of a brick that has nodes (not called for
  /// bricks whose clipped box is empty: all their nodes hold outside_value). May be empty.
  std::function<void(const Index3& brick, const BrickNodes&)> nodes;
  /// Runs in parallel right after meshing, with the brick's gathered particles (global order),
  /// before `finish` (e.g. per-vertex particle quantities). May be empty.
  std::function<void(BrickResult&, const LatticeParticles&)> meshed;
  /// Asked in parallel after `meshed`, before `finish`: when it returns true, the thread's
  /// gather and field buffers are freed (their whole capacity) before `finish` runs, for a
  /// `finish` about to do other memory-heavy work (a mesh-smoothing group beside pass 1) that
  /// should not sit on top of them. They grow again with the thread's next brick. May be empty.
  std::function<bool(const BrickResult&)> release_scratch;
  /// Runs in parallel after meshing (e.g. encoding); may release the mesh and payload (the
  /// counts stay in BrickResult::vertices/triangles). May be empty.
  std::function<void(BrickResult&)> finish;
  /// Runs serially in brick order. May be empty.
  std::function<void(BrickResult&)> emit;
  /// Polled between bricks; returning true stops feeding new bricks.
  std::function<bool()> cancelled;
  /// Whether brick i should be skipped (e.g. already done when resuming). May be empty.
  std::function<bool(size_t)> skip;
  /// Distributed runs (may be empty): whether pass k of the per-particle pass computes bin i
  /// (run_particle_pass's compute_bin); the node reach the pass found here combined with the
  /// other processes' (their maximum, negative when any is unbounded), so every process gathers
  /// with the frame's halo; and whether pass 1 of run_bricks_smoothed skips brick i (no brick
  /// that is not skipped reads its raw mesh).
  std::function<bool(int, size_t)> particle_bin;
  std::function<double(double)> reduce_node_reach;
  std::function<bool(size_t)> skip_raw;
  /// Finished bricks that may wait for `emit` beyond max_in_flight: set only where `finish`
  /// frees the brick's mesh and payload (the reconstruct job's does), so a waiting brick holds
  /// a few bytes. Fast bricks then pass a slow one instead of idling behind it, while the
  /// bricks being computed stay ≤ the arena's threads ≤ max_in_flight (run_bricks applies it
  /// only then). Changes no output: emission stays serial in brick order.
  size_t waiting_bricks = 0;
};

/// The per-brick computation: a field, node-grid stages in order, then marching cubes.
/// plan.halo must be derive_halo(stages) (see below).
struct BrickStages {
  const FieldMethod* field = nullptr;
  std::vector<const NodeStage*> node_stages;
  MeshingSettings meshing;
  /// Per-vertex normals filled into BrickMesh::normals after marching cubes (vertex_normals.h):
  /// field = FieldMethod::vertex_normals (throws Error(Stage::mesh) if the method has none),
  /// grid = the node-grid gradient (needs one more node of halo; derive_halo adds it);
  /// area = nothing here: the mesh pass computes them at the final positions
  /// (MeshSmoothingSettings::area_normals, mesh_smoothing_pass.h).
  NormalMode normals = NormalMode::none;
  /// h_c of NormalMode::sph (world units, > 0 when used): the colour field's kernel support.
  double normal_support = 0.0;
  /// Extended Marching Cubes (sharp_features.h): θ_sharp in degrees, 0 = plain marching cubes.
  /// Hermite normals from the node grid; needs kSharpFeatureNodeHalo more nodes (derive_halo).
  double sharp_angle = 0.0;
  /// Hermite normals from the method's analytic gradient (FieldMethod::vertex_normals, batched
  /// per brick at the candidate cells' crossings; grid gradients where it is degenerate or the
  /// solid's extension changed the nodes) instead of the node grid's. Needs
  /// field->analytic_normals(); the gathered particles cover its support (the method's own
  /// halo: every crossing lies in the node box).
  bool sharp_analytic = false;
  /// A solid boundary (solid_boundary.h; its BoundaryExtension stage is the last node stage):
  /// meshed through march_cubes_sharp with the cut, wall faces dropped in open mode. May be null.
  const SolidBoundary* boundary = nullptr;
  /// World radius of the per-vertex particle queries run on the owned mesh (vertex attributes,
  /// vertex_attributes.h; weighted-smoothing counts): every particle within it of an owned
  /// vertex must be gathered. 0 = none.
  double vertex_query_radius = 0.0;
  /// World radius that hooks query on the gathered particles beyond vertex_query_radius (the
  /// vertex-attribute fallback's nearest-particle reach, weighted-smoothing counts): the
  /// per-frame halo (run_bricks) never drops below it. 0 = none.
  double min_particle_reach = 0.0;
};

/// The halo a set of stages needs: the field's particle reach (at least vertex_query_radius:
/// owned vertices lie on owned cells, inside the node box), the sum of node stencils, and
/// one node for NormalMode::grid (central differences at the owned edges' endpoints); for
/// NormalMode::sph a particle reach of at least 2·normal_support (the colour field at a
/// vertex within the owned cells reads particles within h_c, whose densities read h_c more).
/// Mesh smoothing adds nothing here: its reach is mesh, not field — mesh_ring_bricks
/// (mesh_smoothing.h), the brick neighbourhood whose raw meshes the second pass stitches
/// (run_bricks_smoothed, mesh_smoothing_pass.h). No field value is recomputed for it.
HaloSpec derive_halo(const BrickStages& stages);

/// Per-stage wall time summed over threads (seconds) and counts.
struct PipelineStats {
  double gather_s = 0, field_s = 0, mesh_s = 0, finish_s = 0, emit_s = 0;
  size_t bricks = 0, bricks_with_triangles = 0, max_in_flight = 0;
  size_t gathered_particles = 0, vertices = 0, triangles = 0;
  bool cancelled = false;
  ParticlePassStats particle_pass;  ///< the field's per-particle pass (none: all zero)
  /// The particle reach the bricks were gathered with (frame_halo(): ≤ plan.halo's).
  double particle_reach = 0.0;
};

/// The serial first stage every brick pipeline shares: hands out the next brick that is not
/// skipped, stops when cancelled (recording it), and counts bricks in flight (emit() in the
/// last stage) with their high-water mark.
class BrickFeeder {
 public:
  /// order: the positions in bricks, in the order next() hands them out (empty = ascending).
  /// count_computing: max_in_flight() counts the bricks between begin_compute() and
  /// finish() (run_bricks with waiting bricks) instead of those taken and not yet emitted.
  BrickFeeder(const std::vector<Index3>& bricks, const PipelineHooks& hooks,
              std::span<const size_t> order = {}, bool count_computing = false)
      : bricks_(bricks), hooks_(hooks), order_(order), count_computing_(count_computing) {}
  /// The next brick, or nullptr when done or cancelled.
  BrickResult* next();
  /// For stages that pick their own order (the mesh-smoothing pass's groups): whether brick i
  /// is skipped; whether to stop (polls hooks.cancelled, recording it); a result for brick i,
  /// counted in flight like next()'s.
  bool skipped(size_t i) const { return hooks_.skip && hooks_.skip(i); }
  bool poll_cancelled();
  BrickResult* take(size_t i);
  /// Records the mesh's counts in r, then runs hooks.finish (when set). Thread-safe.
  void finish(BrickResult& r);
  /// With count_computing: brick r's computation starts (counted in flight until finish()).
  void begin_compute();
  /// The serial last stage every brick pipeline shares: counts the brick into `stats` (from the
  /// counts finish() recorded), runs hooks.emit, frees the result and releases its slot.
  void emit(BrickResult* r, PipelineStats& stats);
  bool cancelled() const { return cancelled_; }
  size_t max_in_flight() const { return max_seen_.load(); }

 private:
  const std::vector<Index3>& bricks_;
  const PipelineHooks& hooks_;
  std::span<const size_t> order_;
  size_t next_ = 0;
  bool cancelled_ = false;
  bool count_computing_ = false;
  std::atomic<size_t> in_flight_{0}, max_seen_{0};
  void count_in();
};

/// The halo a frame's bricks are gathered with, given its per-particle pass: plan.halo, except
/// that when the pass bounded every particle's node footprint (pass.node_reach ≥ 0,
/// ParticleQuantity::node_reach) the particle reach is
///   min(plan.halo.particle_reach, max(pass.node_reach, vertex_query_radius,
///       2·normal_support for NormalMode::sph, min_particle_reach)):
/// the reach the frame's particles really have instead of the method's worst-case bound.
/// Derived from per-particle quantities (a maximum over the frame, independent of bricks and
/// threads); a particle it leaves out adds exactly +0 to every node of the brick, so the output
/// is bit-identical to plan.halo's.
HaloSpec frame_halo(const BrickPlan& plan, const BrickStages& stages,
                    const ParticlePassStats& pass);

/// Runs every brick of `source`. max_in_flight ≥ 1 bounds live BrickResults (the budget).
/// When the field has per-particle quantities, first runs their pass over the source's bins
/// (unless the source already holds them), with at most max_in_flight bins gathered at once;
/// the bricks are then gathered with frame_halo() (the brick list stays the source's).
/// order: a permutation of the brick positions to feed (and emit) them in; empty = ascending
/// (the mesh-smoothing pass feeds slabs along its longest axis, mesh_smoothing_pass.h). The
/// results never depend on it.
PipelineStats run_bricks(const BrickPlan& plan, const BrickStages& stages,
                         BrickSource& source, size_t max_in_flight,
                         const PipelineHooks& hooks, std::span<const size_t> order = {});

/// The field and mesh of one brick, outside the pipeline (tests, tools).
/// `nodes`, when given, sees the brick's final node values as PipelineHooks::nodes does.
void mesh_one_brick(const BrickPlan& plan, const BrickStages& stages,
                    const LatticeParticles& gathered, const Index3& brick, BrickMesh& out,
                    const std::function<void(const Index3&, const BrickNodes&)>& nodes = {});

}  // namespace surfstream
