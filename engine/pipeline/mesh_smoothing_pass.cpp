// The mesh-smoothing pass. See mesh_smoothing_pass.h.
#include "engine/pipeline/mesh_smoothing_pass.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <memory>
#include <mutex>
#include <numeric>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/global_control.h>
#include <tbb/task_arena.h>

#include "engine/error.h"
#include "engine/mesh/brick_mesh_codec.h"
#include "engine/mesh/constrained_smoothing.h"
#include "engine/mesh/vertex_adjacency.h"
#include "engine/mesh/vertex_normals.h"
#include "engine/particle_bins.h"
#include "engine/pipeline/thread_cpu_clock.h"

namespace surfstream {
namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

uint64_t mesh_bytes(const BrickMesh& m, std::span<const float> counts) {
  uint64_t attrs = 0;
  for (const VertexAttribute& a : m.attributes) attrs += a.values.size() * 4 + sizeof(a);
  return m.keys.size() * 8 + (m.positions.size() + m.normals.size()) * 4 +
         m.triangles.size() * 4 + counts.size() * 4 + attrs + sizeof(BrickMesh);
}

/// Indices (into bricks, keys = their pack_index3 keys) of the bricks in the brick box
/// [lo, hi], ascending.
void bricks_in_box(const std::vector<uint64_t>& keys, const Index3& lo, const Index3& hi,
                   std::vector<size_t>& out) {
  out.clear();
  for (int64_t z = lo[2]; z <= hi[2]; ++z)
    for (int64_t y = lo[1]; y <= hi[1]; ++y)
      for (int64_t x = lo[0]; x <= hi[0]; ++x) {
        const uint64_t k = pack_index3({x, y, z});
        auto it = std::lower_bound(keys.begin(), keys.end(), k);
        if (it != keys.end() && *it == k) out.push_back(size_t(it - keys.begin()));
      }
  std::sort(out.begin(), out.end());
}

/// The bricks (indices into bricks, ascending) of the box around group cube c, whose bricks are
/// [G·c, G·c + G) per axis, widened by `reach` bricks: those whose raw meshes the group reads.
void group_bricks_around(const std::vector<uint64_t>& keys, const Index3& c, int64_t G,
                         int64_t reach, std::vector<size_t>& out) {
  bricks_in_box(keys, {c[0] * G - reach, c[1] * G - reach, c[2] * G - reach},
                {c[0] * G + G - 1 + reach, c[1] * G + G - 1 + reach, c[2] * G + G - 1 + reach},
                out);
}

/// The non-empty ones of group_bricks_around.
void neighbourhood(const std::vector<uint64_t>& keys, const RawMeshStore& store, const Index3& c,
                   int64_t G, int64_t reach, std::vector<size_t>& out) {
  group_bricks_around(keys, c, G, reach, out);
  out.erase(std::remove_if(out.begin(), out.end(), [&](size_t j) { return store.empty(j); }),
            out.end());
}

/// The working-set estimate of group cube c: the decoded bytes of the raw meshes around it.
uint64_t neighbourhood_bytes(const std::vector<uint64_t>& keys, const RawMeshStore& store,
                             const Index3& c, int64_t G, int64_t reach, std::vector<size_t>& near) {
  neighbourhood(keys, store, c, G, reach, near);
  uint64_t sum = 0;
  for (size_t j : near) sum += store.bytes(j);
  return sum;
}

std::vector<uint64_t> brick_keys(const std::vector<Index3>& bricks) {
  std::vector<uint64_t> keys(bricks.size());
  for (size_t i = 0; i < bricks.size(); ++i) keys[i] = pack_index3(bricks[i]);
  return keys;
}

/// The pass's work units: groups of up to G³ bricks (G = smoothing_group_bricks), each a cube
/// of brick indices [G·g, G·g + G). members: indices into bricks, ascending per group; groups
/// ascending by pack_index3(g).
struct Groups {
  int64_t g = 1;
  std::vector<Index3> cube;                 ///< g per group
  std::vector<size_t> begin;                ///< cube.size() + 1 offsets into members
  std::vector<size_t> members;
};

Groups make_groups(const std::vector<Index3>& bricks, int64_t g) {
  Groups out;
  out.g = g;
  std::vector<std::pair<uint64_t, size_t>> by;  // (group key, brick index)
  by.reserve(bricks.size());
  for (size_t i = 0; i < bricks.size(); ++i) {
    const Index3& b = bricks[i];
    by.push_back({pack_index3({floor_div(b[0], g), floor_div(b[1], g), floor_div(b[2], g)}), i});
  }
  std::sort(by.begin(), by.end());
  for (size_t k = 0; k < by.size(); ++k) {
    if (k == 0 || by[k].first != by[k - 1].first) {
      out.cube.push_back(unpack_index3(by[k].first));
      out.begin.push_back(k);
    }
    out.members.push_back(by[k].second);
  }
  out.begin.push_back(by.size());
  return out;
}

/// Per brick (indexed like bricks): the coarse-cell sums of its owned raw mesh (coarse_fit.h).
struct CoarseSums {
  std::vector<std::vector<CoarseCell>> bricks;  ///< per brick, ascending by key
  CoarseOffsetMemo offsets;                     ///< the cells fitted so far
  /// run_bricks_smoothed: per brick, the groups left that read its sums; once none is, its
  /// sums and its cells' offsets are dropped (the window moves on, as the raw meshes' does).
  std::vector<uint32_t> readers;
  std::atomic<uint64_t> bytes{0};  ///< held now: the sums and (estimated) their offsets
  CoarseSums() = default;
  explicit CoarseSums(size_t n) : bricks(n) {}
  bool empty() const { return bricks.empty(); }
  /// The bytes one cell holds: its sums and (a hash-map node) its offset.
  static constexpr uint64_t kCellBytes = sizeof(CoarseCell) + 48;
  void release(size_t j) {
    offsets.erase(bricks[j]);
    bytes -= bricks[j].size() * kCellBytes;
    std::vector<CoarseCell>().swap(bricks[j]);
  }
};

/// The coarse sums of every brick of the store (decoded once each).
void coarse_sums_of_store(const BrickPlan& plan, const MeshSmoothingSettings& s,
                          const RawMeshStore& store, CoarseSums& out) {
  out.bricks.assign(store.size(), {});
  if (!coarse_fit_on(s)) return;
  tbb::parallel_for(size_t(0), store.size(), [&](size_t i) {
    if (store.empty(i)) return;
    BrickMesh m;
    std::vector<float> counts;
    std::vector<uint8_t> rec;
    store.get(i, m, counts, rec);
    coarse_cell_sums(plan.lattice, m, s.coarse.cell, out.bricks[i]);
  });
}

struct Scratch {
  std::vector<size_t> near;
  std::vector<uint8_t> record;
  BrickMeshCutScratch cut;
  LocalMesh local;
  std::vector<uint8_t> target, decide, want;
  std::vector<uint32_t> delta;
  std::vector<float> smoothed, final_pos, normals;
  std::vector<uint32_t> local_of;
  std::vector<size_t> trim;  // bricks to trim after a group (run_bricks_smoothed)
};

/// Smooths the neighbourhood of the group cube [G·g, G·g + G) once and writes the smoothed
/// owned mesh of every brick members[k] into *outs[k]. Returns the number of owned vertices the
/// collapse rule reverted. Every target vertex's result is exact (mesh_smoothing.h), so the
/// output does not depend on G.
size_t smooth_group(const BrickPlan& plan, const MeshSmoothingSettings& s, const Quantization& q,
                    const std::vector<uint64_t>& keys, const std::vector<Index3>& bricks,
                    const RawMeshStore& store, const Index3& cube, int64_t G,
                    std::span<const size_t> members, std::span<BrickMesh* const> outs,
                    Scratch& w, size_t* local_vertices, const BrickSource* particles,
                    CoarseSums* coarse) {
  bool any = false;
  std::vector<float> no_counts;
  for (size_t k = 0; k < members.size(); ++k) {
    if (store.empty(members[k])) {
      outs[k]->clear();
      continue;
    }
    store.get(members[k], *outs[k], no_counts, w.record);
    any = true;
  }
  if (!any || !needs_mesh_pass(s)) return 0;
  const int64_t ring = mesh_ring_cells(s);
  // Margins (in nodes, around the cube's owned vertices; mesh_ring_cells derives the ring):
  // K normal-smoothing steps read the normals within K rings; area normals there read the
  // final positions within P = K + 1 rings; deciding those (collapse rule) reads the exact
  // smoothed positions within M more.
  const int64_t n = s.iterations, k_nrm = std::max(0, s.normal_smoothing);
  const int64_t p_pos = exact_position_rings(s);
  const int64_t m = collapse_margin_cells(s);
  const bool need_raw_normals = !s.area_normals && k_nrm > 0;
  const int64_t B = plan.brick_cells, span = G * B;
  const Index3 b_lo{cube[0] * G, cube[1] * G, cube[2] * G};
  neighbourhood(keys, store, cube, G, mesh_ring_bricks(s, plan.brick_cells), w.near);
  const bool weighted = uses_neighbor_counts(s);
  // Triangles of every cell within `ring` cells of the cube's cells. A triangle's cell c has,
  // per axis, c or c + 1 as the smallest lower-node index of its vertices' edges: accept that
  // estimate in [lo, hi + 1] (a superset is harmless: every triangle is a real one).
  const Index3 c0 = plan.first_cell(b_lo);
  Index3 lo, hi;
  for (int a = 0; a < 3; ++a) {
    lo[a] = c0[a] - ring;
    hi[a] = c0[a] + span - 1 + ring + 1;
  }
  // Each neighbour is decoded already cut to its kept triangles (and their vertices, still
  // ascending), so only the ring's part of the neighbourhood is held; stitching the cut meshes
  // gives what stitching the whole ones with that triangle test would.
  // The cuts are appended one after the other into one set of arrays (no copy per neighbour),
  // then merged by key (stitch_mesh_parts).
  {
    MeshParts parts;
    {
      // Room for every neighbour's whole mesh up front: the cuts then append without growth
      // copies. The cuts keep about 0.6 of that; the unused capacity is never written, so its
      // pages are not touched.
      size_t nv = 0, nt = 0;
      for (size_t j : w.near) nv += store.vertex_count(j), nt += store.triangle_count(j);
      parts.mesh.keys.reserve(nv);
      parts.mesh.positions.reserve(3 * nv);
      if (need_raw_normals) parts.mesh.normals.reserve(3 * nv);
      if (weighted) parts.counts.reserve(nv);
      parts.mesh.triangles.reserve(3 * nt);
      parts.begin.reserve(w.near.size() + 1);
    }
    bool all_normals = need_raw_normals;
    for (size_t t = 0; t < w.near.size(); ++t) {
      const size_t before = parts.mesh.keys.size();
      const unsigned has = store.append_cut(w.near[t], lo, hi, need_raw_normals, weighted,
                                            parts.mesh, parts.counts, w.record, w.cut);
      if (parts.mesh.keys.size() > before && !(has & 1)) all_normals = false;
      parts.begin.push_back(uint32_t(parts.mesh.keys.size()));
    }
    // Normals when every cut with vertices has them.
    bool any = false;
    for (size_t t = 0; t + 1 < parts.begin.size(); ++t) any |= parts.begin[t + 1] > parts.begin[t];
    stitch_mesh_parts(parts, all_normals && any, weighted, w.local);
    // The cuts are in the stitched mesh now: freed (end of scope) before the smoothing
    // buffers exist.
  }
  const LocalMesh& L = w.local;
  const size_t nv = L.keys.size();
  if (local_vertices) *local_vertices = nv;
  // δ(v): how many nodes v's edge lies outside the cube's owned vertices, per axis the larger
  // of (c0 − 1) − node and node − (c0 + span), at least 0 (owned vertices have δ = 0; a 1-ring
  // neighbour has δ at most one more).
  w.delta.resize(nv);
  for (size_t v = 0; v < nv; ++v) {
    const Index3 nd = edge_key_node(L.keys[v]);
    int64_t d = 0;
    for (int a = 0; a < 3; ++a) d = std::max({d, c0[a] - 1 - nd[a], nd[a] - (c0[a] + span)});
    w.delta[v] = uint32_t(std::min<int64_t>(d, UINT32_MAX));
  }
  auto within = [&](std::vector<uint8_t>& flag, int64_t d) {
    flag.resize(nv);
    for (size_t v = 0; v < nv; ++v) flag[v] = int64_t(w.delta[v]) <= d;
  };
  // Local index of every owned vertex, members in order.
  w.local_of.clear();
  for (size_t k = 0; k < members.size(); ++k) {
    // The owned keys ascend, as the stitched ones: one forward scan per member.
    const BrickMesh& own = *outs[k];
    size_t l = 0;
    for (size_t v = 0; v < own.vertex_count(); ++v) {
      while (l < nv && L.keys[l] < own.keys[v]) ++l;
      w.local_of.push_back(uint32_t(l));
    }
  }
  const bool smoothing = n > 0;
  // The largest buffers live only while this group is worked on (the pass's memory is that of
  // the groups in flight, not of the largest group each thread ever saw).
  struct Transient {
    VertexLists adjacency, incident;
    MeshSmoothingWorkspace smooth_ws;
    CollisionWorkspace collide_ws;
  } tw;
  // Without normal smoothing nothing reads the adjacency after smoothing: the smoothing takes
  // the 1-rings of only the vertices that move, from the triangles.
  const bool lazy = smoothing && k_nrm == 0;
  if ((smoothing || k_nrm > 0) && !lazy) build_vertex_neighbours(nv, L.triangles, tw.adjacency);
  // Only area normals read the stitched triangles again (the owned ones are in outs).
  if (!s.area_normals && !lazy) std::vector<uint32_t>().swap(w.local.triangles);
  size_t reverted = 0;
  std::span<const float> final_pos = L.positions;
  if (smoothing) {
    // Exact vertices: every vertex whose final position is needed (within P) or that could
    // quantize onto one (M more).
    within(w.target, m);
    // Constrained smoothing: the particles near every vertex that moves (those lie within
    // N − 1 rings of the targets, so δ ≤ M + N − 1).
    EnvelopeParticles envelope;
    if (constrained_smoothing(s)) {
      if (!particles)
        throw Error(Stage::mesh, "constrained smoothing needs the frame's particles");
      within(w.want, m + n);
      gather_envelope_particles(*particles, plan, s, L.positions, w.want, envelope);
      tw.smooth_ws.envelope = &envelope;
    }
    // The coarse stage (coarse_fit.h): the offsets of every vertex that moves, from the
    // coarse sums of the bricks within coarse_ring_cells.
    std::vector<double> offsets;
    std::vector<float> weights;  // the coarse stage's per-vertex weights (when on)
    if (coarse_fit_on(s)) {
      if (!coarse) throw Error(Stage::mesh, "the coarse fit needs the bricks' coarse sums");
      const int64_t cr = coarse_ring_cells(s), C = s.coarse.cell;
      Index3 clo, chi;
      for (int a = 0; a < 3; ++a) {
        clo[a] = floor_div(c0[a] - cr, C);
        chi[a] = floor_div(c0[a] + span - 1 + cr, C);
      }
      CoarseFit fit(s.coarse, &coarse->offsets);
      std::vector<size_t> around;
      group_bricks_around(keys, cube, G, (cr + B - 1) / B, around);
      for (size_t j : around) fit.add(coarse->bricks[j], clo, chi);
      offsets.assign(3 * nv, 0.0);
      const double inv = 1.0 / plan.lattice.dx;
      const double lim = s.max_displacement_cells;
      // Constrained smoothing keeps its band instead (raw may lie out of it).
      if (s.coarse.misfit_hi > 0.0 && !constrained_smoothing(s)) weights.assign(nv, 1.0f);
      for (size_t v = 0; v < nv; ++v) {
        if (int64_t(w.delta[v]) > m + n) continue;
        std::array<double, 3> x;
        for (int a = 0; a < 3; ++a)
          x[size_t(a)] = (double(L.positions[3 * v + a]) - plan.lattice.anchor[a]) * inv;
        // Only the target vertices' weights are used (after the steps).
        const std::array<double, 4> d =
            fit.offset(x, !weights.empty() && int64_t(w.delta[v]) <= m);
        for (int a = 0; a < 3; ++a)
          offsets[3 * v + a] = std::clamp(d[size_t(a)], -lim, lim) * plan.lattice.dx;
        if (!weights.empty()) weights[v] = float(d[3]);
      }
      tw.smooth_ws.offsets = &offsets;
    }
    if (lazy) {
      smooth_mesh_from_triangles(w.local, s, plan.lattice.dx, w.target, w.smoothed, tw.smooth_ws,
                                 !s.area_normals);
    } else {
      smooth_mesh(L, tw.adjacency, s, plan.lattice.dx, w.target, w.smoothed, tw.smooth_ws,
                  k_nrm == 0);
    }
    tw.smooth_ws = MeshSmoothingWorkspace();
    envelope = EnvelopeParticles();
    // Where the coarse stage's sphere does not fit (weight < 1: edges, rims) the smoothed
    // position goes back towards the raw one (a function of the vertex and the frame's sums:
    // exact like the smoothed one).
    if (!weights.empty())
      for (size_t v = 0; v < nv; ++v)
        if (w.target[v] && weights[v] < 1.0f)
          for (int a = 0; a < 3; ++a) {
            const double r = L.positions[3 * v + a];
            w.smoothed[3 * v + a] =
                float(r + double(weights[v]) * (double(w.smoothed[3 * v + a]) - r));
          }
    // Decide every vertex within P; count only the owned ones (2 = decide, 1 = also count).
    within(w.decide, p_pos);
    for (uint8_t& d : w.decide) d *= 2;
    for (uint32_t l : w.local_of) w.decide[l] = 1;
    reverted = resolve_quantization_collisions(L, w.smoothed, q, w.target, w.decide, w.final_pos,
                                               tw.collide_ws);
    final_pos = w.final_pos;
  }
  // Normals of the vertices within K rings (area: at the final positions, which are decided
  // within K + 1), then K smoothing steps for the owned ones.
  const bool normals = s.area_normals || k_nrm > 0;
  if (s.area_normals) {
    build_vertex_triangles(nv, L.triangles, tw.incident);
    w.normals.assign(3 * nv, 0.0f);
    within(w.want, k_nrm);
    area_weighted_normals(final_pos, L.triangles, tw.incident, w.want, L.positions, w.normals);
  } else if (normals) {
    w.normals.assign(L.normals.begin(), L.normals.end());
  }
  const bool with_normals = normals && w.normals.size() == 3 * nv;
  if (with_normals && k_nrm > 0) {
    within(w.want, 0);
    smooth_normals(tw.adjacency, int(k_nrm), w.want, w.normals);
  }
  size_t at = 0;
  for (size_t k = 0; k < members.size(); ++k) {
    BrickMesh& out = *outs[k];
    if (with_normals) out.normals.resize(out.positions.size());
    for (size_t v = 0; v < out.vertex_count(); ++v, ++at) {
      const size_t l = w.local_of[at];
      for (int a = 0; a < 3; ++a) {
        out.positions[3 * v + a] = final_pos[3 * l + a];
        if (with_normals) out.normals[3 * v + a] = w.normals[3 * l + a];
      }
    }
  }
  return reverted;
}

}  // namespace

