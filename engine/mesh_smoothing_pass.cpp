// The mesh-smoothing pass. See mesh_smoothing_pass.h.
#include "engine/mesh_smoothing_pass.h"

#include <algorithm>
#include <chrono>
#include <memory>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_pipeline.h>

#include "engine/particle_bins.h"

namespace surfstream {
namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

uint64_t mesh_bytes(const BrickMesh& m, const std::vector<float>& counts) {
  return m.keys.capacity() * 8 + (m.positions.capacity() + m.normals.capacity()) * 4 +
         m.triangles.capacity() * 4 + counts.capacity() * 4 + sizeof(BrickMesh);
}

/// Indices (into bricks) of the non-empty bricks within `reach` of bricks[i], ascending.
void neighbourhood(const std::vector<uint64_t>& keys, const std::vector<Index3>& bricks,
                   const RawMeshStore& store, size_t i, int64_t reach, std::vector<size_t>& out) {
  out.clear();
  const Index3 b = bricks[i];
  for (int64_t dz = -reach; dz <= reach; ++dz)
    for (int64_t dy = -reach; dy <= reach; ++dy)
      for (int64_t dx = -reach; dx <= reach; ++dx) {
        const uint64_t k = pack_index3({b[0] + dx, b[1] + dy, b[2] + dz});
        auto it = std::lower_bound(keys.begin(), keys.end(), k);
        if (it == keys.end() || *it != k) continue;
        const size_t j = size_t(it - keys.begin());
        if (!store.mesh(j).empty()) out.push_back(j);
      }
  std::sort(out.begin(), out.end());
}

std::vector<uint64_t> brick_keys(const std::vector<Index3>& bricks) {
  std::vector<uint64_t> keys(bricks.size());
  for (size_t i = 0; i < bricks.size(); ++i) keys[i] = pack_index3(bricks[i]);
  return keys;
}

struct Scratch {
  std::vector<size_t> near;
  LocalMesh local;
  std::vector<uint8_t> target, decide;
  std::vector<float> smoothed, final_pos;
};

size_t smooth_brick(const BrickPlan& plan, const MeshSmoothingSettings& s, const Quantization& q,
                    const std::vector<uint64_t>& keys, const std::vector<Index3>& bricks,
                    const RawMeshStore& store, size_t i, Scratch& w, BrickMesh& out,
                    size_t* local_vertices) {
  const BrickMesh& own = store.mesh(i);
  out = own;
  if (own.empty() || s.iterations <= 0) return 0;
  const int64_t ring = mesh_ring_cells(s);
  const int64_t n = s.iterations, m = ring - n - 1;  // m: the collapse-candidate margin
  const int64_t B = plan.brick_cells;
  neighbourhood(keys, bricks, store, i, mesh_ring_bricks(s, plan.brick_cells), w.near);
  std::vector<const BrickMesh*> meshes;
  std::vector<const std::vector<float>*> counts;
  const bool weighted = s.method == MeshSmoothingMethod::weighted;
  for (size_t j : w.near) {
    meshes.push_back(&store.mesh(j));
    if (weighted) counts.push_back(&store.counts(j));
  }
  // Triangles of every cell within `ring` cells of the owned cells. A triangle's cell c has,
  // per axis, c or c + 1 as the smallest lower-node index of its vertices' edges: accept that
  // estimate in [lo, hi + 1] (a superset is harmless: every triangle is a real one).
  const Index3 c0 = plan.first_cell(bricks[i]);
  Index3 lo, hi;
  for (int a = 0; a < 3; ++a) {
    lo[a] = c0[a] - ring;
    hi[a] = c0[a] + B - 1 + ring + 1;
  }
  auto keep = [&](uint64_t k0, uint64_t k1, uint64_t k2) {
    const Index3 n0 = edge_key_node(k0), n1 = edge_key_node(k1), n2 = edge_key_node(k2);
    for (int a = 0; a < 3; ++a) {
      const int64_t e = std::min({n0[a], n1[a], n2[a]});
      if (e < lo[a] || e > hi[a]) return false;
    }
    return true;
  };
  stitch_meshes(meshes, counts, keep, w.local);
  const LocalMesh& L = w.local;
  const size_t nv = L.keys.size();
  if (local_vertices) *local_vertices = nv;
  // Exact vertices: every vertex that is owned or could quantize onto an owned one (its edge's
  // lower node within m + 1 cells of the owned node box [c0, c0 + B]).
  w.target.assign(nv, 0);
  for (size_t v = 0; v < nv; ++v) {
    const Index3 nd = edge_key_node(L.keys[v]);
    bool in = true;
    for (int a = 0; a < 3; ++a) in = in && nd[a] >= c0[a] - m - 1 && nd[a] <= c0[a] + B + m;
    w.target[v] = in;
  }
  smooth_mesh(L, s, plan.lattice.dx, w.target, w.smoothed);
  w.decide.assign(nv, 0);
  std::vector<uint32_t> local_of(own.vertex_count());
  for (size_t v = 0; v < own.vertex_count(); ++v) {
    local_of[v] = uint32_t(std::lower_bound(L.keys.begin(), L.keys.end(), own.keys[v]) -
                           L.keys.begin());
    w.decide[local_of[v]] = 1;
  }
  const size_t reverted =
      resolve_quantization_collisions(L, w.smoothed, q, w.target, w.decide, w.final_pos);
  for (size_t v = 0; v < own.vertex_count(); ++v)
    for (int a = 0; a < 3; ++a) out.positions[3 * v + a] = w.final_pos[3 * size_t(local_of[v]) + a];
  return reverted;
}

}  // namespace

