// The per-brick pipeline. See brick_pipeline.h.
#include "engine/pipeline/brick_pipeline.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>

#include "engine/error.h"
#include "engine/mesh/sharp_features.h"
#include "engine/pipeline/thread_cpu_clock.h"

namespace surfstream {
namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

struct ThreadScratch {
  LatticeParticles particles;
  std::vector<float> phi;
  FieldWorkspace ws;
};

// Clips the brick's node box to the nodes within reach of the gathered particles. Nodes
// beyond reach of every particle hold the method's far value and are outside, and a cell with
// such a corner lies farther than r from every particle, so it never carries surface: skipping
// those cells changes no triangle, and the result still depends only on node values.
bool clip_to_particles(const BrickPlan& plan, const LatticeParticles& p, NodeBox& box) {
  // Node stages let a value travel one stencil per pass: pad by the whole node halo too.
  const double reach = plan.halo.particle_reach + plan.halo.node_halo * plan.lattice.dx;
  if (p.size() == 0) return false;
  float lo[3] = {p.x[0], p.y[0], p.z[0]}, hi[3] = {p.x[0], p.y[0], p.z[0]};
  const std::vector<float>* c[3] = {&p.x, &p.y, &p.z};
  for (int a = 0; a < 3; ++a)
    for (float v : *c[a]) {
      lo[a] = std::min(lo[a], v);
      hi[a] = std::max(hi[a], v);
    }
  const double dx = plan.lattice.dx;
  for (int a = 0; a < 3; ++a) {
    box.lo[a] = std::max(box.lo[a], int64_t(std::floor((double(lo[a]) - reach) / dx)) - 1);
    box.hi[a] = std::min(box.hi[a], int64_t(std::ceil((double(hi[a]) + reach) / dx)) + 1);
    if (box.hi[a] - box.lo[a] < 1) return false;
  }
  return true;
}

void field_and_mesh(const BrickPlan& plan, const BrickStages& stages,
                    const LatticeParticles& gathered, const Index3& brick, ThreadScratch& s,
                    BrickMesh& out, double* field_s, double* mesh_s,
                    const std::function<void(const Index3&, const BrickNodes&)>& nodes) {
  out.clear();
  const FieldMethod& field = *stages.field;
  NodeBox box = plan.node_box(brick);
  if (!clip_to_particles(plan, gathered, box)) return;
  // Owned cells inside the clipped box (a cell needs its far corner too).
  Index3 c0 = plan.first_cell(brick), n{0, 0, 0};
  for (int a = 0; a < 3; ++a) {
    int64_t first = std::max(c0[a], box.lo[a]);
    int64_t last = std::min(c0[a] + plan.brick_cells - 1, box.hi[a] - 1);
    if (last < first) return;
    c0[a] = first;
    n[a] = last - first + 1;
  }
  const double t0 = thread_cpu_seconds();
  s.phi.resize(size_t(box.count()));
  field.evaluate(plan.lattice, box, gathered, s.phi, s.ws);
  for (const NodeStage* st : stages.node_stages)
    st->apply(plan.lattice, box, s.phi, field.iso(), field.outside_value());
  const double t1 = thread_cpu_seconds();
  MeshingSettings m = stages.meshing;
  m.iso = field.iso();
  if (stages.sharp_angle > 0.0 || stages.boundary) {
    SharpFeatureSettings sharp;
    sharp.angle_deg = stages.sharp_angle;
    sharp.outside = field.outside_value();
    sharp.solid = stages.boundary;
    if (stages.sharp_analytic && stages.sharp_angle > 0.0 && field.analytic_normals())
      sharp.gradients = [&](std::span<const float> w, std::span<float> g) {
        if (!field.vertex_normals(plan.lattice, gathered, w, g)) std::fill(g.begin(), g.end(), 0.0f);
      };
    march_cubes_sharp(plan.lattice, box, s.phi, c0, n, m, sharp, out);
    if (stages.boundary && stages.boundary->open) drop_wall_faces(*stages.boundary, plan.lattice.dx, out);
  } else {
    march_cubes(plan.lattice, box, s.phi, c0, n, m, out);
  }
  if (stages.normals == NormalMode::grid && out.vertex_count() > 0) {
    grid_gradient_normals(plan.lattice, box, s.phi, field.iso(), field.outside_value(), out);
  } else if (stages.normals == NormalMode::field && out.vertex_count() > 0) {
    out.normals.assign(out.positions.size(), 0.0f);
    if (!field.vertex_normals(plan.lattice, gathered, out.positions, out.normals))
      throw Error(Stage::mesh, "method " + field.name() + " has no analytic (field) normals");
    fix_degenerate_normals(box, s.phi, field.iso(), out);
  } else if (stages.normals == NormalMode::sph && out.vertex_count() > 0) {
    out.normals.assign(out.positions.size(), 0.0f);
    sph_gradient_normals(plan.lattice, gathered, stages.normal_support, out.positions,
                         out.normals);
    fix_degenerate_normals(box, s.phi, field.iso(), out);
  }
  // At a solid wall the surface is the wall: its normal, not the extended field's gradient.
  if (stages.boundary && !out.normals.empty())
    wall_normals(*stages.boundary, plan.lattice, box, s.phi, field.iso(), field.outside_value(),
                 out);
  const double t2 = thread_cpu_seconds();
  if (nodes) {
    // The nodes as meshed (cut by the solid), after the mesh and its normals used the uncut ones.
    if (stages.boundary) cut_field(*stages.boundary, plan.lattice, box, s.phi, field.iso());
    // Owned nodes [first_cell, first_cell + B) within the box. (A brick without owned cells in
    // the box has at most owned nodes on the box's far face, beyond reach: outside_value.)
    BrickNodes bn{box, s.phi, box};
    const Index3 f = plan.first_cell(brick);
    for (int a = 0; a < 3; ++a) {
      bn.owned.lo[a] = std::max(f[a], box.lo[a]);
      bn.owned.hi[a] = std::min(f[a] + plan.brick_cells - 1, box.hi[a]);
    }
    nodes(brick, bn);
  }
  if (field_s) *field_s += t1 - t0 + (thread_cpu_seconds() - t2);
  if (mesh_s) *mesh_s += t2 - t1;
}

}  // namespace