RawMeshStore::RawMeshStore(const Lattice& lattice, size_t bricks, uint64_t resident_budget,
                           RecordSpill* spill)
    : lattice_(lattice),
      resident_budget_(resident_budget),
      spill_(spill),
      records_(bricks),
      on_disk_(bricks, 0),
      decoded_bytes_(bricks, 0),
      vertices_(bricks, 0),
      triangles_(bricks, 0),
      released_(bricks, 0) {}

void RawMeshStore::put(size_t i, const BrickMesh& mesh, std::span<const float> counts) {
  vertices_[i] = mesh.vertex_count();
  triangles_[i] = mesh.triangle_count();
  decoded_bytes_[i] = mesh_bytes(mesh, counts);
  if (mesh.empty()) return;
  std::vector<uint8_t> rec;
  encode_brick_mesh(lattice_, mesh, counts, rec);
  rec.shrink_to_fit();
  const uint64_t n = rec.size();
  total_ += n;
  // Reserve the bytes first, so concurrent puts never overshoot the budget together.
  uint64_t now = resident_.load();
  bool fits;
  do {
    fits = !spill_ || now + n <= resident_budget_;
  } while (fits && !resident_.compare_exchange_weak(now, now + n));
  if (!fits) {
    spilled_ += spill_->write(i, rec);
    ++spilled_records_;
    on_disk_[i] = 1;
    return;
  }
  const uint64_t after = now + n;
  uint64_t peak = peak_.load();
  while (after > peak && !peak_.compare_exchange_weak(peak, after)) {}
  auto held = std::make_shared<const std::vector<uint8_t>>(std::move(rec));
  std::lock_guard<std::mutex> lock(records_m_);
  records_[i] = std::move(held);
}

