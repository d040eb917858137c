// Per-vertex normals. See vertex_normals.h.
#include "engine/mesh/vertex_normals.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "engine/kernels/sph_kernel.h"
#include "engine/neighbor_grid.h"

namespace surfstream {
namespace {

void node_of_key(const NodeBox& box, uint64_t key, int64_t local[3], int& axis) {
  const Index3 g = edge_key_node(key);
  axis = edge_key_axis(key);
  for (int a = 0; a < 3; ++a) local[a] = g[a] - box.lo[a];
}

// Normalises v in place; false when degenerate.
bool normalise(double v[3]) {
  const double len = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  if (!(len > 0.0) || !std::isfinite(len)) return false;
  for (int a = 0; a < 3; ++a) v[a] /= len;
  return true;
}

}  // namespace

void grid_gradient_normals(const Lattice& lattice, const NodeBox& box,
                           std::span<const float> phi, float iso, float outside,
                           BrickMesh& mesh) {
  const int64_t ext[3] = {box.size(0), box.size(1), box.size(2)};
  const int64_t stride[3] = {1, ext[0], ext[0] * ext[1]};
  auto at = [&](const int64_t p[3]) -> double {
    for (int a = 0; a < 3; ++a)
      if (p[a] < 0 || p[a] >= ext[a]) return outside;
    return phi[size_t(p[0] * stride[0] + p[1] * stride[1] + p[2] * stride[2])];
  };
  // Central-difference gradient (in units of 1/Δx; the scale cancels) at a local node.
  auto grad = [&](const int64_t p[3], double g[3]) {
    for (int a = 0; a < 3; ++a) {
      int64_t lo[3] = {p[0], p[1], p[2]}, hi[3] = {p[0], p[1], p[2]};
      lo[a] -= 1;
      hi[a] += 1;
      g[a] = 0.5 * (at(hi) - at(lo));
    }
  };
  const size_t nv = mesh.vertex_count();
  mesh.normals.assign(3 * nv, 0.0f);
  for (size_t v = 0; v < nv; ++v) {
    int64_t pa[3];
    int axis;
    node_of_key(box, mesh.keys[v], pa, axis);
    if (axis == 3) {  // a feature vertex (sharp_features.h): trilinear in its cell
      double f[3], g[3] = {0, 0, 0};
      for (int a = 0; a < 3; ++a)
        f[a] = std::clamp((double(mesh.positions[3 * v + a]) - lattice.world(a, box.lo[a] + pa[a])) /
                              lattice.dx, 0.0, 1.0);
      for (int c = 0; c < 8; ++c) {
        const int64_t pc[3] = {pa[0] + (c & 1), pa[1] + ((c >> 1) & 1), pa[2] + ((c >> 2) & 1)};
        double gc[3];
        grad(pc, gc);
        const double w = (c & 1 ? f[0] : 1 - f[0]) * (c & 2 ? f[1] : 1 - f[1]) *
                         (c & 4 ? f[2] : 1 - f[2]);
        for (int a = 0; a < 3; ++a) g[a] += w * gc[a];
      }
      if (!normalise(g)) g[0] = g[1] = g[2] = 0.0;
      for (int a = 0; a < 3; ++a) mesh.normals[3 * v + a] = float(g[a]);
      continue;
    }
    int64_t pb[3] = {pa[0], pa[1], pa[2]};
    pb[axis] += 1;
    const double fa = at(pa), fb = at(pb);
    // The same edge parameter marching cubes used (before its ε clamp).
    double t = (double(iso) - fa) / (fb - fa);
    t = std::clamp(t, 0.0, 1.0);
    double ga[3], gb[3], g[3];
    grad(pa, ga);
    grad(pb, gb);
    for (int a = 0; a < 3; ++a) g[a] = (1.0 - t) * ga[a] + t * gb[a];
    if (!normalise(g)) g[0] = g[1] = g[2] = 0.0;
    for (int a = 0; a < 3; ++a) mesh.normals[3 * v + a] = float(g[a]);
  }
  fix_degenerate_normals(box, phi, iso, mesh);
}

void fix_degenerate_normals(const NodeBox& box, std::span<const float> phi, float iso,
                            BrickMesh& mesh) {
  const int64_t ext[3] = {box.size(0), box.size(1), box.size(2)};
  const int64_t stride[3] = {1, ext[0], ext[0] * ext[1]};
  for (size_t v = 0; v < mesh.vertex_count(); ++v) {
    float* nrm = &mesh.normals[3 * v];
    double g[3] = {nrm[0], nrm[1], nrm[2]};
    if (normalise(g)) {
      // Already unit (from double): re-normalising a float triple is a fixed operation too.
      for (int a = 0; a < 3; ++a) nrm[a] = float(g[a]);
      continue;
    }
    int64_t p[3];
    int axis;
    node_of_key(box, mesh.keys[v], p, axis);
    for (int a = 0; a < 3; ++a) nrm[a] = 0.0f;
    if (axis == 3) {  // a feature vertex: no edge to fall back on
      nrm[2] = 1.0f;
      continue;
    }
    const size_t m = size_t(p[0] * stride[0] + p[1] * stride[1] + p[2] * stride[2]);
    // Marching cubes put a vertex here, so exactly one endpoint is inside (φ < iso).
    const bool lower_inside = phi[m] < iso;
    for (int a = 0; a < 3; ++a) nrm[a] = 0.0f;
    nrm[axis] = lower_inside ? 1.0f : -1.0f;
  }
}

void sph_gradient_normals(const Lattice& lattice, const LatticeParticles& p, double h_c,
                          std::span<const float> world_positions, std::span<float> normals) {
  const size_t nv = world_positions.size() / 3, np = p.size();
  std::fill(normals.begin(), normals.end(), 0.0f);
  if (np == 0 || nv == 0 || !(h_c > 0.0)) return;
  NeighborGrid grid;
  grid.build(p, h_c);
  const double inv_h = 1.0 / h_c;
  // ρ̂_j on demand (0 = not yet computed; a particle's own term makes ρ̂_j ≥ 1).
  std::vector<double> rho_hat(np, 0.0);
  std::vector<uint32_t> near, scratch;
  for (size_t v = 0; v < nv; ++v) {
    double x[3];
    for (int a = 0; a < 3; ++a) x[a] = double(world_positions[3 * v + a]) - lattice.anchor[a];
    grid.query(x[0], x[1], x[2], h_c, near);
    // ∇c(x) = Σ_j (1/ρ̂_j) P'(q_j) (x − x_j)/(|x − x_j| h_c), in ascending (global) order.
    double g[3] = {0, 0, 0};
    for (uint32_t j : near) {
      const double d[3] = {x[0] - double(p.x[j]), x[1] - double(p.y[j]), x[2] - double(p.z[j])};
      const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
      if (!(len > 0.0)) continue;  // the gradient of P at its centre is zero
      const double dp = cubic_spline_slope(len * inv_h);
      if (dp == 0.0) continue;
      if (rho_hat[j] == 0.0) {
        grid.neighbors(j, h_c, scratch);
        double s = 0.0;
        for (uint32_t k : scratch) {
          const double e[3] = {double(p.x[k]) - double(p.x[j]), double(p.y[k]) - double(p.y[j]),
                               double(p.z[k]) - double(p.z[j])};
          s += cubic_spline_shape(std::sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) * inv_h);
        }
        rho_hat[j] = s;
      }
      const double f = dp / (rho_hat[j] * len * h_c);
      for (int a = 0; a < 3; ++a) g[a] += f * d[a];
    }
    // Outward is where c falls: n = −∇c/|∇c|.
    for (int a = 0; a < 3; ++a) g[a] = -g[a];
    if (!normalise(g)) g[0] = g[1] = g[2] = 0.0;
    for (int a = 0; a < 3; ++a) normals[3 * v + a] = float(g[a]);
  }
}

