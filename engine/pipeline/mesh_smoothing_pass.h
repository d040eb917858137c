// mesh_smoothing_pass.h — the second pass of a mesh-smoothed frame: per group of G³ bricks,
// stitch the raw meshes within mesh_ring_cells of the group, smooth (mesh_smoothing.h: Taubin
// 1995; Löschner et al. 2023), apply the collapse rule, compute area normals and normal
// smoothing, and hand each brick's own vertices (same keys, order and triangles) to the usual
// hooks. Field, grid and sph normals and vertex attributes come from pass 1 at the raw
// positions. Memory: raw meshes as brick_mesh_codec.h records (~12 B per vertex) counted
// against the budget, spilled through RecordSpill beyond it; the passes overlap in slabs along
// the longest brick axis. Cost: each group re-smooths its ring, work per vertex
// ∝ ((G·B + 2·ring)/(G·B))² · N. Runs with 0 iterations for normals only (needs_mesh_pass).
#pragma once
#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <span>
#include <vector>

#include "engine/mesh/brick_mesh_codec.h"
#include "engine/mesh/mesh_smoothing.h"
#include "engine/record_spill.h"
#include "engine/pipeline/brick_pipeline.h"

namespace surfstream {

/// Every brick's raw (unsmoothed) mesh of a frame, plus per-vertex neighbour counts for the
/// weighted method, indexed like BrickSource::bricks(), each kept as one brick_mesh_codec.h
/// record (~12 bytes per vertex). Records stay resident while resident_bytes() stays within
/// resident_budget; later ones go to `spill` (when given; without one everything stays
/// resident). The output does not depend on which records were spilled. put() is safe from
/// several threads for distinct indices; get() once the first pass is over.
class RawMeshStore {
 public:
  RawMeshStore(const Lattice& lattice, size_t bricks, uint64_t resident_budget = UINT64_MAX,
               RecordSpill* spill = nullptr);
  /// Stores brick i's mesh (and its counts: empty or one per vertex).
  void put(size_t i, const BrickMesh& mesh, std::span<const float> counts);
  /// Brick i's mesh and counts, decoded; `scratch` holds a spilled record while decoding.
  void get(size_t i, BrickMesh& mesh, std::vector<float>& counts,
           std::vector<uint8_t>& scratch) const;
  /// Only the part of brick i's mesh (and counts) that the cell box [lo, hi] keeps, appended to
  /// mesh and out_counts (append_brick_mesh_cut, brick_mesh_codec.h; normals when `normals`,
  /// counts when `counts`); returns its bits (normals, counts present). Nothing for an empty
  /// brick (returns 0).
  unsigned append_cut(size_t i, const Index3& lo, const Index3& hi, bool normals, bool counts,
                      BrickMesh& mesh, std::vector<float>& out_counts,
                      std::vector<uint8_t>& scratch, BrickMeshCutScratch& cut) const;
  /// Whether brick i's mesh has no triangle.
  bool empty(size_t i) const { return triangles_[i] == 0; }
  /// Brick i's vertex and triangle counts as put (a cut holds at most these).
  size_t vertex_count(size_t i) const { return vertices_[i]; }
  size_t triangle_count(size_t i) const { return triangles_[i]; }
  size_t size() const { return records_.size(); }
  /// Bytes brick i's decoded arrays take (the working-set estimate of the pass).
  uint64_t bytes(size_t i) const { return decoded_bytes_[i]; }
  /// Frees brick i's resident record once no reader needs it any more (a spilled record stays
  /// in the spill); get(i) must not be called afterwards. bytes(i) and empty(i) stay valid.
  void release(size_t i);
  /// Shrinks brick i's resident record to what the cell box [lo, hi] keeps (the cut of
  /// decode_brick_mesh_cut, re-encoded), once every later reader asks only for cuts inside that
  /// box: append_cut(i) with such a box then decodes the identical arrays (the cut of a cut by a
  /// smaller box is the cut by that box: triangles are kept one by one by their own keys, in
  /// stored order, and their vertices stay ascending). get(i) must not be called afterwards.
  /// Safe while other threads read brick i. A spilled or released record is left as it is.
  /// scratch: the decode's reused buffers.
  void trim(size_t i, const Index3& lo, const Index3& hi, BrickMeshCutScratch& scratch);
  /// Encoded bytes held in memory (what counts against the budget), and spilled.
  uint64_t resident_bytes() const { return resident_.load(); }
  /// The most encoded bytes ever held in memory at once, and all records' encoded bytes.
  uint64_t peak_resident_bytes() const { return peak_.load(); }
  uint64_t total_bytes() const { return total_.load(); }
  uint64_t spilled_bytes() const { return spilled_.load(); }
  size_t spilled_records() const { return spilled_records_.load(); }

