// FF01 reinitialisation with the Russo–Smereka subcell fix. See pde_reinit.h.
//
// All arithmetic per node is double, in a fixed order, from the node's 6 face neighbours; the
// result is rounded to float once per step, so every brick computes identical values.
#include "engine/node_stages/pde_reinit.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "engine/error.h"

namespace surfstream {

PdeReinit::PdeReinit(const PdeReinitSettings& s) : settings_(s) {
  if (s.iterations < 0 || s.iterations > 256)
    throw Error(Stage::settings, "PDE reinitialisation iterations must be in [0, 256]");
}

void PdeReinit::apply(const Lattice& lattice, const NodeBox& box, std::span<float> phi, float iso,
                      float outside) const {
  const int N = settings_.iterations;
  if (N == 0) return;
  const int64_t nx = box.size(0), ny = box.size(1), nz = box.size(2);
  const size_t n = size_t(nx * ny * nz);
  const int64_t stride[3] = {1, nx, nx * ny};
  const int64_t extent[3] = {nx, ny, nz};
  const double dx = lattice.dx, inv_dx = 1.0 / dx, dtau = 0.5 * dx;
  const float out_psi = float(double(outside) - double(iso));

  // ψ₀ and the per-node constants: sign S, and for interface nodes the distance D.
  std::vector<float> psi0(n), cur(n), next(n), sgn(n), dist(n);
  std::vector<uint8_t> iface(n, 0);
  for (size_t m = 0; m < n; ++m) psi0[m] = float(double(phi[m]) - double(iso));

  auto idx = [&](int64_t i, int64_t j, int64_t k) { return size_t((k * ny + j) * nx + i); };
  // Neighbour values of `f` at node m along axis a (out-of-box: `out`).
  auto nb = [&](const std::vector<float>& f, size_t m, const int64_t* pos, int a, float& lo,
                float& hi) {
    lo = pos[a] > 0 ? f[m - stride[a]] : out_psi;
    hi = pos[a] + 1 < extent[a] ? f[m + stride[a]] : out_psi;
  };

  const double eps = 1e-12 * dx;
  for (int64_t k = 0; k < nz; ++k)
    for (int64_t j = 0; j < ny; ++j)
      for (int64_t i = 0; i < nx; ++i) {
        const int64_t pos[3] = {i, j, k};
        const size_t m = idx(i, j, k);
        const double p = psi0[m];
        const bool in = p < 0.0;
        double cen2 = 0.0, one_sided = 0.0;
        bool change = false;
        for (int a = 0; a < 3; ++a) {
          float lo, hi;
          nb(psi0, m, pos, a, lo, hi);
          change = change || ((lo < 0.0f) != in) || ((hi < 0.0f) != in);
          const double c = 0.5 * (double(hi) - double(lo));
          cen2 += c * c;
          one_sided = std::max(one_sided, std::abs(double(hi) - p));
          one_sided = std::max(one_sided, std::abs(p - double(lo)));
        }
        double s;
        if (settings_.sign == PdeReinitSettings::Sign::classic) {
          s = p / std::sqrt(p * p + dx * dx);
        } else {
          // |∇ψ₀|² Δx² = cen2 (central differences are already in units of Δx).
          const double den = std::sqrt(p * p + cen2);
          s = den > 0.0 ? p / den : 0.0;
        }
        sgn[m] = float(s);
        if (settings_.subcell_fix && change) {
          const double d = std::max({std::sqrt(cen2), one_sided, eps});
          iface[m] = 1;
          dist[m] = float(dx * p / d);
        }
      }

  std::copy(psi0.begin(), psi0.end(), cur.begin());
  for (int it = 0; it < N; ++it) {
    for (int64_t k = 0; k < nz; ++k)
      for (int64_t j = 0; j < ny; ++j)
        for (int64_t i = 0; i < nx; ++i) {
          const int64_t pos[3] = {i, j, k};
          const size_t m = idx(i, j, k);
          const double v = cur[m];
          if (iface[m]) {
            const double sg = psi0[m] < 0.0f ? -1.0 : 1.0;
            next[m] = float(v - (dtau * inv_dx) * (sg * std::abs(v) - double(dist[m])));
            continue;
          }
          const double s = sgn[m];
          double g2 = 0.0;
          for (int a = 0; a < 3; ++a) {
            float lo, hi;
            nb(cur, m, pos, a, lo, hi);
            const double am = (v - double(lo)) * inv_dx;  // D⁻
            const double ap = (double(hi) - v) * inv_dx;  // D⁺
            double t;
            if (s > 0.0) {
              const double x = std::max(am, 0.0), y = std::min(ap, 0.0);
              t = std::max(x * x, y * y);
            } else {
              const double x = std::min(am, 0.0), y = std::max(ap, 0.0);
              t = std::max(x * x, y * y);
            }
            g2 += t;
          }
          next[m] = float(v - dtau * s * (std::sqrt(g2) - 1.0));
        }
    cur.swap(next);
  }
  for (size_t m = 0; m < n; ++m) phi[m] = float(double(cur[m]) + double(iso));
}

}  // namespace surfstream
