// A job's per-brick stages and brick plan. See stages.h.
#include "io/job/stages.h"

#include <algorithm>

#include "engine/error.h"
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
  stages_.sharp_angle = s.sharp_angle;
  if (s.normals == NormalMode::field && !field_->analytic_normals())
    throw Error(Stage::settings, "--normals field: " + field_->name() +
                                     " has no analytic normals (use --normals area or sph)");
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