void RawMeshStore::release(size_t i) {
  released_[i] = 1;
  if (on_disk_[i]) return;
  Record gone;
  std::lock_guard<std::mutex> lock(records_m_);
  if (!records_[i]) return;
  resident_ -= records_[i]->size();
  gone = std::move(records_[i]);
}

void RawMeshStore::trim(size_t i, const Index3& lo, const Index3& hi,
                        BrickMeshCutScratch& scratch) {
  if (triangles_[i] == 0 || on_disk_[i]) return;
  Record old;
  {
    std::lock_guard<std::mutex> lock(records_m_);
    old = records_[i];
  }
  if (!old) return;
  BrickMesh cut;
  std::vector<float> extra;
  decode_brick_mesh_cut(lattice_, *old, lo, hi, true, true, cut, extra, scratch);
  std::vector<uint8_t> rec;
  // A cut without triangles keeps an empty mesh's record (nothing to read; a cut decodes it
  // to the same empty arrays).
  encode_brick_mesh(lattice_, cut, extra, rec);
  if (rec.size() >= old->size()) return;
  rec.shrink_to_fit();
  auto smaller = std::make_shared<const std::vector<uint8_t>>(std::move(rec));
  std::lock_guard<std::mutex> lock(records_m_);
  if (records_[i] != old) return;
  resident_ -= old->size() - smaller->size();
  records_[i] = std::move(smaller);
}

