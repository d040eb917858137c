// vertex_normals.h — per-vertex unit normals of a brick's mesh, computed so that a vertex on a
// brick seam gets bit-identical normals in every brick that emits it.
//
// NormalMode (BrickStages::normals; CLI --normals):
//   none   no normals (BrickMesh::normals stays empty).
//   field  the field method's analytic gradient at the vertex (FieldMethod::vertex_normals);
//          for ZB05, ∇φ = (I − J)ᵀ u (methods.md §1–2), from the brick's gathered particles in
//          the global order. It is the gradient of the *unsmoothed* field: node stages do not
//          change it. Methods without an analytic gradient make the pipeline throw.
//   grid   (--normals grid) central-difference gradient of the final node grid (after the
//          node stages) at the two endpoints of the vertex's lattice edge, linearly
//          interpolated at the vertex's edge parameter. Needs a 1-node halo (derive_halo adds
//          it); seam-exact.
//   area   (--normals area) area-weighted face normals at the FINAL vertex positions (after
//          mesh smoothing and the collapse rule): n_v = normalise(Σ_t (p1 − p0) × (p2 − p0))
//          over the triangles incident to v (area_weighted_normals below). A seam vertex's
//          triangles lie in several bricks, so pass 1 computes nothing for it; the
//          mesh-smoothing pass (mesh_smoothing_pass.h) computes it from the stitched
//          neighbourhood, with or without position smoothing.
//   sph    the SPH-interpolated normalised gradient n = −∇c/|∇c| of the colour field
//          c(x) = Σ_j (m/ρ_j) W(x − x_j), ρ_j = m Σ_k W(x_j − x_k) (methods.md §10), W the
//          cubic spline with support h_c = BrickStages::normal_support (the method's kernel
//          radius, --kernel-radius·r), for every method: densities are always computed (from
//          the gathered particles; derive_halo widens the particle reach to 2 h_c so they are
//          complete), so the definition does not depend on whether the method has densities.
//          m and σ cancel. Evaluated at the raw marching-cubes vertex, in the global order.
// Every normal is a unit vector pointing outward (towards larger φ). A degenerate gradient
// (zero or non-finite) is replaced by the vertex's edge axis, oriented towards the outside
// endpoint, so the rule still depends only on node values.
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

/// The ZB05 analytic gradient ∇φ = u − (1/S) Σ_j ((x_j − x̄)·u) ∇k_j at each world position,
/// kernel k(s) = (1 − s²)³, support R, with u = (x − x̄)/|x − x̄| and
/// ∇k_j = −6(1 − s_j²)² (x − x_j)/R² (the closed form of (I − J)ᵀ u; ∇r̄ = 0 for equal radii).
/// Particles are summed in their array order (the global order), in double, so equal inputs give
/// bit-identical normals in every brick. Writes unit vectors, or (0,0,0) where degenerate.
void zb05_gradient_normals(const Lattice& lattice, const LatticeParticles& particles,
                           double support_radius, std::span<const float> world_positions,
                           std::span<float> normals);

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
