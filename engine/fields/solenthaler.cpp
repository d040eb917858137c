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
#include <cstdlib>
#include <numbers>

#include "engine/error.h"
#include "engine/fields/field_factory.h"
#include "engine/fields/scatter.h"

namespace surfstream {
namespace {

/// One particle's share of one node row, as the scatter computes it (row-major path).
struct SspEntry {
  int i0, i1;           ///< padded local node range, clipped to the row
  float px, dy, dz, a;  ///< particle x, py − y_j, pz − z_k, dy² + dz² (float)
};
struct SspRowScratch {
  std::vector<uint32_t> block_start, list;  // per-block fill counts, per-block entry lists
};

#define SURFSTREAM_ROWS "engine/fields/solenthaler_rows.inc"
#include "engine/fields/row_kernels.inc"

using RowFn = void (*)(float* const*, const float*, int, int, float, float, float, float, float,
                       float);
using FinishFn = void (*)(const float* const*, float*, int, float, float, float, float);
using BlocksFn = void (*)(const SspEntry*, size_t, int, const float*, float* const*, float, float,
                          SspRowScratch&);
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
  if (settings_.row_major && evaluate_rows(lattice, box, p, phi)) return;
  evaluate_scatter(lattice, box, p, phi, ws);
}

// Row-major evaluation: node row by node row, the particles touching the row found through a
// table of (cell z, cell y) pencils of the particle list, which the global order sorts by
// (cell z, cell y, …) — so walking the pencils of a row's window in key order lists its
// particles in ascending index order. Each (particle, row) pair passes exactly the tests of
// scatter::for_each_sphere_row and gets the same dy, dz, a and node range; the 13 sums of a
// row are accumulated in registers (ssp_row_blocks) and finished at once. Returns false
// (nothing written) when the particles are not sorted by pencil or the table would be large;
// the scatter then runs.
bool SolenthalerField::evaluate_rows(const Lattice& lattice, const NodeBox& box,
                                     const LatticeParticles& p, std::span<float> phi) const {
  scatter::NodeAxes nodes;
  scatter::node_axes(lattice, box, nodes);
  const double R = settings_.support_radius;
  const float R2 = float(R * R);
  const float invR2 = 1.0f / R2;
  const float sixInvR2 = 6.0f * invR2;
  const float Rn = float(R / lattice.dx);
  const int64_t nx = nodes.nx, ny = nodes.ny, nz = nodes.nz;
  const float r = float(settings_.particle_radius), far = float(settings_.far_value);

  // The particles the scatter would not skip at once (its first test), with their cells.
  struct Active {
    uint32_t q;
    int32_t k0, k1;
    float ux, uy;
  };
  std::vector<Active> act;
  std::vector<int64_t> cz, cy;
  act.reserve(p.size());
  for (size_t q = 0; q < p.size(); ++q) {
    const float px = p.x[q], py = p.y[q], pz = p.z[q];
    const float ux = px * nodes.inv_dx - nodes.lo_n[0], uy = py * nodes.inv_dx - nodes.lo_n[1],
                uz = pz * nodes.inv_dx - nodes.lo_n[2];
    int64_t j0, j1, k0, k1;
    scatter::node_range(uz, Rn, nz, k0, k1);
    scatter::node_range(uy, Rn, ny, j0, j1);
    if (j0 > j1 || k0 > k1 || ux + Rn + 1 < 0 || ux - Rn - 1 > float(nx)) continue;
    const int64_t z = lattice.cell_of(pz), y = lattice.cell_of(py);
    if (!cz.empty() && (z < cz.back() || (z == cz.back() && y < cy.back()))) return false;
    act.push_back({uint32_t(q), int32_t(k0), int32_t(k1), ux, uy});
    cz.push_back(z);
    cy.push_back(y);
  }
  if (act.empty()) {
    std::fill(phi.begin(), phi.begin() + nx * ny * nz, far);
    return true;
  }
  const int64_t z_lo = cz.front(), z_hi = cz.back();
  const int64_t y_lo = *std::min_element(cy.begin(), cy.end()),
                y_hi = *std::max_element(cy.begin(), cy.end());
  const int64_t ncy = y_hi - y_lo + 1, ncz = z_hi - z_lo + 1;
  if (double(ncy) * double(ncz) > 4.0 * double(act.size()) + 65536.0) return false;
  // start[(z − z_lo)·ncy + (y − y_lo)]: first active position of that pencil or a later one.
  std::vector<uint32_t> start(size_t(ncy * ncz) + 1);
  {
    size_t pos = 0;
    for (int64_t key = 0; key <= ncy * ncz; ++key) {
      while (pos < act.size() && (cz[pos] - z_lo) * ncy + (cy[pos] - y_lo) < key) ++pos;
      start[size_t(key)] = uint32_t(pos);
    }
  }
  // Window of cells around a node index that can hold a particle touching it (the scatter's
  // ranges are padded by one node; cells and node units differ by rounding only).
  const int64_t W = int64_t(std::ceil(Rn)) + 4;

  // Per plane: whether each windowed particle reaches the plane, and its row range.
  std::vector<float> pdz(act.size()), pdz2(act.size());
  std::vector<int32_t> pj0(act.size()), pj1(act.size());
  std::vector<SspEntry> entries;
  std::vector<int64_t> wy(size_t(2 * W + 1));
  SspRowScratch sc;
  std::vector<float> rowbuf(size_t(kSums) * size_t(nodes.sx));
  float* out_rows[kSums];
  for (int s = 0; s < kSums; ++s) out_rows[s] = rowbuf.data() + size_t(s) * size_t(nodes.sx);
  std::vector<float> out(size_t(nodes.sx));
  static const BlocksFn blocks = simd::use_avx2() ? k_avx2::ssp_row_blocks : k_sse::ssp_row_blocks;
  static const FinishFn finish = simd::use_avx2() ? k_avx2::ssp_finish_row : k_sse::ssp_finish_row;
  const float tl = float(settings_.t_low);
  const float inv_span = float(1.0 / (settings_.t_high - settings_.t_low));

  for (int64_t k = 0; k < nz; ++k) {
    const int64_t kg = box.lo[2] + k;
    const int64_t za = std::max(kg - W, z_lo), zb = std::min(kg + W, z_hi);
    const float zk = nodes.z[size_t(k)];
    for (int64_t z = za; z <= zb; ++z)
      for (uint32_t pos = start[size_t((z - z_lo) * ncy)]; pos < start[size_t((z - z_lo + 1) * ncy)];
           ++pos) {
        const Active& a = act[pos];
        pj0[pos] = 1;
        pj1[pos] = 0;  // empty unless the plane is reached
        if (k < a.k0 || k > a.k1) continue;
        const float dz = p.z[a.q] - zk;
        const float dz2 = dz * dz;
        if (!(dz2 < R2)) continue;
        int64_t jj0, jj1;
        scatter::node_range(a.uy, std::sqrt(std::max(0.0f, R2 - dz2)) * nodes.inv_dx, ny, jj0,
                            jj1);
        pdz[pos] = dz;
        pdz2[pos] = dz2;
        pj0[pos] = int32_t(jj0);
        pj1[pos] = int32_t(jj1);
      }
    // The y window of each z cell shrinks with its distance from the plane (a particle in
    // cell z is at least |z − kg| − 2 node spacings from it, in node units).
    for (int64_t z = za; z <= zb; ++z) {
      const double dzn = std::max<double>(0.0, double(std::llabs(z - kg)) - 2.0);
      wy[size_t(z - za)] =
          int64_t(std::ceil(std::sqrt(std::max(0.0, double(Rn) * double(Rn) - dzn * dzn)))) + 4;
    }
    for (int64_t j = 0; j < ny; ++j) {
      const int64_t jg = box.lo[1] + j;
      const float yj = nodes.y[size_t(j)];
      entries.clear();
      for (int64_t z = za; z <= zb; ++z) {
          const int64_t ya = std::max(jg - wy[size_t(z - za)], y_lo),
                        yb = std::min(jg + wy[size_t(z - za)], y_hi);
          if (ya > yb) continue;
          const uint32_t b = start[size_t((z - z_lo) * ncy + (ya - y_lo))],
                         e = start[size_t((z - z_lo) * ncy + (yb - y_lo) + 1)];
          for (uint32_t pos = b; pos < e; ++pos) {
            if (j < pj0[pos] || j > pj1[pos]) continue;
            const Active& ap = act[pos];
            const float dy = p.y[ap.q] - yj;
            const float a2 = dy * dy + pdz2[pos];
            if (!(a2 < R2)) continue;
            int64_t i0, i1;
            scatter::node_range(ap.ux, std::sqrt(R2 - a2) * nodes.inv_dx, nx, i0, i1);
            if (i0 > i1) continue;
            entries.push_back({int(i0), int(i1), p.x[ap.q], dy, pdz[pos], a2});
          }
        }
      float* dst = phi.data() + size_t((k * ny + j) * nx);
      if (entries.empty()) {
        std::fill(dst, dst + nx, far);
        continue;
      }
      blocks(entries.data(), entries.size(), int(nx), nodes.x.data(), out_rows, invR2, sixInvR2,
             sc);
      finish(out_rows, out.data(), int(nx), r, far, tl, inv_span);
      std::copy(out.begin(), out.begin() + nx, dst);
    }
  }
  return true;
}

void SolenthalerField::evaluate_scatter(const Lattice& lattice, const NodeBox& box,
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

std::unique_ptr<FieldMethod> make_ssp07_field(const FieldOptions& o, const FieldScale& s) {
  if (o.iso && *o.iso != 0.0)
    throw Error(Stage::settings, "ssp07 is a distance field: its iso value is 0");
  auto f = std::make_unique<SolenthalerField>(SolenthalerSettings{
      s.particle_radius, s.support_radius, o.ssp_t_low, o.ssp_t_high, 0.0});
  f->set_parameters({{"ssp_t_low", {o.ssp_t_low}}, {"ssp_t_high", {o.ssp_t_high}}});
  return f;
}

}  // namespace surfstream