 private:
  using Record = std::shared_ptr<const std::vector<uint8_t>>;
  /// Brick i's encoded record: resident (`hold` keeps it alive while it is read, as trim may
  /// replace it meanwhile) or read into `scratch` when spilled; empty when it has no mesh.
  std::span<const uint8_t> record(size_t i, std::vector<uint8_t>& scratch, Record& hold) const;

  Lattice lattice_;
  uint64_t resident_budget_;
  RecordSpill* spill_;
  std::vector<Record> records_;  // null when spilled (or no mesh); replaced under records_m_
  mutable std::mutex records_m_;
  std::vector<uint8_t> on_disk_;
  std::vector<uint64_t> decoded_bytes_;
  std::vector<size_t> vertices_, triangles_;
  std::vector<uint8_t> released_;
  std::atomic<uint64_t> resident_{0}, spilled_{0}, peak_{0}, total_{0};
  std::atomic<size_t> spilled_records_{0};
};

struct MeshSmoothingPassStats {
  PipelineStats pipeline;      ///< mesh_s = stitch + smooth + collapse CPU time
  size_t reverted = 0;         ///< owned vertices sent back to raw by the collapse rule
  size_t max_local_vertices = 0;
};

/// Bricks per axis of the pass's work unit: a group of G³ bricks (the cube [G·g, G·g + G) of
/// brick indices) stitches and smooths its neighbourhood once, so the redundant ring around it
/// shrinks relative to the work from ((B + 2·ring)/B)² to ((G·B + 2·ring)/(G·B))².
/// G = clamp(ceil(4·mesh_ring_cells / B), 2, 4) (1 when the pass is off): at least 2 because a
/// group decodes its whole (G + 2)³ brick neighbourhood, 27 decodes per brick at G = 1.
/// The fewest instructions for run_mesh_smoothing_pass; run_bricks_smoothed, whose passes
/// overlap, uses G = 1 for the smaller peak memory (see there).
int64_t smoothing_group_bricks(const MeshSmoothingSettings& s, int brick_cells);

/// Working bytes one group of the pass may need at most: its stitched neighbourhood with the
/// adjacency, double positions and masks (~5× the neighbourhood's raw bytes) plus its output,
/// and with constrained smoothing its particles and candidates (~3× more).
uint64_t smoothing_pass_bytes_per_group(const BrickPlan& plan, const MeshSmoothingSettings& s,
                                        const std::vector<Index3>& bricks,
                                        const RawMeshStore& store, int64_t group_bricks);

/// Runs the pass over `bricks` (ascending by pack_index3, as BrickSource::bricks()) in groups
/// of group_bricks³ bricks, with at most max_in_flight groups alive. hooks.finish runs in
/// parallel and hooks.emit serially (in group order, bricks ascending within a group) on
/// BrickResults whose mesh is the brick's smoothed owned mesh; skip and cancelled as in
/// run_bricks; `meshed` is not called. q: the frame's quantization (collapse rule). The output
/// is the same for every group_bricks. particles: the frame's particles, read by constrained
/// smoothing (constrained_smoothing.h; required then, else unused).
MeshSmoothingPassStats run_mesh_smoothing_pass(const BrickPlan& plan,
                                               const MeshSmoothingSettings& s,
                                               const Quantization& q,
                                               const std::vector<Index3>& bricks,
                                               const RawMeshStore& store, size_t max_in_flight,
                                               const PipelineHooks& hooks,
                                               int64_t group_bricks = 1,
                                               const BrickSource* particles = nullptr);

struct SmoothedRunStats {
  PipelineStats pipeline;          ///< pass 1 gather/field/mesh, pass 2 counts/finish/emit;
                                   ///< mesh_s = pass 1 marching cubes + pass 2 smoothing
  double smooth_s = 0;             ///< pass 2 stitch + smooth + collapse CPU seconds
  double first_pass_wall_s = 0, second_pass_wall_s = 0;
  double second_pass_smooth_s = 0;  ///< smooth_s of the groups run after pass 1 (in parallel)
  size_t groups = 0, second_pass_groups = 0;  ///< groups smoothed; those run after pass 1
  size_t reverted = 0;             ///< owned vertices the collapse rule sent back to raw
  size_t second_in_flight = 0;     ///< groups in flight allowed in pass 2
  int64_t group_bricks = 1;        ///< G: pass 2 works on groups of G³ bricks
  size_t max_local_vertices = 0;   ///< largest stitched neighbourhood
  uint64_t store_bytes = 0;        ///< RawMeshStore resident (encoded) bytes at their peak
  uint64_t store_total_bytes = 0;  ///< all raw meshes' encoded bytes (what pass 1 produced)
  uint64_t store_spilled_bytes = 0;  ///< RawMeshStore bytes written to `spill`
  size_t store_spilled_records = 0;
  uint64_t pass_bytes_per_group = 0;  ///< working bytes of one group in flight
};

/// Both passes of a smoothed frame: run_bricks over `source` keeping each raw mesh (and, for
/// the weighted method, the neighbour counts with radius count_radius, world units, at its
/// vertices) in a RawMeshStore, and the mesh pass (as run_mesh_smoothing_pass, on single
/// bricks: G = 1, the smallest working set) with `hooks` (finish, emit, skip; skip_raw, particle_bin
/// and reduce_node_reach apply to pass 1; cancelled is polled in both
/// passes; meshed runs in pass 1 on the raw mesh, before it is stored, so what it adds to the
/// mesh, e.g. attributes, is kept through pass 2).
/// The passes overlap: pass 1 feeds its bricks in slabs along the axis with the most bricks
/// (one brick layer after the other), a group is smoothed as soon as every brick layer within
/// its mesh ring is meshed (by the thread that finished the last of them, at most one group at
/// a time while pass 1 runs; its thread first frees its gather and field buffers), a brick's
/// raw mesh is trimmed to what the later layers' groups cut from it once the groups of its own
/// and earlier layers around it are done, and freed once all around it are, so the store holds
/// a window of a few layers instead of the frame.
/// No group is started beside pass 1 once every brick is meshed: the groups left then (those
/// of the last brick layers, which all become ready with the last brick) run in parallel after
/// pass 1, at most max_in_flight, fewer when
/// budget_bytes − store bytes cannot hold them (never fewer than one). Groups are emitted in the
/// order they finish (hooks.emit runs serially, under a lock). The store keeps at most
/// store_budget encoded bytes resident and spills the rest to `spill` (when given);
/// budget_bytes counts its resident part. between_passes (may be empty) runs once pass 1 is
/// over, e.g. to free the particles (pass 2 gathers only for constrained smoothing: keep them
/// then). The output does not depend on any
/// of this: every group's vertices are exact.
SmoothedRunStats run_bricks_smoothed(const BrickPlan& plan, const BrickStages& stages,
                                     BrickSource& source, const MeshSmoothingSettings& s,
                                     double count_radius, const Quantization& q,
                                     size_t max_in_flight, uint64_t budget_bytes,
                                     const PipelineHooks& hooks,
                                     uint64_t store_budget = UINT64_MAX,
                                     RecordSpill* spill = nullptr,
                                     const std::function<void()>& between_passes = {});

/// One brick of the pass, outside the pipeline (tests): out = brick i's smoothed owned mesh.
/// Returns the number of owned vertices the collapse rule reverted.
size_t smooth_one_brick(const BrickPlan& plan, const MeshSmoothingSettings& s,
                        const Quantization& q, const std::vector<Index3>& bricks,
                        const RawMeshStore& store, size_t i, BrickMesh& out,
                        size_t* local_vertices = nullptr,
                        const BrickSource* particles = nullptr);

}  // namespace surfstream
