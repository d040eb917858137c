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
#include <cstdlib>
#include <string>
#include <immintrin.h>

#include "engine/error.h"
#include "engine/mesh/vertex_normals.h"

namespace surfstream {
namespace {

// One node row of one particle's support, kLanes nodes per SIMD step over
// [i0, i0 + kLanes·steps). Rows are padded so the last step may run past the support (and past
// the box): there the kernel is exactly zero. Every node sees the same IEEE single-precision
// operations in the same order (explicit mul/add, no FMA), so the SSE and AVX2 variants give
// bit-identical sums: the AVX2 path is chosen at run time (x86-64-v2 stays the baseline).
constexpr int kRowPad = 8;  // the widest step, in nodes

inline void accumulate_row_sse(float* __restrict s, float* __restrict ax, float* __restrict ay,
                               float* __restrict az, const float* __restrict nodeX, int i0,
                               int i1, float px, float dy, float dz, float a, float invR2) {
  const __m128 vpx = _mm_set1_ps(px), vdy = _mm_set1_ps(dy), vdz = _mm_set1_ps(dz);
  const __m128 va = _mm_set1_ps(a), vinv = _mm_set1_ps(invR2), one = _mm_set1_ps(1.0f);
  const __m128 zero = _mm_setzero_ps();
  for (int i = i0; i <= i1; i += 4) {
    const __m128 ddx = _mm_sub_ps(vpx, _mm_loadu_ps(nodeX + i));
    const __m128 d2 = _mm_add_ps(_mm_mul_ps(ddx, ddx), va);
    const __m128 t = _mm_max_ps(_mm_sub_ps(one, _mm_mul_ps(d2, vinv)), zero);
    const __m128 w = _mm_mul_ps(_mm_mul_ps(t, t), t);
    _mm_storeu_ps(s + i, _mm_add_ps(_mm_loadu_ps(s + i), w));
    _mm_storeu_ps(ax + i, _mm_add_ps(_mm_loadu_ps(ax + i), _mm_mul_ps(w, ddx)));
    _mm_storeu_ps(ay + i, _mm_add_ps(_mm_loadu_ps(ay + i), _mm_mul_ps(w, vdy)));
    _mm_storeu_ps(az + i, _mm_add_ps(_mm_loadu_ps(az + i), _mm_mul_ps(w, vdz)));
  }
}

__attribute__((target("avx2"))) void accumulate_row_avx2(
    float* __restrict s, float* __restrict ax, float* __restrict ay, float* __restrict az,
    const float* __restrict nodeX, int i0, int i1, float px, float dy, float dz, float a,
    float invR2) {
  const __m256 vpx = _mm256_set1_ps(px), vdy = _mm256_set1_ps(dy), vdz = _mm256_set1_ps(dz);
  const __m256 va = _mm256_set1_ps(a), vinv = _mm256_set1_ps(invR2), one = _mm256_set1_ps(1.0f);
  const __m256 zero = _mm256_setzero_ps();
  for (int i = i0; i <= i1; i += 8) {
    const __m256 ddx = _mm256_sub_ps(vpx, _mm256_loadu_ps(nodeX + i));
    const __m256 d2 = _mm256_add_ps(_mm256_mul_ps(ddx, ddx), va);
    const __m256 t = _mm256_max_ps(_mm256_sub_ps(one, _mm256_mul_ps(d2, vinv)), zero);
    const __m256 w = _mm256_mul_ps(_mm256_mul_ps(t, t), t);
    _mm256_storeu_ps(s + i, _mm256_add_ps(_mm256_loadu_ps(s + i), w));
    _mm256_storeu_ps(ax + i, _mm256_add_ps(_mm256_loadu_ps(ax + i), _mm256_mul_ps(w, ddx)));
    _mm256_storeu_ps(ay + i, _mm256_add_ps(_mm256_loadu_ps(ay + i), _mm256_mul_ps(w, vdy)));
    _mm256_storeu_ps(az + i, _mm256_add_ps(_mm256_loadu_ps(az + i), _mm256_mul_ps(w, vdz)));
  }
}

using RowFn = void (*)(float*, float*, float*, float*, const float*, int, int, float, float,
                       float, float, float);

RowFn pick_row_kernel() {
  if (const char* e = std::getenv("SURFSTREAM_SIMD"); e && std::string(e) == "sse")
    return accumulate_row_sse;
  return __builtin_cpu_supports("avx2") ? accumulate_row_avx2 : accumulate_row_sse;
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
  // Rows are padded to a multiple of 4 plus one SIMD step, so a row's last step never leaves
  // its own row; the padding nodes carry finite coordinates and are never read back.
  const int64_t sx = ((nx + kRowPad - 1) / kRowPad) * kRowPad + kRowPad;
  const size_t n = size_t(sx * ny * nz);
  ws.acc.assign(4 * n, 0.0f);
  float* S = ws.acc.data();
  float* Dx = S + n;
  float* Dy = Dx + n;
  float* Dz = Dy + n;

  // Lattice-relative node coordinates per axis (float, computed from the global index).
  std::vector<float> nodeX(sx), nodeY(ny), nodeZ(nz);
  for (int64_t i = 0; i < sx; ++i) nodeX[i] = lattice.rel(box.lo[0] + i);
  for (int64_t j = 0; j < ny; ++j) nodeY[j] = lattice.rel(box.lo[1] + j);
  for (int64_t k = 0; k < nz; ++k) nodeZ[k] = lattice.rel(box.lo[2] + k);

  const double R = settings_.support_radius;
  const float R2 = float(R * R);
  const float invR2 = 1.0f / R2;
  const float inv_dx = float(1.0 / lattice.dx);
  const float Rn = float(R / lattice.dx);  // support in cells
  const float lo_n[3] = {float(box.lo[0]), float(box.lo[1]), float(box.lo[2])};
  const int64_t count[3] = {nx, ny, nz};
  // Local node range [lo, hi] within half-width hw (cells) of local coordinate u, padded by
  // one node: the kernel is exactly zero outside the support, so the padding only guards
  // against rounding of the bounds.
  auto range = [&](float u, float hw, int axis, int64_t& lo, int64_t& hi) {
    lo = std::max<int64_t>(int64_t(std::floor(u - hw)) - 1, 0);
    hi = std::min<int64_t>(int64_t(std::ceil(u + hw)) + 1, count[axis] - 1);
  };

  static const RowFn row_kernel = pick_row_kernel();
  for (size_t q = 0; q < p.size(); ++q) {
    const float px = p.x[q], py = p.y[q], pz = p.z[q];
    // The particle in local node units (bounds only; the kernel uses exact differences).
    const float ux = px * inv_dx - lo_n[0], uy = py * inv_dx - lo_n[1], uz = pz * inv_dx - lo_n[2];
    int64_t j0, j1, k0, k1;
    range(uz, Rn, 2, k0, k1);
    range(uy, Rn, 1, j0, j1);
    if (j0 > j1 || k0 > k1 || ux + Rn + 1 < 0 || ux - Rn - 1 > float(nx)) continue;
    for (int64_t k = k0; k <= k1; ++k) {
      const float dz = pz - nodeZ[k];
      const float dz2 = dz * dz;
      if (!(dz2 < R2)) continue;
      int64_t jj0, jj1;
      range(uy, std::sqrt(std::max(0.0f, R2 - dz2)) * inv_dx, 1, jj0, jj1);
      for (int64_t j = jj0; j <= jj1; ++j) {
        const float dy = py - nodeY[j];
        const float a = dy * dy + dz2;
        if (!(a < R2)) continue;
        int64_t i0, i1;
        range(ux, std::sqrt(R2 - a) * inv_dx, 0, i0, i1);
        if (i0 > i1) continue;
        const size_t row = size_t((k * ny + j) * sx);
        row_kernel(S + row, Dx + row, Dy + row, Dz + row, nodeX.data(), int(i0), int(i1), px,
                   dy, dz, a, invR2);
      }
    }
  }

  const float r = float(settings_.particle_radius);
  const float far = float(settings_.far_value);
  for (int64_t row = 0; row < ny * nz; ++row)
    for (int64_t i = 0; i < nx; ++i) {
      const size_t m = size_t(row * sx + i);
      const float sm = S[m];
      float v = far;
      if (sm > 0.0f) {
        const float len = std::sqrt(Dx[m] * Dx[m] + Dy[m] * Dy[m] + Dz[m] * Dz[m]);
        v = std::min(len / sm - r, far);
      }
      phi[size_t(row * nx + i)] = v;
    }
}

bool ZhuBridsonField::vertex_normals(const Lattice& lattice, const LatticeParticles& particles,
                                     std::span<const float> world_positions,
                                     std::span<float> normals) const {
  zb05_gradient_normals(lattice, particles, settings_.support_radius, world_positions, normals);
  return true;
}

std::unique_ptr<FieldMethod> make_zb05_field(const FieldOptions& o, const FieldScale& s) {
  if (o.iso && *o.iso != 0.0)
    throw Error(Stage::settings, "zb05 is a distance field: its iso value is 0");
  return std::make_unique<ZhuBridsonField>(
      ZhuBridsonSettings{s.particle_radius, s.support_radius, 0.0});
}

}  // namespace surfstream
