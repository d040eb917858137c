// solid_boundary.h — solid walls and obstacles the fluid meets without a gap (issue 24).
// The fluid field is extended into the solid: a node with solid distance s ∈ (−depth, ext)
// takes min(φ(x), φ(x + (ext − s)·n)), φ trilinear in the node grid, n = ∇s (so the surface
// continues straight into the wall); the mesher then cuts it, ψ = max(φ_ext, iso − k·s), with
// exact crossings and the solid's analytic normals (sharp_features.h). Open mode drops the
// faces lying on the wall. s is the solid's signed distance (world units, negative inside the
// solid), a callback: an analytic box here, a sampled VDB level set from formats/. Halo:
// ceil((ext + depth)/Δx) + 1 nodes. Cost: one copy of the box, O(nodes near the wall).
#pragma once
#include <array>
#include <functional>
#include <span>

#include "engine/mesh/brick_mesh.h"
#include "engine/node_stages/node_stage.h"

namespace surfstream {

struct SolidBoundary {
  /// Signed distance to the solid at a world position, negative inside the solid.
  std::function<double(const double world[3])> distance;
  /// ∇distance at a world position (need not be unit; points out of the solid).
  std::function<void(const double world[3], double g[3])> gradient;
  double extension = 0.0;  ///< ext: where the field is read, world units from the wall, > 0
  double depth = 0.0;      ///< how deep into the solid the field is extended, world units
  double scale = 1.0;      ///< k: field units per world unit of solid distance
  bool open = false;       ///< drop the faces on the wall (a mesh for rendering)
};

/// The solid outside the box [lo, hi] (world units): the fluid stays inside.
SolidBoundary box_boundary(const std::array<double, 3>& lo, const std::array<double, 3>& hi);

/// The extension node stage (run after every other node stage).
class BoundaryExtension final : public NodeStage {
 public:
  BoundaryExtension(const SolidBoundary& solid, double dx);
  std::string name() const override { return "boundary"; }
  int halo() const override { return halo_; }
  void apply(const Lattice& lattice, const NodeBox& box, std::span<float> phi, float iso,
             float outside) const override;

 private:
  const SolidBoundary& solid_;
  int halo_;
};

/// The field as the mesher cuts it, in place over `box`: ψ = max(φ, float(iso − k·s)) per node
/// (sharp_features.cpp's node values, bit for bit): what --field-vdb writes.
void cut_field(const SolidBoundary& solid, const Lattice& lattice, const NodeBox& box,
               std::span<float> phi, float iso);

/// The solid's unit normal (−∇s, out of the fluid) for every vertex where the solid's term is
/// the larger, iso − k·s ≥ trilinear φ (the mesher's rule for its edge normals); other
/// normals untouched. `phi` is the uncut field over `box`, `outside` its value beyond.
void wall_normals(const SolidBoundary& solid, const Lattice& lattice, const NodeBox& box,
                  std::span<const float> phi, float iso, float outside, BrickMesh& mesh);

/// Open mode: removes the triangles whose three vertices lie on the wall, then the vertices no
/// triangle uses (keys stay ascending; the rest keeps its order).
void drop_wall_faces(const SolidBoundary& solid, double dx, BrickMesh& mesh);

/// Whether a mesh vertex lies on the wall (|s| within Δx/16: a crossing the cut made, which
/// the ε margin of marching_cubes.h may hold up to Δx/64 off the wall).
inline bool on_wall(const SolidBoundary& solid, const float p[3], double dx) {
  const double w[3] = {p[0], p[1], p[2]};
  return std::abs(solid.distance(w)) <= dx / 16.0;
}

}  // namespace surfstream