namespace {

// Σ_t (p1 − p0) × (p2 − p0) over v's triangles in ascending rotated-triple order.
bool area_sum(std::span<const float> pos, std::span<const uint32_t> triangles,
              const VertexLists& tris, size_t v, std::vector<std::array<uint32_t, 3>>& rot,
              double g[3]) {
  rot.clear();
  for (uint32_t q = tris.begin(v); q < tris.end(v); ++q) {
    const uint32_t* c = &triangles[3 * size_t(tris.items[q])];
    const int m = c[0] < c[1] ? (c[0] < c[2] ? 0 : 2) : (c[1] < c[2] ? 1 : 2);
    rot.push_back({c[m], c[(m + 1) % 3], c[(m + 2) % 3]});
  }
  std::sort(rot.begin(), rot.end());
  g[0] = g[1] = g[2] = 0.0;
  for (const auto& t : rot) {
    const float* p0 = &pos[3 * size_t(t[0])];
    const float* p1 = &pos[3 * size_t(t[1])];
    const float* p2 = &pos[3 * size_t(t[2])];
    const double e1[3] = {double(p1[0]) - p0[0], double(p1[1]) - p0[1], double(p1[2]) - p0[2]};
    const double e2[3] = {double(p2[0]) - p0[0], double(p2[1]) - p0[1], double(p2[2]) - p0[2]};
    g[0] += e1[1] * e2[2] - e1[2] * e2[1];
    g[1] += e1[2] * e2[0] - e1[0] * e2[2];
    g[2] += e1[0] * e2[1] - e1[1] * e2[0];
  }
  return normalise(g);
}

}  // namespace

