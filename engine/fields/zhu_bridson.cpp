// Zhu–Bridson field by particle scatter. See zhu_bridson.h.
//
// Per node we accumulate S = Σ k_j and D = Σ k_j (x_j − x) in float, particle by particle in
// the global particle order; then x̄ − x = D / S and φ = |D| / S − r. Accumulating offsets
// rather than absolute positions keeps the precision independent of where the scene sits.
// The kernel is evaluated as max(0, 1 − d²/R²)³, so particles outside the support add exact
// zeros: the sums for a node are the same float operations in every brick that holds it.
#include "engine/fields/zhu_bridson.h"

#include <algorithm>
#include <cmath>
#include <immintrin.h>

#include "engine/error.h"

namespace surfstream {
namespace {

// One node row of one particle's support: the hot loop, 4 nodes per SSE step. The scalar
// tail performs the same IEEE operations in the same order, so a node's value never depends
// on whether it fell in a vector step or in the tail.
inline void accumulate_row(float* __restrict s, float* __restrict ax, float* __restrict ay,
                           float* __restrict az, const float* __restrict nodeX, int i0, int i1,
                           float px, float dy, float dz, float a, float invR2) {
  int i = i0;
  const __m128 vpx = _mm_set1_ps(px), vdy = _mm_set1_ps(dy), vdz = _mm_set1_ps(dz);
  const __m128 va = _mm_set1_ps(a), vinv = _mm_set1_ps(invR2), one = _mm_set1_ps(1.0f);
  const __m128 zero = _mm_setzero_ps();
  for (; i + 3 <= i1; i += 4) {
    const __m128 ddx = _mm_sub_ps(vpx, _mm_loadu_ps(nodeX + i));
    const __m128 d2 = _mm_add_ps(_mm_mul_ps(ddx, ddx), va);
    const __m128 t = _mm_max_ps(_mm_sub_ps(one, _mm_mul_ps(d2, vinv)), zero);
    const __m128 w = _mm_mul_ps(_mm_mul_ps(t, t), t);
    _mm_storeu_ps(s + i, _mm_add_ps(_mm_loadu_ps(s + i), w));
    _mm_storeu_ps(ax + i, _mm_add_ps(_mm_loadu_ps(ax + i), _mm_mul_ps(w, ddx)));
    _mm_storeu_ps(ay + i, _mm_add_ps(_mm_loadu_ps(ay + i), _mm_mul_ps(w, vdy)));
    _mm_storeu_ps(az + i, _mm_add_ps(_mm_loadu_ps(az + i), _mm_mul_ps(w, vdz)));
  }
  for (; i <= i1; ++i) {
    const float ddx = px - nodeX[i];
    const float d2 = ddx * ddx + a;
    float t = 1.0f - d2 * invR2;
    t = t > 0.0f ? t : 0.0f;  // same as _mm_max_ps(t, 0) for every non-NaN t
    const float w = (t * t) * t;
    s[i] += w;
    ax[i] += w * ddx;
    ay[i] += w * dy;
    az[i] += w * dz;
  }
}

}  // namespace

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
  // Nodes of axis `axis` within half-width hw of c, padded by one node: the kernel is exactly
  // zero outside the support, so the padding only guards against rounding of the bounds.
  auto range = [&](float c, double hw, int axis, int64_t count, int64_t& lo, int64_t& hi) {
    lo = int64_t(std::floor((double(c) - hw) / dx)) - 1 - box.lo[axis];
    hi = int64_t(std::ceil((double(c) + hw) / dx)) + 1 - box.lo[axis];
    lo = std::max<int64_t>(lo, 0);
    hi = std::min<int64_t>(hi, count - 1);
  };

  for (size_t q = 0; q < p.size(); ++q) {
    const float px = p.x[q], py = p.y[q], pz = p.z[q];
    int64_t i0, i1, j0, j1, k0, k1;
    range(px, R, 0, nx, i0, i1);
    range(py, R, 1, ny, j0, j1);
    range(pz, R, 2, nz, k0, k1);
    if (i0 > i1 || j0 > j1 || k0 > k1) continue;
    for (int64_t k = k0; k <= k1; ++k) {
      const float dz = pz - nodeZ[k];
      const float dz2 = dz * dz;
      if (!(dz2 < R2)) continue;
      int64_t jj0, jj1;
      range(py, std::sqrt(double(R2) - double(dz2)), 1, ny, jj0, jj1);
      for (int64_t j = std::max(j0, jj0); j <= std::min(j1, jj1); ++j) {
        const float dy = py - nodeY[j];
        const float a = dy * dy + dz2;
        if (!(a < R2)) continue;
        int64_t ii0, ii1;
        range(px, std::sqrt(double(R2) - double(a)), 0, nx, ii0, ii1);
        ii0 = std::max(i0, ii0);
        ii1 = std::min(i1, ii1);
        if (ii0 > ii1) continue;
        const size_t row = size_t((k * ny + j) * nx);
        accumulate_row(S + row, Dx + row, Dy + row, Dz + row, nodeX.data(), int(ii0), int(ii1),
                       px, dy, dz, a, invR2);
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
