// Shared helpers for engine tests: run the brick pipeline in core and stitch the owned meshes
// by global edge key into one mesh whose vertex and triangle lists can be compared exactly.
#pragma once
#include <algorithm>
#include <array>
#include <map>
#include <stdexcept>
#include <tbb/global_control.h>
#include <vector>

#include "engine/fields/zhu_bridson.h"
#include "engine/mesh/mesh_topology.h"
#include "engine/particle_bins.h"
#include "engine/pipeline/brick_pipeline.h"

namespace surfstream::testing {

struct World {
  std::vector<std::array<double, 3>> p;
};

struct KeyedMesh {
  std::map<uint64_t, std::array<float, 3>> vertex;   // edge key -> position
  std::map<uint64_t, std::array<float, 3>> normal;   // edge key -> normal (when requested)
  std::vector<std::array<uint64_t, 3>> triangles;    // canonical rotation, sorted
  std::vector<float> positions;                      // flat, in key order
  std::vector<float> normals;                        // flat, in key order (or empty)
  std::vector<uint32_t> indices;
  size_t bricks_with_triangles = 0;
  bool operator==(const KeyedMesh& o) const {
    return vertex == o.vertex && triangles == o.triangles && normal == o.normal;
  }
};

inline LatticeParticles to_lattice(const World& w, const Lattice& lat) {
  LatticeParticles lp;
  for (size_t i = 0; i < w.p.size(); ++i) {
    lp.x.push_back(lat.to_rel(0, w.p[i][0]));
    lp.y.push_back(lat.to_rel(1, w.p[i][1]));
    lp.z.push_back(lat.to_rel(2, w.p[i][2]));
    lp.id.push_back(int64_t(i));
  }
  return lp;
}

/// Adds one brick's emitted mesh to `out`, vertices and normals by key (a seam vertex or normal
/// that differs between bricks throws), triangles rotated to their smallest key.
inline void add_keyed(KeyedMesh& out, const BrickMesh& m) {
  for (size_t v = 0; v < m.vertex_count(); ++v) {
    std::array<float, 3> pos{m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]};
    auto [it, fresh] = out.vertex.emplace(m.keys[v], pos);
    if (!fresh && it->second != pos) throw std::runtime_error("seam vertex differs");
    if (!m.normals.empty()) {
      std::array<float, 3> nrm{m.normals[3 * v], m.normals[3 * v + 1], m.normals[3 * v + 2]};
      auto [nt, nfresh] = out.normal.emplace(m.keys[v], nrm);
      if (!nfresh && nt->second != nrm) throw std::runtime_error("seam normal differs");
    }
  }
  for (size_t t = 0; t < m.triangle_count(); ++t) {
    std::array<uint64_t, 3> k{m.keys[m.triangles[3 * t]], m.keys[m.triangles[3 * t + 1]],
                              m.keys[m.triangles[3 * t + 2]]};
    std::rotate(k.begin(), std::min_element(k.begin(), k.end()), k.end());
    out.triangles.push_back(k);
  }
}

/// Sorts the triangles and numbers the vertices in key order: positions, normals, indices.
inline void finish_keyed(KeyedMesh& out) {
  std::sort(out.triangles.begin(), out.triangles.end());
  std::map<uint64_t, uint32_t> index;
  for (auto& [k, p] : out.vertex) {
    index[k] = uint32_t(out.positions.size() / 3);
    out.positions.insert(out.positions.end(), p.begin(), p.end());
    if (auto nt = out.normal.find(k); nt != out.normal.end())
      out.normals.insert(out.normals.end(), nt->second.begin(), nt->second.end());
  }
  for (auto& t : out.triangles)
    for (uint64_t k : t) out.indices.push_back(index.at(k));
}

inline KeyedMesh reconstruct_keyed(const World& w, double r, double dx, double R, int brick,
                                   std::array<double, 3> anchor = {0, 0, 0}, int threads = 2,
                                   bool with_ids = false,
                                   std::vector<const NodeStage*> node_stages = {},
                                   NormalMode normals = NormalMode::none) {
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
  BrickPlan plan;
  plan.lattice.anchor = anchor;
  plan.lattice.dx = dx;
  plan.brick_cells = brick;
  if (brick >= 4096) plan.brick_origin = {-brick / 2, -brick / 2, -brick / 2};
  ZhuBridsonField field({r, R, 0.0});
  BrickStages stages;
  stages.field = &field;
  stages.node_stages = std::move(node_stages);
  stages.normals = normals;
  stages.normal_support = R;  // NormalMode::sph: the colour field's support h_c
  plan.halo = derive_halo(stages);
  LatticeParticles lp = to_lattice(w, plan.lattice);
  if (!with_ids) lp.id.clear();
  InCoreBins bins(plan, std::move(lp));
  KeyedMesh out;
  PipelineHooks hooks;
  hooks.emit = [&](BrickResult& b) {
    const BrickMesh& m = b.mesh;
    add_keyed(out, m);
    if (!m.empty()) out.bricks_with_triangles++;
  };
  run_bricks(plan, stages, bins, 4, hooks);
  finish_keyed(out);
  return out;
}

inline World from_scene_lattice(double spacing, double radius_ball, std::array<double, 3> c) {
  World w;
  int m = int(std::ceil(radius_ball / spacing));
  for (int k = -m; k <= m; ++k)
    for (int j = -m; j <= m; ++j)
      for (int i = -m; i <= m; ++i)
        if ((i * i + j * j + k * k) * spacing * spacing <= radius_ball * radius_ball)
          w.p.push_back({c[0] + i * spacing, c[1] + j * spacing, c[2] + k * spacing});
  return w;
}

}  // namespace surfstream::testing