void area_weighted_normals(std::span<const float> positions, std::span<const uint32_t> triangles,
                           const VertexLists& tris, std::span<const uint8_t> want,
                           std::span<const float> fallback, std::span<float> normals) {
  const size_t nv = tris.vertices();
  std::vector<std::array<uint32_t, 3>> rot;
  for (size_t v = 0; v < nv; ++v) {
    if (!want.empty() && !want[v]) continue;
    double g[3];
    if (!area_sum(positions, triangles, tris, v, rot, g) &&
        (fallback.empty() || !area_sum(fallback, triangles, tris, v, rot, g))) {
      g[0] = g[1] = 0.0;
      g[2] = 1.0;
    }
    for (int a = 0; a < 3; ++a) normals[3 * v + a] = float(g[a]);
  }
}

void smooth_normals(const VertexLists& nbr, int iterations, std::span<const uint8_t> target,
                    std::span<float> normals) {
  const size_t nv = nbr.vertices();
  if (nv == 0 || iterations <= 0) return;
  // Step t updates only the vertices within iterations − t rings of a target: exactly what the
  // targets' results read.
  VertexRings rings;
  build_vertex_rings(nbr, target, iterations - 1, rings);
  // Working copies of every vertex the steps read (within `iterations` rings), in double.
  std::vector<double> cur(normals.begin(), normals.end()), nxt;
  nxt = cur;
  for (int t = 1; t <= iterations; ++t) {
    const size_t count = rings.ring_end[size_t(iterations - t)];
    for (size_t i = 0; i < count; ++i) {
      const uint32_t v = rings.order[i];
      double g[3] = {cur[3 * size_t(v)], cur[3 * size_t(v) + 1], cur[3 * size_t(v) + 2]};
      for (uint32_t q = nbr.begin(v); q < nbr.end(v); ++q) {
        const size_t w = nbr.items[q];
        for (int a = 0; a < 3; ++a) g[a] += cur[3 * w + a];
      }
      if (!normalise(g))
        for (int a = 0; a < 3; ++a) g[a] = cur[3 * size_t(v) + a];
      for (int a = 0; a < 3; ++a) nxt[3 * size_t(v) + a] = g[a];
    }
    for (size_t i = 0; i < count; ++i) {
      const size_t v = rings.order[i];
      for (int a = 0; a < 3; ++a) cur[3 * v + a] = nxt[3 * v + a];
    }
  }
  for (size_t i = 0; i < rings.ring_end[0]; ++i) {
    const size_t v = rings.order[i];
    for (int a = 0; a < 3; ++a) normals[3 * v + a] = float(cur[3 * v + a]);
  }
}

}  // namespace surfstream