std::span<const uint8_t> RawMeshStore::record(size_t i, std::vector<uint8_t>& scratch,
                                              Record& hold) const {
  if (triangles_[i] == 0) return {};
  if (released_[i]) throw Error(Stage::mesh, "raw mesh store: a released record was read");
  if (!on_disk_[i]) {
    std::lock_guard<std::mutex> lock(records_m_);
    hold = records_[i];
    return hold ? std::span<const uint8_t>(*hold) : std::span<const uint8_t>();
  }
  spill_->read(i, scratch);
  return scratch;
}

void RawMeshStore::get(size_t i, BrickMesh& mesh, std::vector<float>& counts,
                       std::vector<uint8_t>& scratch) const {
  Record hold;
  const std::span<const uint8_t> rec = record(i, scratch, hold);
  if (rec.empty()) {
    mesh.clear();
    counts.clear();
    return;
  }
  decode_brick_mesh(lattice_, rec, mesh, counts);
}

unsigned RawMeshStore::append_cut(size_t i, const Index3& lo, const Index3& hi, bool normals,
                                  bool counts, BrickMesh& mesh, std::vector<float>& out_counts,
                                  std::vector<uint8_t>& scratch, BrickMeshCutScratch& cut) const {
  Record hold;
  const std::span<const uint8_t> rec = record(i, scratch, hold);
  if (rec.empty()) return 0;
  return append_brick_mesh_cut(lattice_, rec, lo, hi, normals, counts, mesh, out_counts, cut);
}

