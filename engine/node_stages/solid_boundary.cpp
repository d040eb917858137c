// Solid boundaries. See solid_boundary.h.
#include "engine/node_stages/solid_boundary.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "engine/lattice_trilinear.h"

namespace surfstream {

SolidBoundary box_boundary(const std::array<double, 3>& lo, const std::array<double, 3>& hi) {
  SolidBoundary s;
  // Distance to the box's complement: positive inside (the fluid side), the exact signed
  // distance outside (to the nearest point of the box, negated).
  auto eval = [lo, hi](const double* p, double* g) {
    double e[3], out = 0.0, inside = -1e300;
    int arg = 0;
    for (int a = 0; a < 3; ++a) {
      const double c = 0.5 * (lo[a] + hi[a]), h = 0.5 * (hi[a] - lo[a]);
      e[a] = std::fabs(p[a] - c) - h;  // > 0 beyond the wall pair of axis a
      out += std::max(e[a], 0.0) * std::max(e[a], 0.0);
      if (e[a] > inside) {
        inside = e[a];
        arg = a;
      }
    }
    double sdf;
    if (inside > 0.0) {
      sdf = std::sqrt(out);
      if (g)
        for (int a = 0; a < 3; ++a) {
          const double c = 0.5 * (lo[a] + hi[a]);
          g[a] = -(std::max(e[a], 0.0) / sdf) * (p[a] < c ? -1.0 : 1.0);
        }
    } else {
      sdf = inside;
      if (g)
        for (int a = 0; a < 3; ++a) {
          const double c = 0.5 * (lo[a] + hi[a]);
          g[a] = a == arg ? -(p[a] < c ? -1.0 : 1.0) : 0.0;
        }
    }
    return -sdf;
  };
  s.distance = [eval](const double* p) { return eval(p, nullptr); };
  s.gradient = [eval](const double* p, double* g) { eval(p, g); };
  return s;
}

BoundaryExtension::BoundaryExtension(const SolidBoundary& solid, double dx) : solid_(solid) {
  halo_ = int(std::ceil((solid.extension + solid.depth) / dx)) + 1;
}

void BoundaryExtension::apply(const Lattice& lattice, const NodeBox& box, std::span<float> phi,
                              float /*iso*/, float outside) const {
  const int64_t nx = box.size(0), ny = box.size(1), nz = box.size(2);
  const std::vector<float> src(phi.begin(), phi.end());
  auto node = [&](int64_t i, int64_t j, int64_t k) -> double {
    if (i < 0 || j < 0 || k < 0 || i >= nx || j >= ny || k >= nz) return outside;
    return src[size_t((k * ny + j) * nx + i)];
  };
  const double ext = solid_.extension, depth = solid_.depth;
  for (int64_t k = 0; k < nz; ++k)
    for (int64_t j = 0; j < ny; ++j)
      for (int64_t i = 0; i < nx; ++i) {
        const double x[3] = {lattice.world(0, box.lo[0] + i), lattice.world(1, box.lo[1] + j),
                             lattice.world(2, box.lo[2] + k)};
        const double s = solid_.distance(x);
        if (!(s < ext && s > -depth)) continue;
        double n[3];
        solid_.gradient(x, n);
        const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        if (!(len > 0.0)) continue;
        // The field where the wall no longer thins it, trilinear in the source nodes.
        double w[3];
        for (int a = 0; a < 3; ++a) w[a] = x[a] + (ext - s) * n[a] / len;
        const double v = trilinear_nodes(lattice, w, [&](int64_t gi, int64_t gj, int64_t gk) {
          return node(gi - box.lo[0], gj - box.lo[1], gk - box.lo[2]);
        });
        float& out = phi[size_t((k * ny + j) * nx + i)];
        out = std::min(out, float(v));
      }
}

void cut_field(const SolidBoundary& solid, const Lattice& lattice, const NodeBox& box,
               std::span<float> phi, float iso) {
  const int64_t nx = box.size(0), ny = box.size(1), nz = box.size(2);
  for (int64_t k = 0; k < nz; ++k)
    for (int64_t j = 0; j < ny; ++j)
      for (int64_t i = 0; i < nx; ++i) {
        const double x[3] = {lattice.world(0, box.lo[0] + i), lattice.world(1, box.lo[1] + j),
                             lattice.world(2, box.lo[2] + k)};
        float& v = phi[size_t((k * ny + j) * nx + i)];
        const double cut = std::max(double(v), double(float(double(iso) - solid.scale * solid.distance(x))));
        v = float(cut);
      }
}

void wall_normals(const SolidBoundary& solid, const Lattice& lattice, const NodeBox& box,
                  std::span<const float> phi, float iso, float outside, BrickMesh& m) {
  const int64_t nx = box.size(0), ny = box.size(1), nz = box.size(2);
  auto node = [&](int64_t i, int64_t j, int64_t k) -> double {
    i -= box.lo[0];
    j -= box.lo[1];
    k -= box.lo[2];
    if (i < 0 || j < 0 || k < 0 || i >= nx || j >= ny || k >= nz) return outside;
    return phi[size_t((k * ny + j) * nx + i)];
  };
  const size_t nv = m.vertex_count();
  if (m.normals.size() != 3 * nv) return;
  for (size_t v = 0; v < nv; ++v) {
    const double w[3] = {m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]};
    const double phi_w = trilinear_nodes(lattice, w, node);
    if (double(iso) - solid.scale * solid.distance(w) < phi_w) continue;
    double g[3];
    solid.gradient(w, g);
    const double len = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
    if (!(len > 0.0)) continue;
    for (int a = 0; a < 3; ++a) m.normals[3 * v + size_t(a)] = float(-g[a] / len);
  }
}

void drop_wall_faces(const SolidBoundary& solid, double dx, BrickMesh& m) {
  const size_t nv = m.vertex_count();
  std::vector<uint8_t> wall(nv);
  for (size_t v = 0; v < nv; ++v) wall[v] = on_wall(solid, &m.positions[3 * v], dx);
  std::vector<uint32_t> kept;
  std::vector<uint8_t> used(nv, 0);
  for (size_t t = 0; t < m.triangle_count(); ++t) {
    const uint32_t* c = &m.triangles[3 * t];
    if (wall[c[0]] && wall[c[1]] && wall[c[2]]) continue;
    for (int q = 0; q < 3; ++q) {
      kept.push_back(c[q]);
      used[c[q]] = 1;
    }
  }
  std::vector<uint32_t> remap(nv, 0);
  size_t n = 0;
  for (size_t v = 0; v < nv; ++v) {
    if (!used[v]) continue;
    remap[v] = uint32_t(n);
    m.keys[n] = m.keys[v];
    for (int a = 0; a < 3; ++a) m.positions[3 * n + a] = m.positions[3 * v + a];
    if (!m.normals.empty())
      for (int a = 0; a < 3; ++a) m.normals[3 * n + a] = m.normals[3 * v + a];
    for (VertexAttribute& at : m.attributes)
      for (int c = 0; c < at.components; ++c)
        at.values[n * size_t(at.components) + size_t(c)] = at.values[v * size_t(at.components) + size_t(c)];
    ++n;
  }
  m.keys.resize(n);
  m.positions.resize(3 * n);
  if (!m.normals.empty()) m.normals.resize(3 * n);
  for (VertexAttribute& at : m.attributes) at.values.resize(n * size_t(at.components));
  for (uint32_t& c : kept) c = remap[c];
  m.triangles = std::move(kept);
}

}  // namespace surfstream
