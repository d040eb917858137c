// sph_kernel.h — the cubic spline (M4) kernel with compact support h_c, as splashsurf uses it,
// and the per-particle SPH densities of the colour-field methods (sph_color.h, anisotropic.h).
//   W(r) = σ/h_c³ · P(|r|/h_c),  σ = 8/π,
//   P(q) = 6(q³ − q²) + 1 for q ≤ 1/2,  2(1 − q)³ for 1/2 < q ≤ 1,  0 beyond.
// The densities are returned as ρ̂_j = Σ_k P(|x_j − x_k|/h_c) (self included): ρ_j = m σ/h_c³ ρ̂_j,
// and the colour field Σ_j (m/ρ_j) W(x − x_j) = Σ_j P(|x − x_j|/h_c)/ρ̂_j, so m and σ cancel.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "engine/neighbor_grid.h"
#include "engine/particles.h"

namespace surfstream {

/// The cubic spline shape P(q) with support q ≤ 1 (P(0) = 1), in double.
inline double cubic_spline_shape(double q) {
  if (q <= 0.5) return 6.0 * q * q * (q - 1.0) + 1.0;
  const double u = std::max(1.0 - q, 0.0);
  return 2.0 * u * u * u;
}

/// dP/dq: 18q² − 12q for q ≤ 1/2, −6(1 − q)² for 1/2 < q ≤ 1, 0 beyond (in double).
inline double cubic_spline_slope(double q) {
  if (q <= 0.5) return q * (18.0 * q - 12.0);
  const double u = std::max(1.0 - q, 0.0);
  return -6.0 * u * u;
}

/// The normalisation σ/h_c³ = 8/(π h_c³) of the cubic spline with support h_c.
inline double cubic_spline_norm(double h_c) { return 8.0 / (M_PI * h_c * h_c * h_c); }

/// ρ̂_j for every listed particle index j of `p` (which `grid` was built over, radius ≥ h_c):
/// neighbours within h_c in ascending (global) order, summed in double. rho_hat[t] belongs to
/// active[t]. The result depends only on x_j and its neighbours, so it is the same in every
/// brick that gathered the whole neighbourhood.
inline void sph_densities(const LatticeParticles& p, const NeighborGrid& grid,
                          const std::vector<uint32_t>& active, double h_c,
                          std::vector<double>& rho_hat, std::vector<uint32_t>& scratch) {
  rho_hat.resize(active.size());
  const double inv_h = 1.0 / h_c;
  for (size_t t = 0; t < active.size(); ++t) {
    const uint32_t j = active[t];
    grid.neighbors(j, h_c, scratch);
    const double xj = p.x[j], yj = p.y[j], zj = p.z[j];
    double s = 0.0;
    for (uint32_t k : scratch) {
      const double dx = p.x[k] - xj, dy = p.y[k] - yj, dz = p.z[k] - zj;
      s += cubic_spline_shape(std::sqrt(dx * dx + dy * dy + dz * dz) * inv_h);
    }
    rho_hat[t] = s;
  }
}

}  // namespace surfstream
