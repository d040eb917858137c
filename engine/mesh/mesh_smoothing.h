// mesh_smoothing.h — umbrella (Laplacian), Taubin λ|μ and neighbour-weighted vertex smoothing of
// an edge-keyed triangle mesh, plus the seam-safe quantization collapse rule applied afterwards.
// Taubin 1995 (λ|μ signal processing smoothing); Löschner, Böttcher, Jeske, Bender 2023
// (splashsurf: weight = smoothstep(min(n/13, 1)) from the SPH-interpolated neighbour count);
// a twiced (Tukey) Chebyshev semi-iteration low-pass (Golub & Varga 1961) of the same operator.
// Limits: Jacobi iterations, so a vertex's result depends only on its N-ring and is bit-identical
// in any local mesh that holds that ring; displacement is clamped to a box of
// max_displacement_cells·Δx per axis around the marching-cubes position. Cost: O(N·E) per call.
#pragma once
#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "engine/lattice.h"
#include "engine/mesh/brick_mesh.h"
#include "engine/mesh/coarse_fit.h"
#include "engine/mesh/constrained_smoothing.h"
#include "engine/mesh/vertex_adjacency.h"
#include "engine/particles.h"
#include "engine/quantization.h"

namespace surfstream {

enum class MeshSmoothingMethod {
  laplacian,  ///< x ← (1−λ)x + λ·mean(1-ring); shrinks
  taubin,     ///< alternating λ then μ steps (λ > 0 > μ, |μ| > λ); preserves volume to first order
  weighted,   ///< laplacian with per-vertex λ·smoothstep(min(n_i/normalization, 1))
  /// Twiced Chebyshev low-pass of the umbrella operator: q = 2p − p², p the degree-N/2
  /// Chebyshev polynomial damping the band [k_c, 2] to kChebyshevDamping (N/2 steps, then N/2
  /// more on 2x − p(x)); reaches ~N/2 rings' wavelengths without Laplacian shrinkage
  /// (1 − q ~ k², not k). With constrained smoothing only the second half is projected.
  chebyshev,
};

/// chebyshev's per-vertex weight smoothstep(clamp((n − zero)/ramp, 0, 1)) of the weighted
/// neighbour count n: a vertex with n ≤ zero (a droplet of one or two particles) does not move.
constexpr double kChebyshevCountZero = 2.0;
constexpr double kChebyshevCountRamp = 4.0;
/// δ: the damping of the Chebyshev polynomial over its stop band [k_c, 2].
constexpr double kChebyshevDamping = 0.1;
/// k_c of a degree-n Chebyshev pass: the smallest umbrella eigenvalue (of I − mean(1-ring))
/// damped to kChebyshevDamping, T_n((2 + k_c)/(2 − k_c)) ≈ 1/δ.
double chebyshev_cutoff(int degree);

struct MeshSmoothingSettings {
  /// N: Jacobi steps (for taubin each step alternates λ, μ, λ, …, so an even N gives whole λ|μ
  /// pairs). 0 = off. Range 0..1000.
  int iterations = 0;
  MeshSmoothingMethod method = MeshSmoothingMethod::laplacian;
  /// λ, the umbrella weight of laplacian/weighted steps and of Taubin's shrinking step. (0, 1].
  double lambda = 0.5;
  /// μ, Taubin's inflating step, negative with |μ| > λ. Taubin's pass band k = 1/λ + 1/μ ≈ 0.11.
  double mu = -0.53;
  /// The weighted neighbour count at which a vertex gets the full weight λ (splashsurf: 13).
  double count_normalization = 13.0;
  /// A smoothed vertex stays within this many cells Δx of its marching-cubes position, per axis
  /// (the clamp bounds which vertices can collide in the collapse rule). (0, 8].
  double max_displacement_cells = 1.0;
  /// The pass computes area-weighted normals (vertex_normals.h, NormalMode::area) at the final
  /// positions of the owned vertices, replacing the pass-1 normals.
  bool area_normals = false;
  /// Constrained smoothing (constrained_smoothing.h, Williams 2008): when envelope_outer > 0,
  /// every step ends by clamping each moving vertex to its displacement box and projecting it
  /// into the band envelope_inner ≤ distance to the nearest particle centre ≤ envelope_outer
  /// (world units; the pass gathers the particles). 0 = off; else 0 ≤ inner < outer.
  double envelope_inner = 0.0;
  double envelope_outer = 0.0;
  /// K: normal-smoothing Jacobi steps (smooth_normals, vertex_normals.h) applied to the final
  /// normals, whatever their source. 0 = off. Range 0..1000.
  int normal_smoothing = 0;
  /// The coarse stage of the two-level smoother (coarse_fit.h, lattice units): when on (and
  /// iterations > 0), every moving vertex starts from its raw position plus the trilinear blend
  /// of its coarse cells' offsets to their fitted spheres, then takes the N steps.
  CoarseFitSettings coarse;
};

/// Whether the method reads the weighted neighbour counts (weighted, chebyshev).
bool uses_neighbor_counts(const MeshSmoothingSettings& s);

/// Whether the second (mesh) pass has anything to do: position smoothing, area normals or
/// normal smoothing.
bool needs_mesh_pass(const MeshSmoothingSettings& s);

/// Mesh-ring reach: how many cells of raw mesh around a brick's owned cells a brick must see so
/// that every owned vertex gets its exact final position and normal. With N smoothing steps:
/// the vertices whose final positions are needed (the owned ones, and with area normals the
/// vertices within P = K + 1 rings of them, K = normal_smoothing: K smoothing steps read K
/// rings of area normals, each reading its 1-ring's positions) must be decided by the collapse
/// rule, whose candidates lie within M = ceil(2·max_displacement_cells) + 1 cells of them, and
/// those candidates' N-ring results need N + 1 more: N + M + 1 + P. Normal smoothing alone
/// reads K rings of normals and the triangles around K − 1 rings: K + 1. Without position
/// smoothing the positions are the raw ones: max(P, K) + 1. A ring reaches at most one cell.
/// This is NOT field halo: it is the brick neighbourhood of the smoothing pass (no field values).
int64_t mesh_ring_cells(const MeshSmoothingSettings& s);
/// P above: the rings around the owned vertices whose final positions are needed (0 without
/// area normals).
int64_t exact_position_rings(const MeshSmoothingSettings& s);
/// M + P above: the cells around the owned vertices whose smoothed positions must be exact.
int64_t collapse_margin_cells(const MeshSmoothingSettings& s);
/// Bricks (per axis) of raw mesh the smoothing pass gathers: ceil(mesh_ring_cells / B).
int64_t mesh_ring_bricks(const MeshSmoothingSettings& s, int brick_cells);
/// Whether the coarse stage runs (coarse.on() and iterations > 0).
bool coarse_fit_on(const MeshSmoothingSettings& s);
/// Lattice cells around a brick's owned cells whose coarse-cell sums its offsets read: the
/// moving vertices (M + N rings, M as in mesh_ring_cells) plus coarse_fit_reach_cells. 0 = off.
int64_t coarse_ring_cells(const MeshSmoothingSettings& s);
/// Bricks (per axis) whose pass-1 output (raw mesh or coarse sums) a brick's pass 2 reads:
/// max(mesh_ring_bricks, ceil(coarse_ring_cells / B)).
int64_t mesh_pass_reach_bricks(const MeshSmoothingSettings& s, int brick_cells);

/// A mesh stitched from several bricks' raw meshes: the union of vertices by key (ascending),
/// triangles concatenated. neighbor_counts: empty or one value per vertex.
struct LocalMesh {
  std::vector<uint64_t> keys;
  std::vector<float> positions;        ///< 3 per vertex, raw (marching-cubes) world positions
  std::vector<float> neighbor_counts;  ///< n_i per vertex (weighted only), else empty
  std::vector<float> normals;          ///< empty, or 3 per vertex (the raw meshes' normals)
  std::vector<uint32_t> triangles;
};

/// Weighted neighbour count n_i = Σ_j max(0, 1 − |v_i − x_j|²/R²) at each vertex, summed in
/// double over the particles in their given (global) order. positions are world units,
/// particles lattice-relative (lattice.h); radius R > 0 in world units. out: one per vertex.
void weighted_neighbor_counts(const Lattice& lattice, const LatticeParticles& particles,
                              double radius, std::span<const float> positions,
                              std::vector<float>& out);

/// Cut meshes of several bricks appended one after the other (append_brick_mesh_cut,
/// brick_mesh_codec.h): part p holds the vertices [begin[p], begin[p + 1]), keys ascending
/// within a part, every vertex used by a triangle; triangles index the appended vertices.
struct MeshParts {
  BrickMesh mesh;              ///< keys, positions, normals (empty or 3 per vertex), triangles
  std::vector<float> counts;   ///< empty or one per vertex
  std::vector<uint32_t> begin{0};  ///< part offsets into the vertices (parts + 1)
};
/// Stitches the parts by edge key into `out` (cleared): keys ascending, each vertex's data from
/// the first part holding its key (vertices with the same key carry the same position: raw
/// meshes are bit-identical on seams), triangles in part order, renumbered; one k-way merge of
/// the parts' key runs. out.normals when with_normals (parts.mesh.normals then holds 3 per
/// vertex), out.neighbor_counts when with_counts (parts.counts one per vertex).
void stitch_mesh_parts(const MeshParts& parts, bool with_normals, bool with_counts, LocalMesh& out);

/// Smooths mesh.positions with N Jacobi steps. Only vertices flagged in `target` (one byte per
/// vertex; empty = all) are guaranteed exact, i.e. equal to a smoothing of the whole global
/// mesh: the caller must make sure `mesh` holds every triangle incident to vertices within
/// N − 1 rings of a target. Neighbours are visited in ascending key order; sums in double.
/// out: 3 floats per vertex (positions of non-targets are unspecified), clamped to the
/// displacement box. dx: the lattice cell size (world units) for the clamp.
void smooth_mesh(const LocalMesh& mesh, const MeshSmoothingSettings& s, double dx,
                 std::span<const uint8_t> target, std::vector<float>& out);
/// Reusable buffers of smooth_mesh (keeps their capacity between calls).
struct MeshSmoothingWorkspace {
  VertexRings rings;
  VertexLists incident;
  std::vector<uint32_t> local, first, nbr;
  std::vector<double> a, b, c, weight;  ///< c: chebyshev's third buffer
  /// Constrained smoothing: the particles near the moving vertices (set by the caller when
  /// constrained_smoothing(s); must hold every moving vertex's candidates), the per-vertex
  /// candidates and the raw positions of the compact copy.
  const EnvelopeParticles* envelope = nullptr;
  EnvelopeState envelope_state;
  std::vector<double> raw;
  /// The coarse stage's offsets (world units, 3 per vertex of the mesh; set by the caller when
  /// coarse_fit_on(s), else null or empty): added to the raw positions the steps start from.
  const std::vector<double>* offsets = nullptr;
};
/// The same with the mesh's 1-ring adjacency already built (build_vertex_neighbours of
/// mesh.triangles, vertex_adjacency.h) and a workspace. The N steps run on a compact copy of
/// the vertices within N rings of the targets (three doubles each, two buffers), numbered in
/// ring order; step t updates only those within N − t rings. release_adjacency: `adjacency` is
/// freed (left empty) once that copy's neighbour lists are built, before the position buffers
/// are allocated (lower peak memory for a caller that does not need it afterwards).
void smooth_mesh(const LocalMesh& mesh, VertexLists& adjacency, const MeshSmoothingSettings& s,
                 double dx, std::span<const uint8_t> target, std::vector<float>& out,
                 MeshSmoothingWorkspace& ws, bool release_adjacency = false);

/// The same as smooth_mesh with build_vertex_neighbours(mesh.triangles) (bit for bit), without
/// building the adjacency of the whole mesh: the 1-ring of a vertex is taken from its incident
/// triangles only when the breadth-first search reaches it within N − 1 rings of the targets
/// (the vertices that move), straight into the compact copy. For a caller that needs no
/// adjacency afterwards. release_triangles: mesh.triangles is freed (left empty) once the
/// neighbour lists are built, before the position buffers are allocated.
void smooth_mesh_from_triangles(LocalMesh& mesh, const MeshSmoothingSettings& s, double dx,
                                std::span<const uint8_t> target, std::vector<float>& out,
                                MeshSmoothingWorkspace& ws, bool release_triangles = false);

/// Draco's quantized integer of a coordinate: floor((x − origin)·((2^bits − 1)/range) + 0.5)
/// evaluated in float exactly as draco::Quantizer does.
int32_t draco_quantize(const Quantization& q, int axis, float x);

/// The collapse rule, applied after smoothing so that no two distinct vertices decode to the
/// same point (welding by exact position would merge them): vertex v keeps its smoothed
/// position s(v) when (a) no other vertex's raw position quantizes with s(v), and (b) v has the
/// smallest key among the `candidate` vertices satisfying (a) whose s quantizes with s(v);
/// otherwise it goes back to its raw position (one round, no cascades). Raw positions never quantize together (marching_cubes.h ε), so the
/// result is collision-free, and the decision reads only vertices within 2·max_displacement of
/// v. For `decide` vertices (one byte per vertex, non-zero; empty = all) writes the final
/// position into out (3 floats per vertex, initialised from smoothed). candidate: one byte per
/// vertex (empty = all) marking vertices whose smoothed position is exact. Returns the number
/// reverted among the vertices with decide 1 (all when decide is empty; 2 = decide, don't
/// count).
size_t resolve_quantization_collisions(const LocalMesh& mesh, std::span<const float> smoothed,
                                       const Quantization& q, std::span<const uint8_t> candidate,
                                       std::span<const uint8_t> decide, std::vector<float>& out);
/// Reusable buffers of resolve_quantization_collisions (grid points: one per candidate).
struct CollisionWorkspace {
  std::vector<std::array<int32_t, 3>> raw_keys, smooth_keys;
  std::vector<uint32_t> raw_values, smooth_values;
};
/// The same with a workspace. Raw positions are read from the candidates only, so the
/// candidates must include every vertex within 2·max_displacement (+ two grid steps) of every
/// decided vertex (the pass's target set does; empty = all does).
size_t resolve_quantization_collisions(const LocalMesh& mesh, std::span<const float> smoothed,
                                       const Quantization& q, std::span<const uint8_t> candidate,
                                       std::span<const uint8_t> decide, std::vector<float>& out,
                                       CollisionWorkspace& ws);

}  // namespace surfstream