void RawMeshStore::put(size_t i, BrickMesh mesh, std::vector<float> counts) {
  const uint64_t b = mesh_bytes(mesh, counts);
  meshes_[i] = std::move(mesh);
  counts_[i] = std::move(counts);
  bytes_of_[i] = b;
  total_ += b;
}

uint64_t smoothing_pass_bytes_per_brick(const BrickPlan& plan, const MeshSmoothingSettings& s,
                                        const std::vector<Index3>& bricks,
                                        const RawMeshStore& store) {
  const std::vector<uint64_t> keys = brick_keys(bricks);
  std::vector<size_t> near;
  uint64_t most = 0;
  const int64_t reach = mesh_ring_bricks(s, plan.brick_cells);
  for (size_t i = 0; i < bricks.size(); ++i) {
    if (store.mesh(i).empty()) continue;
    neighbourhood(keys, bricks, store, i, reach, near);
    uint64_t sum = 0;
    for (size_t j : near) sum += store.bytes(j);
    most = std::max(most, 5 * sum + 2 * store.bytes(i));
  }
  return most;
}

size_t smooth_one_brick(const BrickPlan& plan, const MeshSmoothingSettings& s,
                        const Quantization& q, const std::vector<Index3>& bricks,
                        const RawMeshStore& store, size_t i, BrickMesh& out,
                        size_t* local_vertices) {
  Scratch w;
  return smooth_brick(plan, s, q, brick_keys(bricks), bricks, store, i, w, out, local_vertices);
}