int64_t smoothing_group_bricks(const MeshSmoothingSettings& s, int brick_cells) {
  const int64_t ring = mesh_ring_cells(s);
  if (ring <= 0 || brick_cells <= 0) return 1;
  // At least 2: every group decodes its whole brick neighbourhood ((G + 2)³ bricks for a ring
  // of one brick), so single bricks would decode each neighbour 27 times for a thin ring.
  return std::clamp<int64_t>((4 * ring + brick_cells - 1) / brick_cells, 2, 4);
}

uint64_t smoothing_pass_bytes_per_group(const BrickPlan& plan, const MeshSmoothingSettings& s,
                                        const std::vector<Index3>& bricks,
                                        const RawMeshStore& store, int64_t group_bricks) {
  const std::vector<uint64_t> keys = brick_keys(bricks);
  const Groups groups = make_groups(bricks, std::max<int64_t>(1, group_bricks));
  const int64_t G = groups.g;
  std::vector<size_t> near;
  uint64_t most = 0;
  const int64_t reach = mesh_ring_bricks(s, plan.brick_cells);
  for (size_t gi = 0; gi < groups.cube.size(); ++gi) {
    uint64_t own = 0;
    for (size_t k = groups.begin[gi]; k < groups.begin[gi + 1]; ++k)
      own += store.bytes(groups.members[k]);
    if (own == 0) continue;
    const uint64_t sum = neighbourhood_bytes(keys, store, groups.cube[gi], G, reach, near);
    // Constrained smoothing adds per moving vertex its candidates (~16 × 4 B), raw double
    // position and violation (32 B) and the particles near it: ~3× the raw mesh's bytes.
    const uint64_t envelope = constrained_smoothing(s) ? 3 * sum : 0;
    most = std::max(most, 6 * sum + 2 * own + envelope);
  }
  return most;
}

size_t smooth_one_brick(const BrickPlan& plan, const MeshSmoothingSettings& s,
                        const Quantization& q, const std::vector<Index3>& bricks,
                        const RawMeshStore& store, size_t i, BrickMesh& out,
                        size_t* local_vertices, const BrickSource* particles) {
  Scratch w;
  const size_t members[1] = {i};
  BrickMesh* outs[1] = {&out};
  CoarseSums coarse;
  coarse_sums_of_store(plan, s, store, coarse);
  return smooth_group(plan, s, q, brick_keys(bricks), bricks, store, bricks[i], 1, members, outs,
                      w, local_vertices, particles, &coarse);
}

