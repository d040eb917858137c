// A job's per-brick stages and brick plan. See stages.h.
#include "io/job/stages.h"

#include <algorithm>
#include <cmath>

#include "engine/error.h"
#include "engine/quantization.h"
#include "formats/vdb_boundary.h"
#include "formats/vdb_field_writer.h"

namespace surfstream {

JobStages::JobStages(const JobSettings& s) : support_radius_(s.support_radius) {
  plan_.lattice = s.lattice;
  plan_.brick_cells = s.brick_cells;
  field_ = make_field(s.field);
  stages_.field = field_.get();
  if (s.grid_smoothing) stages_.node_stages.push_back(&grid_smoothing_.emplace(*s.grid_smoothing));
  if (s.pde_smoothing) stages_.node_stages.push_back(&pde_.emplace(*s.pde_smoothing));
  stages_.normals = s.normals;
  stages_.meshing.min_edge_fraction = kMinEdgeFraction;
  stages_.sharp_angle = s.sharp_angle;
  stages_.sharp_analytic = s.sharp_analytic;
  if (s.boundary.on) {  // solid_boundary.h: the extension is the last node stage
    const auto& b = s.boundary;
    SolidBoundary& solid = solid_.emplace(
        b.box ? box_boundary({(*b.box)[0], (*b.box)[1], (*b.box)[2]},
                             {(*b.box)[3], (*b.box)[4], (*b.box)[5]})
              : load_vdb_boundary(b.vdb));
    solid.extension = b.extension;
    solid.depth = b.depth;
    solid.open = b.open;
    // k: a distance field is in world units; a colour field reaches its far value 2 Δx deep.
    solid.scale = field_->distance_field()
                      ? 1.0
                      : std::max(1e-6, double(std::fabs(field_->outside_value() - field_->iso()))) /
                            (2.0 * s.lattice.dx);
    stages_.node_stages.push_back(&extension_.emplace(solid, s.lattice.dx));
    stages_.boundary = &solid;
  }
  if (s.normals == NormalMode::field && !field_->analytic_normals())
    throw Error(Stage::settings, "--normals field: " + field_->name() +
                                     " has no analytic normals (use --normals area or sph)");
  if (s.sharp_analytic && !field_->analytic_normals())
    throw Error(Stage::settings, "--sharp-gradients field: " + field_->name() +
                                     " has no analytic gradient (use --sharp-gradients grid)");
  stages_.normal_support = s.support_radius;
  // Vertex attributes: Shepard-normalised cubic-spline weights with the field's kernel
  // support R (vertex_attributes.h); the halo must gather every particle within R of an owned
  // vertex (derive_halo takes it into account).
  const bool with_attrs = s.attributes.velocity || s.attributes.density;
  if (with_attrs) stages_.vertex_query_radius = s.support_radius;
  plan_.halo = derive_halo(stages_);
  // --field-vdb on a colour field: its distance estimate φ/|∇φ| takes central differences at
  // the owned nodes, one node beyond them (vdb_field_writer.h). Node values do not change.
  if (s.field_vdb && !field_->distance_field()) plan_.halo.node_halo += colour_gradient_halo();
  // Mesh smoothing runs as a second pass over the bricks' raw meshes (mesh_smoothing_pass.h);
  // its reach is a brick neighbourhood of mesh, not field halo, so plan.halo is unchanged.
  // What the hooks query on the gathered particles keeps the per-frame halo (run_bricks,
  // brick_pipeline.h) from narrowing below it: the attribute fallback's nearest particle within
  // the whole particle reach (vertex_attributes.h), weighted-smoothing counts within R.
  if (with_attrs) stages_.min_particle_reach = plan_.halo.particle_reach;
  if (uses_neighbor_counts(s.mesh_smoothing))
    stages_.min_particle_reach = std::max(stages_.min_particle_reach, count_radius());
}

double JobStages::count_radius() const {
  return std::min(support_radius_, plan_.halo.particle_reach);
}

}  // namespace surfstream
