// vertex_attributes.h — particle attributes (velocity, density) interpolated onto mesh vertices
// with Shepard-normalised SPH weights a(v) = Σ_j W(|v − x_j|) a_j / Σ_j W(|v − x_j|), W the
// cubic spline shape P(|v − x_j|/h), h the method's kernel support (sph_kernel.h). Summed in
// double over the gathered particles within h in the global order, so a seam vertex gets the
// same float in every brick (derive_halo makes the reach ≥ h); clamped to the contributing
// particles' range. Where no particle is within h: the nearest gathered particle within
// `fallback_reach`, else the per-attribute fallback constant.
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
