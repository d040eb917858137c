// Zhu–Bridson field by particle scatter. See zhu_bridson.h.
//
// Per node we accumulate S = Σ k_j and D = Σ k_j (x_j − x) in float, particle by particle in
// the global particle order; then x̄ − x = D / S and φ = |D| / S − r. Accumulating offsets
// rather than absolute positions keeps the precision independent of where the scene sits.
// Contributions of particles outside the support are exact zeros (masked), so the sums for a
// node are the same float operations in every brick that holds it.
#include "engine/fields/zhu_bridson.h"

#include <algorithm>
#include <cmath>

#include "engine/error.h"

namespace surfstream {

ZhuBridsonField::ZhuBridsonField(const ZhuBridsonSettings& s) : settings_(s) {
  if (!(s.particle_radius > 0.0) || !std::isfinite(s.particle_radius))
    throw Error(Stage::settings, "particle radius must be positive and finite");
  if (!(s.support_radius > 0.0) || !std::isfinite(s.support_radius))
    throw Error(Stage::settings, "kernel support radius must be positive and finite");
  if (settings_.far_value <= 0.0) settings_.far_value = settings_.support_radius;
}

void ZhuBridsonField::evaluate(const Lattice& lattice, const NodeBox& box,
                               const LatticeParticles& p, std::span<float> phi,
                               FieldWorkspace& ws) const {
  const int64_t nx = box.size(0), ny = box.size(1), nz = box.size(2);
  const size_t n = size_t(nx * ny * nz);
  ws.acc.assign(4 * n, 0.0f);
  float* S = ws.acc.data();
  float* Dx = S + n;
  float* Dy = Dx + n;
  float* Dz = Dy + n;

  // Lattice-relative node coordinates per axis (float, computed from the global index).
  std::vector<float> nodeX(nx), nodeY(ny), nodeZ(nz);
  for (int64_t i = 0; i < nx; ++i) nodeX[i] = lattice.rel(box.lo[0] + i);
  for (int64_t j = 0; j < ny; ++j) nodeY[j] = lattice.rel(box.lo[1] + j);
  for (int64_t k = 0; k < nz; ++k) nodeZ[k] = lattice.rel(box.lo[2] + k);

  const double R = settings_.support_radius;
  const float R2 = float(R * R);
  const float invR2 = 1.0f / R2;
  const double dx = lattice.dx;
  auto range = [&](float c, int axis, int64_t count, int64_t& lo, int64_t& hi) {
    lo = int64_t(std::floor((double(c) - R) / dx)) - 1 - box.lo[axis];
    hi = int64_t(std::ceil((double(c) + R) / dx)) + 1 - box.lo[axis];
    lo = std::max<int64_t>(lo, 0);
    hi = std::min<int64_t>(hi, count - 1);
  };

  for (size_t q = 0; q < p.size(); ++q) {
    const float px = p.x[q], py = p.y[q], pz = p.z[q];
    int64_t i0, i1, j0, j1, k0, k1;
    range(px, 0, nx, i0, i1);
    range(py, 1, ny, j0, j1);
    range(pz, 2, nz, k0, k1);
    if (i0 > i1 || j0 > j1 || k0 > k1) continue;
    for (int64_t k = k0; k <= k1; ++k) {
      const float dz = pz - nodeZ[k];
      const float dz2 = dz * dz;
      if (!(dz2 < R2)) continue;
      for (int64_t j = j0; j <= j1; ++j) {
        const float dy = py - nodeY[j];
        const float a = dy * dy + dz2;
        if (!(a < R2)) continue;
        const size_t row = size_t((k * ny + j) * nx);
        float* s = S + row;
        float* ax = Dx + row;
        float* ay = Dy + row;
        float* az = Dz + row;
        for (int64_t i = i0; i <= i1; ++i) {
          const float ddx = px - nodeX[i];
          const float d2 = ddx * ddx + a;
          const float t = 1.0f - d2 * invR2;
          const float w = d2 < R2 ? t * t * t : 0.0f;
          s[i] += w;
          ax[i] += w * ddx;
          ay[i] += w * dy;
          az[i] += w * dz;
        }
      }
    }
  }

  const float r = float(settings_.particle_radius);
  const float far = float(settings_.far_value);
  for (size_t m = 0; m < n; ++m) {
    const float sm = S[m];
    if (sm > 0.0f) {
      const float len = std::sqrt(Dx[m] * Dx[m] + Dy[m] * Dy[m] + Dz[m] * Dz[m]);
      phi[m] = std::min(len / sm - r, far);
    } else {
      phi[m] = far;
    }
  }
}

}  // namespace surfstream
