// Solenthaler–Schläfli–Pajarola field by particle scatter. See solenthaler.h.
//
// Per node we accumulate, in float, particle by particle in the global order (13 sums, stored
// row-interleaved: for each node row, its 13 sum rows side by side):
//   S = Σ k_j, D = Σ k_j d_j, G = Σ g_j d_j, M = Σ g_j d_j d_jᵀ (symmetric, 6 sums),
// with d_j = x_j − x, k_j = t³, g_j = 6t²/R², t = max(0, 1 − |d_j|²/R²), so ∇k_j = g_j d_j.
// Then x̄ − x = D/S and, since x_j − x̄ = d_j − D/S,
//   J = (1/S) Σ_j (x_j − x̄) ∇k_jᵀ = (M − D Gᵀ / S) / S.
// S and D are exactly ZB05's sums (same float operations). The node finish (J, its symmetric
// part, the eigenvalue, f, φ; solenthaler_rows.inc) runs in float SIMD from the sums: a pure
// function of the sums, so every brick that holds a node computes the same value.
#include "engine/fields/solenthaler.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "engine/error.h"
#include "engine/fields/scatter.h"

namespace surfstream {
namespace {

#define SURFSTREAM_ROWS "engine/fields/solenthaler_rows.inc"
#include "engine/fields/row_kernels.inc"

using RowFn = void (*)(float* const*, const float*, int, int, float, float, float, float, float,
                       float);
using FinishFn = void (*)(const float* const*, float*, int, float, float, float, float);
constexpr int kSums = 13;

// Largest eigenvalue of the symmetric matrix (double; the reference and ssp07_ev_max) [[a, b, c], [b, d, e], [c, e, f]] (Smith 1961).
double sym3_max_eigenvalue(double a, double b, double c, double d, double e, double f) {
  const double p1 = b * b + c * c + e * e;
  if (p1 == 0.0) return std::max({a, d, f});
  const double q = (a + d + f) / 3.0;
  const double p2 = (a - q) * (a - q) + (d - q) * (d - q) + (f - q) * (f - q) + 2.0 * p1;
  const double p = std::sqrt(p2 / 6.0);
  const double inv = 1.0 / p;
  const double B00 = (a - q) * inv, B11 = (d - q) * inv, B22 = (f - q) * inv;
  const double B01 = b * inv, B02 = c * inv, B12 = e * inv;
  const double detB = B00 * (B11 * B22 - B12 * B12) - B01 * (B01 * B22 - B12 * B02) +
                      B02 * (B01 * B12 - B11 * B02);
  const double r = std::clamp(detB / 2.0, -1.0, 1.0);
  return q + 2.0 * p * std::cos(std::acos(r) / 3.0);
}

}  // namespace

double ssp07_ev_max(const std::array<double, 9>& J) {
  return sym3_max_eigenvalue(J[0], 0.5 * (J[1] + J[3]), 0.5 * (J[2] + J[6]), J[4],
                             0.5 * (J[5] + J[7]), J[8]);
}

double ssp07_factor(double ev, double t_low, double t_high) {
  if (ev < t_low) return 1.0;
  const double g = (t_high - ev) / (t_high - t_low);
  const double f = g * g * g - 3.0 * g * g + 3.0 * g;
  return std::clamp(f, 0.0, 1.0);
}

SspPointValue ssp07_reference(const std::array<double, 3>& x,
                              const std::vector<std::array<double, 3>>& particles, double R) {
  SspPointValue v;
  double D[3] = {0, 0, 0}, G[3] = {0, 0, 0}, M[9] = {};
  const double invR2 = 1.0 / (R * R);
  for (const auto& p : particles) {
    const double d[3] = {p[0] - x[0], p[1] - x[1], p[2] - x[2]};
    const double t = std::max(0.0, 1.0 - (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) * invR2);
    const double k = t * t * t, g = 6.0 * t * t * invR2;
    v.S += k;
    for (int a = 0; a < 3; ++a) {
      D[a] += k * d[a];
      G[a] += g * d[a];
      for (int b = 0; b < 3; ++b) M[3 * a + b] += g * d[a] * d[b];
    }
  }
  v.xbar = x;
  if (!(v.S > 0.0)) return v;
  for (int a = 0; a < 3; ++a) {
    v.xbar[a] = x[a] + D[a] / v.S;
    for (int b = 0; b < 3; ++b) v.J[3 * a + b] = (M[3 * a + b] - D[a] * G[b] / v.S) / v.S;
  }
  return v;
}

SolenthalerField::SolenthalerField(const SolenthalerSettings& s) : settings_(s) {
  if (!(s.particle_radius > 0.0) || !std::isfinite(s.particle_radius))
    throw Error(Stage::settings, "particle radius must be positive and finite");
  if (!(s.support_radius > 0.0) || !std::isfinite(s.support_radius))
    throw Error(Stage::settings, "kernel support radius must be positive and finite");
  if (!std::isfinite(s.t_low) || !std::isfinite(s.t_high) || !(s.t_high > s.t_low))
    throw Error(Stage::settings, "ssp07 needs finite thresholds with --ssp-t-high > --ssp-t-low");
  if (settings_.far_value <= 0.0) settings_.far_value = settings_.support_radius;
}

size_t SolenthalerField::workspace_bytes(const NodeBox& box) const {
  return size_t(simd::padded_row(box.size(0)) * box.size(1) * box.size(2)) * kSums * sizeof(float);
}

void SolenthalerField::evaluate(const Lattice& lattice, const NodeBox& box,
                                const LatticeParticles& p, std::span<float> phi,
                                FieldWorkspace& ws) const {
  scatter::NodeAxes nodes;
  scatter::node_axes(lattice, box, nodes);
  const size_t n = nodes.padded_count();
  ws.acc.assign(kSums * n, 0.0f);
  float* base = ws.acc.data();
  // Layout: row by row, the 13 sums of a node row side by side (row-interleaved planes), so a
  // particle's scatter touches 13 adjacent short rows instead of 13 arrays n floats apart.
  const size_t sx = size_t(nodes.sx);

  const double R = settings_.support_radius;
  const float R2 = float(R * R);
  const float invR2 = 1.0f / R2;
  const float sixInvR2 = 6.0f * invR2;
  const float Rn = float(R / lattice.dx);
  static const RowFn row_kernel = simd::use_avx2() ? k_avx2::ssp_row : k_sse::ssp_row;

  float* acc[kSums];
  for (size_t q = 0; q < p.size(); ++q) {
    const float px = p.x[q], py = p.y[q], pz = p.z[q];
    scatter::for_each_sphere_row(nodes, px, py, pz, R2, Rn,
                                 [&](size_t row, int i0, int i1, float dy, float dz, float a) {
                                   for (int s = 0; s < kSums; ++s)
                                     acc[s] = base + row * kSums + size_t(s) * sx;
                                   row_kernel(acc, nodes.x.data(), i0, i1, px, dy, dz, a, invR2,
                                              sixInvR2);
                                 });
  }

  // Node finish, row by row, into a padded row buffer (the last SIMD step may pass nx).
  static const FinishFn finish = simd::use_avx2() ? k_avx2::ssp_finish_row : k_sse::ssp_finish_row;
  const float r = float(settings_.particle_radius), far = float(settings_.far_value);
  const float tl = float(settings_.t_low);
  const float inv_span = float(1.0 / (settings_.t_high - settings_.t_low));
  std::vector<float> out(size_t(nodes.sx));
  const float* rows[kSums];
  for (int64_t row = 0; row < nodes.ny * nodes.nz; ++row) {
    for (int s = 0; s < kSums; ++s)
      rows[s] = base + size_t(row * nodes.sx) * kSums + size_t(s) * sx;
    finish(rows, out.data(), int(nodes.nx), r, far, tl, inv_span);
    std::copy(out.begin(), out.begin() + nodes.nx, phi.begin() + row * nodes.nx);
  }
}

}  // namespace surfstream
