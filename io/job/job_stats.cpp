// The stats JSON. See job_stats.h.
#include "io/job/job_stats.h"

#include <sys/resource.h>

#include "engine/mesh/constrained_smoothing.h"

namespace surfstream {

nlohmann::json quant_json(const Quantization& q) {
  return {{"origin", {q.origin[0], q.origin[1], q.origin[2]}},
          {"range", q.range},
          {"bits", q.bits},
          {"step", q.step}};
}

nlohmann::json frame_stats(const FrameStatsInput& f) {
  const FrameInput& in = f.frame.input;
  const FrameBricksResult& br = f.bricks;
  const PipelineStats& ps = br.pipeline;
  const SmoothedRunStats& sm = br.smoothed;
  const SpillStats& ss = f.spill;
  const FieldMethod& field = f.frame.stages.field();
  const BrickPlan& plan = f.frame.stages.plan();
  nlohmann::json j = {
      {"index", f.frame.index},
      {"source", f.source},
      {"particles", in.particles},
      {"memory",
       {{"limit_bytes", f.frame.settings.memory_limit},
        {"budget_high_water_bytes", f.budget_high},
        {"per_brick_bytes", f.frame.memory.brick.per_brick},
        {"bricks_in_flight_allowed", f.frame.memory.in_flight},
        {"resident_bin_bytes", f.resident_bin_bytes},
        {"bin_buffer_high_water_bytes", ss.buffer_high_water},
        {"bin_table_bytes", ss.table_bytes},
        {"decoded_cache_high_water_bytes", ss.cache_high_water},
        {"heap_in_use_high_water_bytes", br.heap_high.in_use},
        {"heap_held_free_high_water_bytes", br.heap_high.held_free}}},
      {"spill",
       {{"flushes", ss.flushes},
        {"raw_bytes", ss.raw_bytes},
        {"spilled_bytes", ss.spilled_bytes},
        {"bytes_per_particle", in.particles ? double(ss.spilled_bytes) / in.particles : 0.0},
        {"bins", ss.bins},
        {"max_bin_particles", ss.max_bin},
        {"max_gather_particles", ss.max_gather}}},
      {"dropped_outside_clip", in.dropped_clip},
      {"dropped_invalid", in.dropped_invalid},
      {"bricks", ps.bricks},
      {"bricks_resumed", br.resumed_bricks},
      {"bricks_with_triangles", ps.bricks_with_triangles},
      {"chunks", f.chunks},
      {"triangles", ps.triangles},
      {"vertices", ps.vertices},
      {"bytes", f.bytes},
      {"max_bricks_in_flight", ps.max_in_flight},
      {"gathered_particles", ps.gathered_particles},
      {"particle_pass",
       {{"quantity",
         field.particle_quantity() ? field.particle_quantity()->signature() : std::string("none")},
        {"bins", ps.particle_pass.bins},
        {"passes", ps.particle_pass.passes},
        {"max_gather_particles", ps.particle_pass.max_gather},
        {"resident_bytes", ps.particle_pass.resident_bytes},
        {"spilled_bytes", ps.particle_pass.spilled_bytes},
        {"node_reach", ps.particle_pass.node_reach},
        {"seconds", ps.particle_pass.seconds}}},
      {"bound_particle_reach", plan.halo.particle_reach},
      {"brick_particle_reach", ps.particle_reach},
      {"quantization", quant_json(f.frame.quantization)},
      {"seconds",
       {{"read", in.read_s},
        {"plan", f.plan_s},
        {"bin", in.bin_s},
        {"bricks_wall", br.bricks_s},
        {"gather_cpu", ps.gather_s},
        {"field_cpu", ps.field_s},
        {"mesh_cpu", ps.mesh_s},
        {"encode_write_cpu", ps.finish_s},
        {"write", ps.emit_s},
        {"complete", f.complete_s}}}};
  if (!f.state.stat_key.empty()) j[f.state.stat_key] = f.state.label;
  if (!br.vdb_stats.is_null()) j["field_vdb"] = br.vdb_stats;
  const MeshSmoothingSettings& mesh_smooth = f.frame.settings.mesh_smoothing;
  if (needs_mesh_pass(mesh_smooth))
    j["mesh_smoothing"] = {{"iterations", mesh_smooth.iterations},
                           {"method", f.frame.options.mesh_smoothing_method},
                           {"constrained", constrained_smoothing(mesh_smooth)},
                           {"area_normals", mesh_smooth.area_normals},
                           {"normal_smoothing", mesh_smooth.normal_smoothing},
                           {"ring_bricks", mesh_ring_bricks(mesh_smooth, plan.brick_cells)},
                           {"raw_store_bytes", sm.store_bytes},
                           {"raw_store_total_bytes", sm.store_total_bytes},
                           {"raw_store_spilled_bytes", sm.store_spilled_bytes},
                           {"raw_store_spilled_bricks", sm.store_spilled_records},
                           {"group_bricks", sm.group_bricks},
                           {"pass_bytes_per_group", sm.pass_bytes_per_group},
                           {"groups_in_flight", sm.second_in_flight},
                           {"max_local_vertices", sm.max_local_vertices},
                           {"reverted_vertices", sm.reverted},
                           {"smooth_cpu_s", sm.smooth_s},
                           {"first_pass_wall_s", sm.first_pass_wall_s},
                           {"second_pass_wall_s", sm.second_pass_wall_s},
                           {"second_pass_smooth_cpu_s", sm.second_pass_smooth_s},
                           {"groups", sm.groups},
                           {"second_pass_groups", sm.second_pass_groups}};
  return j;
}

nlohmann::json temporal_frame_stats(const TemporalFrameStats& t, const std::string& state,
                                    uint64_t resident_bytes, uint64_t read_high_water_bytes,
                                    uint64_t file_bytes, double particle_radius) {
  const uint64_t n = t.carried + t.fresh;
  return {{"state", state},
          {"carried", t.carried},
          {"fresh", t.fresh},
          {"clamped", t.clamped},
          {"duplicate_ids", t.duplicates},
          {"mean_correction_r", n ? t.sum_correction / double(n) / particle_radius : 0.0},
          {"state_bytes", resident_bytes},
          {"read_high_water_bytes", read_high_water_bytes},
          {"state_file_bytes", file_bytes},
          {"solve_s", t.solve_s}};
}

uint64_t peak_rss_bytes() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return uint64_t(u.ru_maxrss) * 1024;
}

nlohmann::json run_stats(const ReconstructOptions& o, const JobSettings& s,
                         const ReconstructSummary& sum, nlohmann::json frames, double total_s) {
  return {{"surfstream_stats_version", 1},
          {"input", o.input},
          {"outdir", o.outdir.string()},
          {"threads", s.threads},
          {"brick_cells", s.brick_cells},
          {"cell_size", s.lattice.dx},
          {"frames_done", sum.frames_done},
          {"frames_skipped", sum.frames_skipped},
          {"frames_resumed", sum.frames_resumed},
          {"particles", sum.particles},
          {"triangles", sum.triangles},
          {"vertices", sum.vertices},
          {"chunks", sum.chunks},
          {"bytes", sum.bytes},
          {"bytes_per_triangle", sum.triangles ? double(sum.bytes) / sum.triangles : 0.0},
          {"seconds_total", total_s},
          {"particles_per_second", total_s > 0 ? sum.particles / total_s : 0.0},
          {"peak_rss_bytes", peak_rss_bytes()},
          {"frames", std::move(frames)}};
}

}  // namespace surfstream