BrickResult* BrickFeeder::next() {
  auto at = [&](size_t k) { return order_.empty() ? k : order_[k]; };
  while (next_ < bricks_.size() && skipped(at(next_))) ++next_;
  if (next_ >= bricks_.size()) return nullptr;
  if (poll_cancelled()) return nullptr;
  return take(at(next_++));
}

bool BrickFeeder::poll_cancelled() {
  if (hooks_.cancelled && hooks_.cancelled()) cancelled_ = true;
  return cancelled_;
}

BrickResult* BrickFeeder::take(size_t i) {
  auto* r = new BrickResult;
  r->index = i;
  r->brick = bricks_[i];
  if (!count_computing_) count_in();
  return r;
}

void BrickFeeder::count_in() {
  const size_t now = ++in_flight_;
  size_t prev = max_seen_.load();
  while (now > prev && !max_seen_.compare_exchange_weak(prev, now)) {}
}

void BrickFeeder::begin_compute() {
  if (count_computing_) count_in();
}

void BrickFeeder::finish(BrickResult& r) {
  r.vertices = r.mesh.vertex_count();
  r.triangles = r.mesh.triangle_count();
  if (hooks_.finish) hooks_.finish(r);
  if (count_computing_) --in_flight_;
}

void BrickFeeder::emit(BrickResult* r, PipelineStats& stats) {
  std::unique_ptr<BrickResult> owned(r);
  auto t0 = Clock::now();
  stats.bricks += 1;
  if (r->triangles > 0) stats.bricks_with_triangles += 1;
  stats.vertices += r->vertices;
  stats.triangles += r->triangles;
  if (hooks_.emit) hooks_.emit(*r);
  stats.emit_s += since(t0);
  if (!count_computing_) --in_flight_;
}

HaloSpec derive_halo(const BrickStages& stages) {
  HaloSpec h = stages.field->halo();
  h.particle_reach = std::max(h.particle_reach, stages.vertex_query_radius);
  for (const NodeStage* st : stages.node_stages) h.node_halo += st->halo();
  if (stages.normals == NormalMode::grid) h.node_halo += 1;
  if (stages.sharp_angle > 0.0) h.node_halo += kSharpFeatureNodeHalo;
  if (stages.normals == NormalMode::sph)
    h.particle_reach = std::max(h.particle_reach, 2.0 * stages.normal_support);
  return h;
}

HaloSpec frame_halo(const BrickPlan& plan, const BrickStages& stages,
                    const ParticlePassStats& pass) {
  HaloSpec h = plan.halo;
  if (!(pass.node_reach >= 0.0)) return h;
  double need = std::max(pass.node_reach, stages.vertex_query_radius);
  if (stages.normals == NormalMode::sph) need = std::max(need, 2.0 * stages.normal_support);
  need = std::max(need, stages.min_particle_reach);
  h.particle_reach = std::min(h.particle_reach, need);
  return h;
}