MeshSmoothingPassStats run_mesh_smoothing_pass(const BrickPlan& plan,
                                               const MeshSmoothingSettings& s,
                                               const Quantization& q,
                                               const std::vector<Index3>& bricks,
                                               const RawMeshStore& store, size_t max_in_flight,
                                               const PipelineHooks& hooks,
                                               int64_t group_bricks,
                                               const BrickSource* particles) {
  MeshSmoothingPassStats out;
  PipelineStats& stats = out.pipeline;
  const std::vector<uint64_t> keys = brick_keys(bricks);
  const Groups groups = make_groups(bricks, std::max<int64_t>(1, group_bricks));
  CoarseSums coarse;
  coarse_sums_of_store(plan, s, store, coarse);
  tbb::enumerable_thread_specific<Scratch> scratch;
  struct Times {
    double smooth = 0, finish = 0;
    size_t reverted = 0, local = 0;
  };
  tbb::enumerable_thread_specific<Times> times;
  BrickFeeder feeder(bricks, hooks);
  if (max_in_flight == 0) max_in_flight = 1;
  struct Unit {
    size_t group = 0;
    std::vector<size_t> members;      // bricks of the group that are not skipped
    std::vector<BrickResult*> results;
  };
  size_t next_group = 0;
  tbb::parallel_pipeline(
      max_in_flight,
      tbb::make_filter<void, Unit*>(
          tbb::filter_mode::serial_in_order,
          [&](tbb::flow_control& fc) -> Unit* {
            for (; next_group < groups.cube.size(); ++next_group) {
              auto u = std::make_unique<Unit>();
              u->group = next_group;
              for (size_t k = groups.begin[next_group]; k < groups.begin[next_group + 1]; ++k)
                if (!feeder.skipped(groups.members[k])) u->members.push_back(groups.members[k]);
              if (u->members.empty()) continue;
              if (feeder.poll_cancelled()) break;
              for (size_t i : u->members) u->results.push_back(feeder.take(i));
              ++next_group;
              return u.release();
            }
            fc.stop();
            return nullptr;
          }) &
          tbb::make_filter<Unit*, Unit*>(
              tbb::filter_mode::parallel,
              [&](Unit* u) -> Unit* {
                Times& t = times.local();
                const double t0 = thread_cpu_seconds();
                size_t local = 0;
                std::vector<BrickMesh*> outs;
                for (BrickResult* r : u->results) outs.push_back(&r->mesh);
                t.reverted += smooth_group(plan, s, q, keys, bricks, store,
                                           groups.cube[u->group], groups.g, u->members, outs,
                                           scratch.local(), &local, particles, &coarse);
                scratch.local() = Scratch();  // as in run_bricks_smoothed
                t.local = std::max(t.local, local);
                const double t1 = thread_cpu_seconds();
                t.smooth += t1 - t0;
                for (BrickResult* r : u->results) feeder.finish(*r);
                t.finish += thread_cpu_seconds() - t1;
                return u;
              }) &
          tbb::make_filter<Unit*, void>(tbb::filter_mode::serial_in_order, [&](Unit* u) {
            std::unique_ptr<Unit> owned(u);
            for (BrickResult* r : u->results) feeder.emit(r, stats);
          }));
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
                                     BrickSource& source, const MeshSmoothingSettings& s,
                                     double count_radius, const Quantization& q,
                                     size_t max_in_flight, uint64_t budget_bytes,
                                     const PipelineHooks& hooks, uint64_t store_budget,
                                     RecordSpill* spill,
                                     const std::function<void()>& between_passes) {
  SmoothedRunStats out;
  const std::vector<Index3>& bricks = source.bricks();
  RawMeshStore store(plan.lattice, bricks.size(), store_budget, spill);
  const bool weighted = uses_neighbor_counts(s);
  // Single bricks (G = 1): a group of G³ bricks needs (G + 2·ring bricks) layers of raw meshes
  // alive and a working set ~G² times a brick's, and the passes overlap, so the peak is pass 1's
  // plus one group's. Larger groups re-smooth less of the ring (fewer instructions: +33 % for
  // G = 1 on a 100k-particle ball) but on the 1M-particle dam break G = 2 took 1.4× the peak
  // RSS of G = 1 for the same CPU time.
  const int64_t G = 1;
  const int64_t reach = mesh_ring_bricks(s, plan.brick_cells);
  // A group is ready once every brick layer within its reach is meshed: the raw meshes' ring
  // and, with the coarse fit, the bricks whose coarse sums it reads (freed once read by the
  // last group that needs them).
  const int64_t ready_reach = mesh_pass_reach_bricks(s, plan.brick_cells);
  CoarseSums coarse(coarse_fit_on(s) ? bricks.size() : 0);
  out.group_bricks = G;
  const std::vector<uint64_t> keys = brick_keys(bricks);
  const Groups groups = make_groups(bricks, G);
  const size_t threads = std::max<size_t>(
      1, std::min<size_t>(size_t(tbb::this_task_arena::max_concurrency()),
                          tbb::global_control::active_value(
                              tbb::global_control::max_allowed_parallelism)));
  if (max_in_flight == 0) max_in_flight = 1;

  // Slabs: brick layers along the axis with the most of them (z on ties: pack order).
  int axis = 2;
  Index3 lo{0, 0, 0}, hi{-1, -1, -1};
  if (!bricks.empty()) {
    lo = hi = bricks[0];
    for (const Index3& b : bricks)
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min(lo[a], b[a]);
        hi[a] = std::max(hi[a], b[a]);
      }
    for (int a : {1, 0})
      if (hi[a] - lo[a] > hi[axis] - lo[axis]) axis = a;
  }
  const size_t layers = bricks.empty() ? 0 : size_t(hi[axis] - lo[axis] + 1);
  // Pass 1 feeds layer after layer (pack order within one).
  std::vector<size_t> order(bricks.size());
  std::iota(order.begin(), order.end(), size_t(0));
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t x, size_t y) { return bricks[x][axis] < bricks[y][axis]; });
  std::vector<size_t> layer_total(layers, 0), layer_done(layers, 0);
  std::vector<std::vector<size_t>> layer_bricks(layers);
  for (size_t i : order) {
    if (hooks.skip_raw && hooks.skip_raw(i)) continue;  // never meshed: no layer waits for it
    ++layer_total[size_t(bricks[i][axis] - lo[axis])];
    layer_bricks[size_t(bricks[i][axis] - lo[axis])].push_back(i);
  }
  // Group layers: groups whose cube has the same coordinate along the axis (ascending).
  const int64_t glo = bricks.empty() ? 0 : floor_div(lo[axis], G);
  const size_t glayers = bricks.empty() ? 0 : size_t(floor_div(hi[axis], G) - glo + 1);
  std::vector<std::vector<size_t>> glayer_groups(glayers);
  for (size_t gi = 0; gi < groups.cube.size(); ++gi)
    glayer_groups[size_t(groups.cube[gi][axis] - glo)].push_back(gi);

  // Readers of brick j: the groups whose brick neighbourhood (the cube ± reach) holds it;
  // `below`: those of them whose lowest brick layer is j's or an earlier one. Once its below
  // readers are done, j's record is trimmed to what the later ones cut from it (their cell
  // boxes all start at or beyond the next brick layer's first cell − ring), and once all are,
  // it is freed: the store's window is a few layers of bricks, each freed as soon as the groups
  // around it are done, not when the whole next group layer is.
  const int64_t ring = mesh_ring_cells(s);
  std::vector<uint32_t> readers(bricks.size(), 0), below(bricks.size(), 0);
  std::vector<size_t> around;
  for (size_t gi = 0; gi < groups.cube.size(); ++gi) {
    group_bricks_around(keys, groups.cube[gi], G, reach, around);
    for (size_t j : around) {
      ++readers[j];
      if (groups.cube[gi][axis] * G <= bricks[j][axis]) ++below[j];
    }
  }
  std::vector<size_t> layer_released(layers, 0);
  // Readers of brick j's coarse sums: the groups within the coarse reach of it.
  const int64_t coarse_reach =
      coarse.empty() ? 0 : (coarse_ring_cells(s) + plan.brick_cells - 1) / plan.brick_cells;
  if (!coarse.empty()) {
    coarse.readers.assign(bricks.size(), 0);
    for (size_t gi = 0; gi < groups.cube.size(); ++gi) {
      group_bricks_around(keys, groups.cube[gi], G, coarse_reach, around);
      for (size_t j : around) ++coarse.readers[j];
    }
  }

  // Shared state (under `m`): complete = leading brick layers fully meshed; next_gl = next
  // group layer to queue; released = leading brick layers whose raw meshes are all freed.
  std::mutex m, emit_m;
  std::condition_variable group_done;  // under m: a group finished (active, released changed)
  size_t complete = 0, next_gl = 0, released = 0, active = 0;
  size_t stored = 0;  // brick layers up to the farthest one with a stored (meshed) brick
  std::deque<size_t> ready;
  // Group layer gl needs the brick layers up to (glo + gl)·G + G − 1 + ready_reach.
  auto queue_ready = [&] {
    while (next_gl < glayers) {
      const int64_t need = (glo + int64_t(next_gl)) * G + G - 1 + ready_reach - lo[axis];
      if (int64_t(complete) <= std::min<int64_t>(need, int64_t(layers) - 1)) break;
      for (size_t gi : glayer_groups[next_gl]) ready.push_back(gi);
      ++next_gl;
    }
  };
  // Group gi is done (under m): its bricks around lose a reader; those left with only later
  // readers go to `trim` (trimmed by the caller, outside the lock), those left with none are
  // freed.
  auto group_finished = [&](size_t gi, std::vector<size_t>& trim) {
    group_bricks_around(keys, groups.cube[gi], G, reach, around);
    for (size_t j : around) {
      if (groups.cube[gi][axis] * G <= bricks[j][axis] && --below[j] == 0 && readers[j] > 1)
        trim.push_back(j);
      if (--readers[j] > 0) continue;
      store.release(j);
      if (!(hooks.skip_raw && hooks.skip_raw(j)))  // a skipped brick is in no layer's total
        ++layer_released[size_t(bricks[j][axis] - lo[axis])];
    }
    while (released < layers && layer_released[released] == layer_total[released]) ++released;
    if (!coarse.empty()) {
      group_bricks_around(keys, groups.cube[gi], G, coarse_reach, around);
      for (size_t j : around)
        if (--coarse.readers[j] == 0) coarse.release(j);
    }
  };
  // Keeps of brick j what the groups of later layers cut: from the next brick layer's first
  // cell − ring along the axis (the whole brick across it).
  auto trim = [&](const std::vector<size_t>& js, BrickMeshCutScratch& cut) {
    for (size_t j : js) {
      Index3 next = bricks[j];
      ++next[axis];
      const Index3 c0 = plan.first_cell(bricks[j]);
      Index3 box_lo, box_hi;
      for (int a = 0; a < 3; ++a) {
        box_lo[a] = c0[a] - 1;
        box_hi[a] = c0[a] + plan.brick_cells + 1;
      }
      box_lo[axis] = plan.first_cell(next)[axis] - ring;
      store.trim(j, box_lo, box_hi, cut);
    }
  };

  PipelineStats p2;
  BrickFeeder feeder(bricks, hooks);
  tbb::enumerable_thread_specific<Scratch> scratch;
  struct Times {
    double smooth = 0, finish = 0, smooth_second = 0;
    size_t reverted = 0, local = 0, groups = 0, groups_second = 0;
  };
  tbb::enumerable_thread_specific<Times> times;
  std::atomic<bool> stop{false}, second{false};
  // Smooths, finishes and emits group gi (its bricks that are not skipped).
  auto run_group = [&](size_t gi) {
    std::vector<size_t> members;
    for (size_t k = groups.begin[gi]; k < groups.begin[gi + 1]; ++k)
      if (!feeder.skipped(groups.members[k])) members.push_back(groups.members[k]);
    if (members.empty()) return;
    {
      std::lock_guard<std::mutex> lock(emit_m);
      if (stop.load() || feeder.poll_cancelled()) {
        stop = true;
        return;
      }
    }
    std::vector<BrickResult*> results;
    std::vector<BrickMesh*> outs;
    for (size_t i : members) {
      results.push_back(feeder.take(i));
      outs.push_back(&results.back()->mesh);
    }
    Times& t = times.local();
    Scratch& w = scratch.local();
    const double t0 = thread_cpu_seconds();
    size_t local = 0;
    t.reverted += smooth_group(plan, s, q, keys, bricks, store, groups.cube[gi], G, members, outs,
                               w, &local, &source, &coarse);
    // The group's stitched mesh and position buffers go with it: kept per thread, the largest
    // group each thread ever saw stayed allocated under the encodes and under pass 1's bricks
    // (~7 MB of peak on the 1M dam break).
    w = Scratch();
    t.local = std::max(t.local, local);
    const double t1 = thread_cpu_seconds();
    t.smooth += t1 - t0;
    ++t.groups;
    if (second.load()) {
      t.smooth_second += t1 - t0;
      ++t.groups_second;
    }
    for (BrickResult* r : results) feeder.finish(*r);
    t.finish += thread_cpu_seconds() - t1;
    std::lock_guard<std::mutex> lock(emit_m);
    for (BrickResult* r : results) feeder.emit(r, p2);
  };
  // Runs ready groups while fewer than `limit` are active. Beside pass 1 (beside_first) a
  // thread stops taking groups once every brick is meshed: the groups left then (the last
  // brick layers' and their ring's, which become ready all at once) run in parallel after
  // run_bricks returns, instead of one after the other on the thread that meshed the last brick
  // while the others wait for it.
  // `second`: a group may start beside a running one only if both are estimated to need no
  // more than the largest group run so far alone (estimate: the decoded bytes of the raw meshes
  // around the group, which its working set grows with).
  uint64_t running_estimate = 0, largest_estimate = 0;  // under m
  std::vector<size_t> near_estimate;                    // under m
  auto drain = [&](size_t limit, bool beside_first, bool second) {
    size_t ran = 0;
    for (;;) {
      size_t gi;
      uint64_t estimate = 0;
      {
        std::lock_guard<std::mutex> lock(m);
        if (ready.empty() || active >= limit || (beside_first && complete == layers)) return ran;
        gi = ready.front();
        estimate = neighbourhood_bytes(keys, store, groups.cube[gi], G, reach, near_estimate);
        if (second && active > 0 && running_estimate + estimate > largest_estimate) return ran;
        ready.pop_front();
        ++active;
        running_estimate += estimate;
        largest_estimate = std::max(largest_estimate, estimate);
      }
      run_group(gi);
      ++ran;
      Scratch& w = scratch.local();
      w.trim.clear();
      {
        std::lock_guard<std::mutex> lock(m);
        --active;
        running_estimate -= estimate;
        group_finished(gi, w.trim);
        group_done.notify_all();
      }
      trim(w.trim, w.cut);
    }
  };
  // Beside pass 1 one thread smooths at a time while the others mesh. When the meshing runs
  // ahead (more brick layers alive in the store, up to the farthest one with a stored brick,
  // than the 2·reach + 1 a group layer reads, plus one being filled; the emit stage runs out of
  // order, so one slow brick no longer holds the others back), a thread that has finished a
  // brick smooths a second group instead, if that group and the running one are estimated to
  // need no more than the largest group so far (its field buffers are freed: release_scratch),
  // or else waits for a group or a brick to finish before it takes the next one: the store's
  // window stays a few layers wide instead of growing towards the whole frame. The wait is
  // bounded (a safety valve: a thread that times out goes back to meshing).
  const size_t window = size_t(2 * ready_reach + 2);
  auto smooth_beside_first = [&] {
    for (;;) {
      drain(1, true, false);
      std::unique_lock<std::mutex> lock(m);
      auto caught_up = [&] {
        return stored - released <= window || complete == layers || stop.load();
      };
      if (caught_up()) return;
      if (active == 0 && !ready.empty()) continue;  // a group is ready: smooth it here
      if (!ready.empty()) {
        // Rather than wait, smooth a second group if it is small enough.
        lock.unlock();
        if (drain(2, true, true) > 0) continue;
        lock.lock();
        if (caught_up()) return;
      }
      const size_t seen_complete = complete, seen_released = released;
      if (!group_done.wait_for(lock, std::chrono::milliseconds(50), [&] {
            return caught_up() || complete != seen_complete || released != seen_released ||
                   (active == 0 && !ready.empty());
          }))
        return;
    }
  };

  PipelineHooks first;
  first.cancelled = hooks.cancelled;
  first.skip = hooks.skip_raw;
  first.particle_bin = hooks.particle_bin;
  first.reduce_node_reach = hooks.reduce_node_reach;
  first.nodes = hooks.nodes;  // the field is computed in pass 1
  first.meshed = [&](BrickResult& b, const LatticeParticles& gathered) {
    // Per-vertex particle quantities of the caller (e.g. vertex attributes) are taken at the
    // raw marching-cubes positions and travel with the vertex through pass 2.
    if (hooks.meshed) hooks.meshed(b, gathered);
    std::vector<float> counts;
    if (weighted && !b.mesh.empty())
      weighted_neighbor_counts(plan.lattice, gathered, count_radius, b.mesh.positions, counts);
    if (!coarse.empty()) {
      coarse_cell_sums(plan.lattice, b.mesh, s.coarse.cell, coarse.bricks[b.index]);
      coarse.bytes += coarse.bricks[b.index].size() * CoarseSums::kCellBytes;
    }
    store.put(b.index, b.mesh, counts);
    b.mesh = BrickMesh();
    {
      std::lock_guard<std::mutex> lock(m);
      const size_t layer = size_t(bricks[b.index][axis] - lo[axis]);
      ++layer_done[layer];
      stored = std::max(stored, layer + 1);
      while (complete < layers && layer_done[complete] == layer_total[complete]) ++complete;
      queue_ready();
      group_done.notify_all();
    }
  };
  // A thread about to smooth a group beside pass 1, or to wait for the smoothing to catch up,
  // first frees its gather and field buffers: they would sit idle under the group's working set
  // (on the 1M dam break ~6 MB per thread, a quarter of what smoothing adds to the peak).
  first.release_scratch = [&](const BrickResult&) {
    std::lock_guard<std::mutex> lock(m);
    if (complete == layers || stop.load()) return false;
    if (stored - released > window) return true;
    if (active > 0) return false;
    for (size_t gi : ready)
      for (size_t k = groups.begin[gi]; k < groups.begin[gi + 1]; ++k)
        if (!store.empty(groups.members[k])) return true;
    return false;
  };
  // One group at a time beside pass 1: the other threads keep meshing.
  first.finish = [&](BrickResult&) { smooth_beside_first(); };
  auto t0 = Clock::now();
  const PipelineStats p1 = run_bricks(plan, stages, source, max_in_flight, first, order);
  out.first_pass_wall_s = since(t0);
  PipelineStats& ps = out.pipeline;
  ps = p1;
  if (p1.cancelled || stop.load()) {
    ps.cancelled = true;
    ps.bricks = p2.bricks;  // the bricks emitted (by the groups done beside pass 1)
    ps.bricks_with_triangles = p2.bricks_with_triangles;
    ps.vertices = p2.vertices;
    ps.triangles = p2.triangles;
    return out;
  }
  if (between_passes) between_passes();
  // The groups left: as many in flight as the room next to the store holds.
  out.pass_bytes_per_group =
      std::max<uint64_t>(1, smoothing_pass_bytes_per_group(plan, s, bricks, store, G));
  // The coarse sums and offsets still held count against the room as the store does.
  const uint64_t resident = store.resident_bytes() + coarse.bytes.load();
  const uint64_t room = budget_bytes > resident ? budget_bytes - resident : 0;
  out.second_in_flight =
      std::clamp<size_t>(size_t(room / out.pass_bytes_per_group), 1,
                         std::max<size_t>(1, std::min(max_in_flight, threads)));
  auto t1 = Clock::now();
  {
    std::lock_guard<std::mutex> lock(m);
    complete = layers;
    queue_ready();
  }
  second = true;
  // Every group left is queued now; each task runs them until the queue is empty.
  tbb::parallel_for(size_t(0), out.second_in_flight,
                    [&](size_t) { drain(out.second_in_flight, false, false); });
  out.second_pass_wall_s = since(t1);
  out.store_bytes = store.peak_resident_bytes();
  out.store_total_bytes = store.total_bytes();
  out.store_spilled_bytes = store.spilled_bytes();
  out.store_spilled_records = store.spilled_records();
  double smooth_s = 0, finish_s = 0;
  for (const Times& t : times) {
    smooth_s += t.smooth;
    finish_s += t.finish;
    out.second_pass_smooth_s += t.smooth_second;
    out.groups += t.groups;
    out.second_pass_groups += t.groups_second;
    out.reverted += t.reverted;
    out.max_local_vertices = std::max(out.max_local_vertices, t.local);
  }
  out.smooth_s = smooth_s;
  ps.mesh_s = p1.mesh_s + smooth_s;
  ps.finish_s = finish_s;
  ps.emit_s = p2.emit_s;
  ps.bricks = p2.bricks;
  ps.bricks_with_triangles = p2.bricks_with_triangles;
  ps.vertices = p2.vertices;
  ps.triangles = p2.triangles;
  // Bricks in flight as the brick budget counts them (pass 1's); pass 2's groups are budgeted
  // separately (second_in_flight × pass_bytes_per_group).
  ps.max_in_flight = p1.max_in_flight;
  ps.cancelled = feeder.cancelled() || stop.load();
  return out;
}

}  // namespace surfstream
