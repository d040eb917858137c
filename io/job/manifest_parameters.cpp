// The manifest's parameters. See manifest_parameters.h.
#include "io/job/manifest_parameters.h"

#include <xxhash.h>

#include <algorithm>
#include <variant>

#include "engine/mesh/coarse_fit.h"
#include "engine/mesh/constrained_smoothing.h"
#include "engine/quantization.h"
#include "engine/mesh/marching_cubes.h"
#include "engine/mesh/vertex_attributes.h"
#include "formats/draco_chunk.h"
#include "io/job/settings.h"

namespace surfstream {

nlohmann::json temporal_parameters(const ReconstructOptions& o) {
  if (temporal_neighbours(o)) {
    nlohmann::json t = {{"filter", "neighbours-affine"},
                        {"alpha", temporal_alpha(o)},
                        {"radius_r", o.temporal_radius},
                        {"bound_r", temporal_bound(o)},
                        {"velocity", o.temporal_velocity}};
    if (o.temporal_velocity == "input" && o.fps) t["fps"] = *o.fps;
    return t;
  }
  nlohmann::json t = {{"filter", "alpha-beta"},
                      {"alpha", temporal_alpha(o)},
                      {"beta", o.temporal_beta},
                      {"gamma", o.temporal_gamma},
                      {"bound_r", temporal_bound(o)},
                      {"velocity", o.temporal_velocity}};
  if (o.temporal_velocity != "estimate" && o.fps) t["fps"] = *o.fps;
  return t;
}

nlohmann::json spray_parameters(const ReconstructOptions& o) {
  const double link_r = o.spray_link > 0 ? o.spray_link : o.kernel_radius;
  nlohmann::json j = {
      {"mode", o.spray},
      {"min_cluster", o.spray_min_cluster ? o.spray_min_cluster : kDefaultSprayMinCluster},
      {"link_r", link_r},
      {"hysteresis", o.spray_hysteresis}};
  if (o.spray_hysteresis != 1)  // the rejoin link acts through the hysteresis only
    j["rejoin_link_r"] = o.spray_rejoin_link > 0 ? o.spray_rejoin_link
                                                 : std::min(kDefaultSprayRejoinLink, link_r);
  return j;
}

uint64_t carried_state_hash(const ReconstructOptions& o) {
  nlohmann::json j = {{"particle_radius", o.particle_radius}, {"drop_invalid", o.drop_invalid}};
  if (o.temporal) j["temporal"] = temporal_parameters(o);
  if (!o.spray.empty() && o.spray_hysteresis != 1)  // the per-id classes depend on these
    j["spray"] = spray_parameters(o);
  if (o.clip_box) j["clip_box"] = {o.clip_box->lo, o.clip_box->hi};
  const std::string d = j.dump();
  return XXH64(d.data(), d.size(), 0);
}

nlohmann::json output_parameters(const ReconstructOptions& o, const FieldMethod& field) {
  nlohmann::json j = {{"method", o.method},
                      {"particle_radius", o.particle_radius},
                      {"kernel_radius_r", o.kernel_radius},
                      {"cell_size_r", o.cell_size},
                      {"iso", o.iso ? *o.iso : 0.0},
                      {"brick_cells", o.brick_cells ? o.brick_cells : kDefaultBrickCells},
                      {"anchor", o.anchor},
                      {"drop_invalid", o.drop_invalid},
                      {"min_edge_fraction", kMinEdgeFraction},
                      {"draco_speed", kDracoMeshEncoder.speed},
                      {"draco_edgebreaker", kDracoMeshEncoder.edgebreaker},
                      {"draco_position_prediction", kDracoMeshEncoder.position_prediction},
                      {"grid_smoothing", o.grid_smoothing},
                      {"grid_smoothing_mode", o.grid_smoothing_mode},
                      {"pde_smoothing", o.pde_smoothing},
                      {"pde_sign", o.pde_sign},
                      {"normals", o.normals}};
  for (const MethodParameter& p : field.parameters()) {
    nlohmann::json v = nlohmann::json::array();
    for (const MethodParameter::Value& x : p.values)
      std::visit([&v](auto value) { v.push_back(value); }, x);
    j[p.name] = p.list || p.values.size() != 1 ? v : v[0];
  }
  if (o.clip_box) j["clip_box"] = {o.clip_box->lo, o.clip_box->hi};
  if (o.domain) j["domain"] = {o.domain->lo, o.domain->hi};
  // Which array of the input is read (only when given: other caches keep their hash).
  if (!o.npz_key.empty()) j["npz_key"] = o.npz_key;
  if (!o.h5_path.empty()) j["h5_path"] = o.h5_path;
  if (!o.attributes.empty()) {  // only when on: caches made without them keep their hash
    const AttributeSet a = requested_attributes(o);
    nlohmann::json names = nlohmann::json::array();
    if (a.velocity) names.push_back(kVelocityAttribute);
    if (a.density) names.push_back(kDensityAttribute);
    j["attributes"] = names;
    j["attribute_bits"] = kAttributeQuantizationBits;
  }
  if (o.mesh_smoothing > 0) {  // only when on: caches made without it keep their hash
    j["mesh_smoothing"] = o.mesh_smoothing;
    j["mesh_smoothing_method"] = o.mesh_smoothing_method;
  }
  if (o.constrained_smoothing > 0) {  // likewise
    j["constrained_smoothing"] = o.constrained_smoothing;
    j["mesh_smoothing_method"] = o.mesh_smoothing_method;
    j["envelope"] = {o.envelope_inner, o.envelope_outer, kEnvelopeDisplacementCells,
                     kEnvelopeLambda};
  }
  if (o.coarse_fit > 0)  // only when on
    j["coarse_fit"] = {o.coarse_fit, kCoarseFitCell, kCoarseFitRhoMin, kCoarseFitRho0,
                       kCoarseFitLayer, kCoarseFitMisfitLo, kCoarseFitMisfitHi};
  // `area` used to mean the grid gradient: caches written then must not resume as face normals.
  if (o.normals == "area") j["area_normals"] = "faces";
  if (o.normal_smoothing > 0) j["normal_smoothing"] = o.normal_smoothing;
  if (o.sharp_features > 0) j["sharp_features"] = o.sharp_features;  // only when on
  if (o.sharp_features > 0 && o.sharp_gradients != "grid") j["sharp_gradients"] = o.sharp_gradients;
  if (!o.boundary.empty() || !o.boundary_vdb.empty())  // likewise
    j["boundary"] = {{"solid", o.boundary.empty() ? "vdb:" + o.boundary_vdb : o.boundary},
                     {"mode", o.boundary_mode}, {"extension_r", 2.0}, {"depth_dx", 2.0}};
  if (!o.spray.empty()) j["spray"] = spray_parameters(o);  // only when on: hashes unchanged
  if (o.temporal) j["temporal"] = temporal_parameters(o);
  if (o.lod > 0) j["lod"] = o.lod;  // only when on: hashes unchanged
  if (o.lod > 0 && o.lod_region > 1) j["lod_region"] = o.lod_region;
  return j;
}

ManifestHeader manifest_header(const ReconstructOptions& o, const BrickPlan& plan,
                               const FieldMethod& field) {
  return {.units = o.units, .up_axis = o.up_axis, .fps = o.fps, .lattice = plan.lattice,
          .brick_cells = plan.brick_cells, .method = o.method,
          .parameters = output_parameters(o, field)};
}

}  // namespace surfstream
