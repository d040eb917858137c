// vertex_attributes.h — particle attributes (velocity, density) interpolated onto mesh vertices
// with Shepard-normalised SPH weights:
//   a(v) = Σ_j W(|v − x_j|) a_j / Σ_j W(|v − x_j|),
//   W = the cubic spline shape P(q), q = |v − x_j| / h (sph_kernel.h; compact, P(0) = 1, the
//   normalisation σ/h³ cancels), h = the field method's kernel support radius (--kernel-radius·r).
// The sum runs over the brick's gathered particles within h of v (neighbor_grid.h: ascending
// index = the global particle order), in double, so a vertex shared by two bricks gets the same
// float in both as long as both gathered every particle within h of it: derive_halo
// (brick_pipeline.h) makes the particle reach ≥ h (BrickStages::vertex_query_radius). The result is a
// convex combination, so it is clamped to [min_j a_j, max_j a_j] of the contributing particles
// (rounding can never leave the frame's value range, which the chunk quantization relies on).
// Fallback when Σw = 0 (no particle within h): the value of the nearest gathered particle
// within `fallback_reach` (the plan's particle reach: every such particle is gathered by every
// brick that owns v; ties to the lower index), else the per-attribute `fallback` constant.
// Cost: O(n) grid build per brick + O(candidates) per vertex; 4 B/particle + 4 B/cell scratch.
#pragma once
#include <array>
#include <vector>

#include "engine/lattice.h"
#include "engine/mesh/brick_mesh.h"
#include "engine/particles.h"

namespace surfstream {

/// Names of the attributes a run can carry, in their canonical (storage) order.
inline constexpr const char* kVelocityAttribute = "velocity";
inline constexpr const char* kDensityAttribute = "density";

struct VertexAttributeSettings {
  bool velocity = false;       ///< interpolate "velocity" (3 components; particles' vx, vy, vz)
  bool density = false;        ///< interpolate "density" (1 component)
  double support = 0.0;        ///< h, world units (> 0): the kernel support radius
  double fallback_reach = 0.0; ///< world units: nearest-particle fallback radius (≥ support)
  std::array<float, 3> velocity_fallback{0.f, 0.f, 0.f};  ///< when nothing is within reach
  float density_fallback = 0.f;
};

/// Appends to mesh.attributes (velocity first, then density; those already named are
/// replaced) the interpolated values at mesh.positions (world units) from `particles`
/// (lattice-relative, global order; they must carry every requested attribute, otherwise
/// Error(Stage::mesh)). A mesh with no vertices gets empty attributes.
void interpolate_vertex_attributes(const Lattice& lattice, const LatticeParticles& particles,
                                   const VertexAttributeSettings& s, BrickMesh& mesh);

}  // namespace surfstream