void mesh_one_brick(const BrickPlan& plan, const BrickStages& stages,
                    const LatticeParticles& gathered, const Index3& brick, BrickMesh& out,
                    const std::function<void(const Index3&, const BrickNodes&)>& nodes) {
  ThreadScratch s;
  field_and_mesh(plan, stages, gathered, brick, s, out, nullptr, nullptr, nodes);
}

PipelineStats run_bricks(const BrickPlan& plan, const BrickStages& stages,
                         BrickSource& source, size_t max_in_flight,
                         const PipelineHooks& hooks, std::span<const size_t> order) {
  PipelineStats stats;
  if (max_in_flight == 0) max_in_flight = 1;
  // Stage: the field's per-particle quantities, once per particle (particle_quantities.h).
  if (const ParticleQuantity* q = stages.field->particle_quantity()) {
    stats.particle_pass =
        run_particle_pass(plan, source, *q, max_in_flight, hooks.cancelled, hooks.particle_bin);
    if (stats.particle_pass.cancelled) {
      stats.cancelled = true;
      return stats;
    }
    if (hooks.reduce_node_reach)
      stats.particle_pass.node_reach = hooks.reduce_node_reach(stats.particle_pass.node_reach);
  }
  // The gathers use the frame's halo (the brick list stays the source's: a brick the narrower
  // halo leaves without particles is empty, as it was).
  // Without a bound from the pass (every method but anisotropic) both are unchanged.
  BrickPlan frame = plan, frame_source = source.plan();
  frame.halo = frame_halo(plan, stages, stats.particle_pass);
  frame_source.halo = frame_halo(frame_source, stages, stats.particle_pass);
  stats.particle_reach = frame.halo.particle_reach;
  const std::vector<Index3>& bricks = source.bricks();
  tbb::enumerable_thread_specific<ThreadScratch> scratch;
  struct Times {
    double gather = 0, field = 0, mesh = 0, finish = 0;
    size_t gathered = 0;
  };
  tbb::enumerable_thread_specific<Times> times;
  if (!order.empty() && order.size() != bricks.size())
    throw Error(Stage::mesh, "run_bricks: the brick order is not a permutation");
  // Waiting bricks (PipelineHooks::waiting_bricks) only where the threads bound the bricks
  // being computed: each holds its slot of the memory plan only while computed.
  const bool waiting = hooks.waiting_bricks > 0 && hooks.emit && hooks.finish &&
                       max_in_flight >= size_t(tbb::this_task_arena::max_concurrency());
  BrickFeeder feeder(bricks, hooks, order, waiting);

  tbb::parallel_pipeline(
      waiting ? max_in_flight + hooks.waiting_bricks : max_in_flight,
      tbb::make_filter<void, BrickResult*>(
          tbb::filter_mode::serial_in_order,
          [&](tbb::flow_control& fc) -> BrickResult* {
            BrickResult* r = feeder.next();
            if (!r) fc.stop();
            return r;
          }) &
          tbb::make_filter<BrickResult*, BrickResult*>(
              tbb::filter_mode::parallel,
              [&](BrickResult* r) -> BrickResult* {
                ThreadScratch& s = scratch.local();
                Times& t = times.local();
                feeder.begin_compute();
                const double t0 = thread_cpu_seconds();
                source.gather(frame_source, r->brick, s.particles);
                t.gather += thread_cpu_seconds() - t0;
                r->particles = s.particles.size();
                t.gathered += r->particles;
                if (r->particles > 0)
                  field_and_mesh(frame, stages, s.particles, r->brick, s, r->mesh, &t.field,
                                 &t.mesh, hooks.nodes);
                const double t2 = thread_cpu_seconds();
                if (hooks.meshed) hooks.meshed(*r, s.particles);
                if (hooks.release_scratch && hooks.release_scratch(*r)) s = ThreadScratch();
                feeder.finish(*r);
                t.finish += thread_cpu_seconds() - t2;
                return r;
              }) &
          // Without an emit hook nothing depends on the emission order: out of order, a brick
          // that takes long in the parallel stage (e.g. a mesh-smoothing group run beside pass
          // 1) does not hold back the tokens of the bricks behind it.
          tbb::make_filter<BrickResult*, void>(
              hooks.emit ? tbb::filter_mode::serial_in_order
                         : tbb::filter_mode::serial_out_of_order,
              [&](BrickResult* r) { feeder.emit(r, stats); }));
  for (const Times& t : times) {
    stats.gather_s += t.gather;
    stats.field_s += t.field;
    stats.mesh_s += t.mesh;
    stats.finish_s += t.finish;
    stats.gathered_particles += t.gathered;
  }
  stats.max_in_flight = feeder.max_in_flight();
  stats.cancelled = feeder.cancelled();
  return stats;
}

}  // namespace surfstream
