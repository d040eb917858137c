// vertex_normals.h — per-vertex unit normals of a brick's mesh, so that a vertex on a brick seam
// gets bit-identical normals in every brick that emits it (NormalMode, --normals):
//   field  the method's analytic gradient (FieldMethod::vertex_normals; zb05), unsmoothed field;
//   grid   central differences of the final node grid at the vertex's edge endpoints (1 node halo);
//   area   area-weighted face normals at the final positions (the mesh pass computes them);
//   sph    −∇c/|∇c| of the SPH colour field with support h_c (particle reach 2·h_c).
// Every normal points outward (towards larger φ); a degenerate gradient becomes the vertex's
// edge axis towards the outside endpoint. Sums run in the global particle order, in double.
// Cost: O(candidates) per vertex (field, sph), O(1) per vertex (grid), O(incident triangles)
// (area). Definitions in full: docs/methods.md.
#pragma once
#include <span>
#include <vector>

#include "engine/brick_plan.h"
#include "engine/mesh/brick_mesh.h"
#include "engine/mesh/vertex_adjacency.h"
#include "engine/particles.h"

namespace surfstream {

enum class NormalMode { none, field, grid, sph, area };

/// Fills mesh.normals from the node grid `phi` over `box` (x fastest; nodes outside read as
/// `outside`). Each vertex's edge endpoints must lie at least one node inside `box`.
void grid_gradient_normals(const Lattice& lattice, const NodeBox& box,
                           std::span<const float> phi, float iso, float outside, BrickMesh& mesh);

/// Replaces degenerate entries of mesh.normals (zero, non-finite) by the oriented edge axis and
/// normalises the rest in place. `phi` over `box` as for grid_gradient_normals.
void fix_degenerate_normals(const NodeBox& box, std::span<const float> phi, float iso,
                            BrickMesh& mesh);

/// The SPH colour-field normal −∇c/|∇c| at each world position (see sph above): c(x) =
/// Σ_j P(|x − x_j|/h_c)/ρ̂_j with ρ̂_j = Σ_k P(|x_j − x_k|/h_c) (sph_kernel.h), neighbours in
/// ascending index (= global) order, sums in double. `particles` must hold every particle
/// within 2 h_c of each position. Writes unit vectors, or (0,0,0) where ∇c vanishes.
void sph_gradient_normals(const Lattice& lattice, const LatticeParticles& particles, double h_c,
                          std::span<const float> world_positions, std::span<float> normals);

/// Area-weighted vertex normals n_v = normalise(Σ_t (p1 − p0) × (p2 − p0)) over the triangles
/// t incident to v (tris: build_vertex_triangles of `triangles`), for the vertices flagged in
/// `want` (one byte per vertex; empty = all; others untouched). Each triangle is rotated so
/// that its smallest vertex index comes first (orientation kept) and the triangles of a vertex
/// are summed in ascending order of their rotated index triples, in double from the float
/// positions. With vertex indices ascending by global edge key (BrickMesh, LocalMesh), that
/// order — and so the result — is the same in every mesh that holds v's triangles. Where the
/// sum is zero or not finite, the same sum over `fallback` positions (e.g. the raw
/// marching-cubes ones; may be empty) is used, and where that fails too, the unit vector +z.
void area_weighted_normals(std::span<const float> positions, std::span<const uint32_t> triangles,
                           const VertexLists& tris, std::span<const uint8_t> want,
                           std::span<const float> fallback, std::span<float> normals);

/// Normal smoothing: `iterations` Jacobi steps n_v ← normalise(n_v + Σ_{w ∈ N(v)} n_w) (uniform
/// weights over the closed 1-ring: v and its distinct neighbours, ascending; sums in double; a
/// zero or non-finite sum keeps n_v). Only vertices flagged in `target` (empty = all) are
/// exact: they need the normals of every vertex within `iterations` rings and the adjacency of
/// those within iterations − 1 rings. Writes the targets' normals (3 floats per vertex, in place).
void smooth_normals(const VertexLists& nbr, int iterations, std::span<const uint8_t> target,
                    std::span<float> normals);

}  // namespace surfstream