MeshSmoothingPassStats run_mesh_smoothing_pass(const BrickPlan& plan,
                                               const MeshSmoothingSettings& s,
                                               const Quantization& q,
                                               const std::vector<Index3>& bricks,
                                               const RawMeshStore& store, size_t max_in_flight,
                                               const PipelineHooks& hooks) {
  MeshSmoothingPassStats out;
  PipelineStats& stats = out.pipeline;
  const std::vector<uint64_t> keys = brick_keys(bricks);
  tbb::enumerable_thread_specific<Scratch> scratch;
  struct Times {
    double smooth = 0, finish = 0;
    size_t reverted = 0, local = 0;
  };
  tbb::enumerable_thread_specific<Times> times;
  BrickFeeder feeder(bricks, hooks);
  if (max_in_flight == 0) max_in_flight = 1;
  tbb::parallel_pipeline(
      max_in_flight,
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
                Times& t = times.local();
                auto t0 = Clock::now();
                size_t local = 0;
                t.reverted += smooth_brick(plan, s, q, keys, bricks, store, r->index,
                                           scratch.local(), r->mesh, &local);
                t.local = std::max(t.local, local);
                auto t1 = Clock::now();
                t.smooth += std::chrono::duration<double>(t1 - t0).count();
                if (hooks.finish) hooks.finish(*r);
                t.finish += since(t1);
                return r;
              }) &
          tbb::make_filter<BrickResult*, void>(
              tbb::filter_mode::serial_in_order,
              [&](BrickResult* r) { feeder.emit(r, stats); }));
  for (const Times& t : times) {
    stats.mesh_s += t.smooth;
    stats.finish_s += t.finish;
    out.reverted += t.reverted;
    out.max_local_vertices = std::max(out.max_local_vertices, t.local);
  }
  stats.max_in_flight = feeder.max_in_flight();
  stats.cancelled = feeder.cancelled();
  return out;
}

SmoothedRunStats run_bricks_smoothed(const BrickPlan& plan, const BrickStages& stages,
                                     const BrickSource& source, const MeshSmoothingSettings& s,
                                     double count_radius, const Quantization& q,
                                     size_t max_in_flight, uint64_t budget_bytes,
                                     const PipelineHooks& hooks) {
  SmoothedRunStats out;
  const std::vector<Index3>& bricks = source.bricks();
  RawMeshStore store(bricks.size());
  const bool weighted = s.method == MeshSmoothingMethod::weighted;
  PipelineHooks first;
  first.cancelled = hooks.cancelled;
  first.nodes = hooks.nodes;  // the field is computed in pass 1
  first.meshed = [&](BrickResult& b, const LatticeParticles& gathered) {
    std::vector<float> counts;
    if (weighted && !b.mesh.empty())
      weighted_neighbor_counts(plan.lattice, gathered, count_radius, b.mesh.positions, counts);
    store.put(b.index, std::move(b.mesh), std::move(counts));
    b.mesh.clear();
  };
  auto t0 = Clock::now();
  const PipelineStats p1 = run_bricks(plan, stages, source, max_in_flight, first);
  out.first_pass_wall_s = since(t0);
  out.store_bytes = store.bytes();
  PipelineStats& ps = out.pipeline;
  ps = p1;
  if (p1.cancelled) return out;
  out.pass_bytes_per_brick = std::max<uint64_t>(
      1, smoothing_pass_bytes_per_brick(plan, s, bricks, store));
  const uint64_t room = budget_bytes > out.store_bytes ? budget_bytes - out.store_bytes : 0;
  out.second_in_flight =
      std::clamp<size_t>(size_t(room / out.pass_bytes_per_brick), 1, std::max<size_t>(1, max_in_flight));
  auto t1 = Clock::now();
  const MeshSmoothingPassStats p2 =
      run_mesh_smoothing_pass(plan, s, q, bricks, store, out.second_in_flight, hooks);
  out.second_pass_wall_s = since(t1);
  out.smooth_s = p2.pipeline.mesh_s;
  out.reverted = p2.reverted;
  out.max_local_vertices = p2.max_local_vertices;
  ps.mesh_s = p1.mesh_s + p2.pipeline.mesh_s;
  ps.finish_s = p2.pipeline.finish_s;
  ps.emit_s = p2.pipeline.emit_s;
  ps.bricks = p2.pipeline.bricks;
  ps.bricks_with_triangles = p2.pipeline.bricks_with_triangles;
  ps.vertices = p2.pipeline.vertices;
  ps.triangles = p2.pipeline.triangles;
  ps.max_in_flight = std::max(p1.max_in_flight, p2.pipeline.max_in_flight);
  ps.cancelled = p2.pipeline.cancelled;
  return out;
}

}  // namespace surfstream
