// Shepard-normalised SPH interpolation of particle attributes at vertices. See vertex_attributes.h.
#include "engine/mesh/vertex_attributes.h"

#include <algorithm>
#include <cmath>

#include "engine/error.h"
#include "engine/kernels/sph_kernel.h"
#include "engine/neighbor_grid.h"

namespace surfstream {

void interpolate_vertex_attributes(const Lattice& lattice, const LatticeParticles& p,
                                   const VertexAttributeSettings& s, BrickMesh& mesh) {
  if (!s.velocity && !s.density) return;
  if (!(s.support > 0.0) || !std::isfinite(s.support))
    throw Error(Stage::mesh, "vertex attributes: the kernel support must be positive");
  if (s.velocity && (p.vx.size() != p.size() || p.vy.size() != p.size() ||
                     p.vz.size() != p.size()))
    throw Error(Stage::mesh, "vertex attributes: the gathered particles carry no velocity");
  if (s.density && p.density.size() != p.size())
    throw Error(Stage::mesh, "vertex attributes: the gathered particles carry no density");

  // Source arrays in output order: velocity (3), then density (1).
  std::vector<const float*> src;
  std::vector<float> fallback;
  if (s.velocity) {
    src.insert(src.end(), {p.vx.data(), p.vy.data(), p.vz.data()});
    fallback.insert(fallback.end(), s.velocity_fallback.begin(), s.velocity_fallback.end());
  }
  if (s.density) {
    src.push_back(p.density.data());
    fallback.push_back(s.density_fallback);
  }
  const size_t nc = src.size(), nv = mesh.vertex_count();
  std::vector<float> out(nv * nc, 0.f);
  if (nv > 0) {
    NeighborGrid grid;
    if (p.size() > 0) grid.build(p, s.support);
    const double inv_h = 1.0 / s.support;
    const double reach2 = s.fallback_reach * s.fallback_reach;
    std::vector<uint32_t> near;
    std::vector<double> num(nc);
    std::vector<float> lo(nc), hi(nc);
    for (size_t v = 0; v < nv; ++v) {
      const double q[3] = {double(mesh.positions[3 * v]) - lattice.anchor[0],
                           double(mesh.positions[3 * v + 1]) - lattice.anchor[1],
                           double(mesh.positions[3 * v + 2]) - lattice.anchor[2]};
      if (p.size() > 0) grid.query(q[0], q[1], q[2], s.support, near);
      else near.clear();
      double den = 0.0;
      std::fill(num.begin(), num.end(), 0.0);
      bool first = true;
      for (uint32_t j : near) {  // ascending index: the global particle order
        const double dx = double(p.x[j]) - q[0], dy = double(p.y[j]) - q[1],
                     dz = double(p.z[j]) - q[2];
        const double w = cubic_spline_shape(std::sqrt(dx * dx + dy * dy + dz * dz) * inv_h);
        if (!(w > 0.0)) continue;
        den += w;
        for (size_t c = 0; c < nc; ++c) {
          const float a = src[c][j];
          num[c] += w * double(a);
          if (first) lo[c] = hi[c] = a;
          lo[c] = std::min(lo[c], a);
          hi[c] = std::max(hi[c], a);
        }
        first = false;
      }
      float* o = &out[v * nc];
      if (den > 0.0) {
        for (size_t c = 0; c < nc; ++c) o[c] = std::clamp(float(num[c] / den), lo[c], hi[c]);
        continue;
      }
      // Σw = 0: nearest gathered particle within the fallback reach (lowest index on ties).
      double best = INFINITY;
      size_t best_j = p.size();
      for (size_t j = 0; j < p.size(); ++j) {
        const double dx = double(p.x[j]) - q[0], dy = double(p.y[j]) - q[1],
                     dz = double(p.z[j]) - q[2];
        const double d2 = dx * dx + dy * dy + dz * dz;
        if (d2 <= reach2 && d2 < best) {
          best = d2;
          best_j = j;
        }
      }
      for (size_t c = 0; c < nc; ++c) o[c] = best_j < p.size() ? src[c][best_j] : fallback[c];
    }
  }
  // Split the interleaved result into the named attributes.
  auto put = [&](const char* name, int components, size_t first) {
    VertexAttribute a;
    a.name = name;
    a.components = components;
    a.values.resize(nv * size_t(components));
    for (size_t v = 0; v < nv; ++v)
      for (int c = 0; c < components; ++c)
        a.values[v * components + c] = out[v * nc + first + size_t(c)];
    auto it = std::find_if(mesh.attributes.begin(), mesh.attributes.end(),
                           [&](const VertexAttribute& x) { return x.name == a.name; });
    if (it != mesh.attributes.end()) *it = std::move(a);
    else mesh.attributes.push_back(std::move(a));
  };
  if (s.velocity) put(kVelocityAttribute, 3, 0);
  if (s.density) put(kDensityAttribute, 1, s.velocity ? 3 : 0);
}

}  // namespace surfstream
