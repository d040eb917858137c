// Adams–Pauly–Keiser–Guibas per-particle distance field. See adams.h.
//
// Per-particle work is in double from the float particle positions, every sum taken over the
// neighbours NeighborGrid returns (ascending index = the global order), so a particle whose
// whole neighbourhood is gathered gets the same value in every brick. The node scatter is
// ZB05's (S = Σk, D = Σk (x_j − x)) plus E = Σk d_j, in float, particle by particle in the
// global order.
#include "engine/fields/adams.h"

#include <algorithm>
#include <bit>
#include <cstdio>
#include <cstring>
#include <cmath>
#include <limits>
#include <queue>

#include "engine/error.h"
#include "engine/fields/scatter.h"
#include "engine/fields/simd_lanes.h"

namespace surfstream {
namespace {

#define SURFSTREAM_ROWS "engine/fields/adams_rows.inc"
#include "engine/fields/row_kernels.inc"

constexpr double kInf = std::numeric_limits<double>::infinity();

struct PointEval {
  double phi = 0.0;
  double grad[3] = {0, 0, 0};
  bool degenerate = true;  ///< x̄ = x or no support: no usable gradient
};

// φ at q (and ∇φ when want_grad) from the neighbours within R, with per-particle values d.
void eval_point(const NeighborGrid& g, double R, const double* d, double far, double qx,
                double qy, double qz, bool want_grad, std::vector<uint32_t>& nb, PointEval& out) {
  g.query(qx, qy, qz, R, nb);
  const double invR2 = 1.0 / (R * R);
  double S = 0, U[3] = {0, 0, 0}, E = 0, G[3] = {0, 0, 0}, M[9] = {}, F[3] = {0, 0, 0};
  for (uint32_t j : nb) {
    const double u[3] = {double(g.x()[j]) - qx, double(g.y()[j]) - qy, double(g.z()[j]) - qz};
    const double t = std::max(0.0, 1.0 - (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]) * invR2);
    const double k = t * t * t;
    S += k;
    E += k * d[j];
    for (int a = 0; a < 3; ++a) U[a] += k * u[a];
    if (want_grad) {
      const double gw = 6.0 * t * t * invR2;
      for (int a = 0; a < 3; ++a) {
        G[a] += gw * u[a];
        F[a] += gw * u[a] * d[j];
        for (int b = 0; b < 3; ++b) M[3 * a + b] += gw * u[a] * u[b];
      }
    }
  }
  out.degenerate = true;
  out.grad[0] = out.grad[1] = out.grad[2] = 0.0;
  if (!(S > 0.0)) {
    out.phi = far;
    return;
  }
  const double v[3] = {-U[0] / S, -U[1] / S, -U[2] / S};  // x − x̄
  const double len = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  const double dbar = E / S;
  out.phi = len - dbar;
  if (!want_grad || !(len > 0.0)) return;
  const double u[3] = {v[0] / len, v[1] / len, v[2] / len};
  for (int b = 0; b < 3; ++b) {
    double jt = 0.0;  // (Jᵀu)_b = Σ_a J_ab u_a, J_ab = (M_ab − U_a G_b / S) / S
    for (int a = 0; a < 3; ++a) jt += (M[3 * a + b] - U[a] * G[b] / S) / S * u[a];
    const double grad_dbar = (F[b] - dbar * G[b]) / S;
    out.grad[b] = u[b] - jt - grad_dbar;
  }
  out.degenerate = false;
}

bool in_zone(const LatticeParticles& p, size_t i, const DistanceZone& z, double margin) {
  if (z.all) return true;
  const double c[3] = {p.x[i], p.y[i], p.z[i]};
  for (int a = 0; a < 3; ++a)
    if (!(c[a] >= z.lo[a] - margin && c[a] <= z.hi[a] + margin)) return false;
  return true;
}

enum Kind : uint8_t { kOutside, kSource, kTentative, kInterior };

}  // namespace

double DistanceCarry::find(int64_t key) const {
  auto it = std::lower_bound(id.begin(), id.end(), key);
  if (it == id.end() || *it != key) return std::numeric_limits<double>::quiet_NaN();
  return d[size_t(it - id.begin())];
}

void apkg07_distances(const AdamsSettings& s, const LatticeParticles& p, const NeighborGrid& grid,
                      std::span<const double> init, const DistanceZone& zone,
                      std::vector<double>& d) {
  const size_t n = p.size();
  const double R = s.support_radius, r = s.particle_radius, cap = s.d_cap;
  const double ell = s.search_length;
  const double L = R + ell + cap;
  const int S = s.sweeps;
  const double far = s.far_value;
  d.assign(n, cap);
  std::vector<uint32_t> nb;

  // 1. Initialisation on T_0 = box + R + S·L: the carried value, else r — with d ≡ r the field
  // is exactly ZB05's, so the first sweep measures each particle's distance to the ZB05
  // surface along ∇φ_ZB.
  const double m0 = R + S * L;
  for (size_t i = 0; i < n; ++i) {
    if (!in_zone(p, i, zone, m0)) continue;
    const double v = init.empty() || std::isnan(init[i]) ? r : init[i];
    d[i] = std::clamp(v, 0.0, cap);
  }

  // 2. Sweeps: sweep k recomputes C_k = box + R + (S − k)·L + d_cap.
  std::vector<double> old, dist(n);
  std::vector<uint8_t> kind(n);
  using Item = std::pair<double, uint32_t>;
  for (int sweep = 1; sweep <= S; ++sweep) {
    old = d;
    const double mc = R + (S - sweep) * L + cap;
    for (size_t i = 0; i < n; ++i) {
      kind[i] = kOutside;
      dist[i] = old[i];
      if (!in_zone(p, i, zone, mc)) continue;
      const double xi[3] = {p.x[i], p.y[i], p.z[i]};
      PointEval e0;
      eval_point(grid, R, old.data(), far, xi[0], xi[1], xi[2], true, nb, e0);
      const double gl = std::sqrt(e0.grad[0] * e0.grad[0] + e0.grad[1] * e0.grad[1] +
                                  e0.grad[2] * e0.grad[2]);
      if (e0.degenerate || !(gl >= 1e-4)) {
        // Medial (no usable gradient: a lattice-exact interior site, a sheet's mid-plane, an
        // isolated particle): propagated like the interior; unreached, an isolated particle
        // keeps its old d, any other takes d_cap.
        kind[i] = nb.size() > 1 ? kInterior : kTentative;
        dist[i] = kInf;
        continue;
      }
      if (e0.phi == 0.0) {
        kind[i] = kSource;
        dist[i] = 0.0;
        continue;
      }
      const double sigma = e0.phi < 0.0 ? 1.0 : -1.0;
      const double nrm[3] = {sigma * e0.grad[0] / gl, sigma * e0.grad[1] / gl,
                             sigma * e0.grad[2] / gl};
      PointEval e;
      auto f = [&](double t) {
        eval_point(grid, R, old.data(), far, xi[0] + t * nrm[0], xi[1] + t * nrm[1],
                   xi[2] + t * nrm[2], false, nb, e);
        return e.phi;
      };
      const bool in0 = e0.phi < 0.0;
      const double f1 = f(0.5 * ell);
      double a = 0.0, b = 0.0, fa = 0.0, fb = 0.0;
      bool found = false;
      if ((f1 < 0.0) != in0) {
        a = 0.0, fa = e0.phi, b = 0.5 * ell, fb = f1, found = true;
      } else {
        const double f2 = f(ell);
        if ((f2 < 0.0) != in0) a = 0.5 * ell, fa = f1, b = ell, fb = f2, found = true;
      }
      if (!found) {
        if (in0) {
          kind[i] = kInterior;
          dist[i] = kInf;
        } else {
          kind[i] = kSource;  // farther than ℓ outside its surface: d < −ℓ, clamped to 0
          dist[i] = 0.0;
        }
        continue;
      }
      const double m = 0.5 * (a + b), fm = f(m);  // one bisection step
      if ((fm < 0.0) != (fa < 0.0)) b = m, fb = fm;
      else a = m, fa = fm;
      const double t = a + (b - a) * (fa / (fa - fb));
      kind[i] = kSource;
      dist[i] = sigma > 0.0 ? std::min(t, cap) : 0.0;
    }
    // Interior: Dijkstra from the sources and tentative values, hops within R, up to d_cap.
    std::priority_queue<Item, std::vector<Item>, std::greater<Item>> heap;
    for (size_t i = 0; i < n; ++i)
      if (kind[i] == kSource && dist[i] < cap) heap.push({dist[i], uint32_t(i)});
    while (!heap.empty()) {
      const auto [di, i] = heap.top();
      heap.pop();
      if (di != dist[i]) continue;  // stale
      grid.neighbors(i, R, nb);
      for (uint32_t j : nb) {
        if (kind[j] != kInterior && kind[j] != kTentative) continue;
        const double dx = double(p.x[j]) - p.x[i], dy = double(p.y[j]) - p.y[i],
                     dz = double(p.z[j]) - p.z[i];
        const double c = di + std::sqrt(dx * dx + dy * dy + dz * dz);
        if (c < dist[j]) {
          dist[j] = c;
          if (c < cap) heap.push({c, j});
        }
      }
    }
    for (size_t i = 0; i < n; ++i) {
      if (kind[i] == kOutside) continue;
      const double v = kind[i] == kTentative && dist[i] == kInf ? old[i] : dist[i];
      d[i] = std::clamp(v, 0.0, cap);
    }
  }
}

AdamsField::AdamsField(const AdamsSettings& s) : settings_(s) {
  if (!(s.particle_radius > 0.0) || !std::isfinite(s.particle_radius))
    throw Error(Stage::settings, "particle radius must be positive and finite");
  if (!(s.support_radius > 0.0) || !std::isfinite(s.support_radius))
    throw Error(Stage::settings, "kernel support radius must be positive and finite");
  if (s.sweeps < 0 || s.sweeps > 16)
    throw Error(Stage::settings, "--apkg-sweeps must be between 0 and 16");
  if (!(s.d_cap >= 0.0) || !std::isfinite(s.d_cap))
    throw Error(Stage::settings, "--apkg-d-cap must be positive and finite");
  if (settings_.d_cap <= 0.0) settings_.d_cap = settings_.support_radius;
  if (settings_.d_cap > 64.0 * settings_.particle_radius)
    throw Error(Stage::settings, "--apkg-d-cap above 64 r is absurd");
  if (settings_.far_value <= 0.0) settings_.far_value = settings_.support_radius;
  if (settings_.search_length <= 0.0) settings_.search_length = 2.0 * settings_.particle_radius;
}

double AdamsField::sweep_reach() const {
  const AdamsSettings& s = settings_;
  return s.support_radius + s.search_length + s.d_cap;
}

double AdamsField::particle_reach() const {
  return settings_.support_radius + settings_.sweeps * sweep_reach();
}

std::string AdamsDistances::signature() const {
  const AdamsSettings& s = field_.settings_;
  char buf[256];
  std::snprintf(buf, sizeof buf, "apkg07_distances R=%.17g sweeps=%d cap=%.17g ell=%.17g "
                "carry=%llu", s.support_radius, s.sweeps, s.d_cap, s.search_length,
                (unsigned long long)(field_.carry_ ? field_.carry_generation_ : 0));
  return buf;
}

double AdamsDistances::reach() const { return field_.sweep_reach(); }
int AdamsDistances::passes() const { return field_.settings_.sweeps + 1; }
double AdamsDistances::pass_reach(int pass) const {
  return pass == 0 ? field_.settings_.particle_radius : field_.sweep_reach();
}

double AdamsDistances::distance(const LatticeParticles& p, size_t i) {
  uint32_t w[2];
  std::memcpy(w, p.quantities.data() + 2 * i, sizeof w);
  const uint64_t bits = uint64_t(w[0]) | (uint64_t(w[1]) << 32);
  return std::bit_cast<double>(bits);
}

namespace {
void put_distance(double d, float* out) {
  const uint64_t bits = std::bit_cast<uint64_t>(d);
  const uint32_t w[2] = {uint32_t(bits), uint32_t(bits >> 32)};
  std::memcpy(out, w, sizeof w);
}
}  // namespace

void AdamsDistances::compute(int pass, const Lattice&, const LatticeParticles& p,
                             std::span<const uint32_t> targets, std::span<float> out) const {
  const AdamsSettings& s = field_.settings_;
  std::vector<double> d(targets.size());
  if (pass == 0) {
    // d_i⁰: the carried value of the previous frame, else r; clamped to [0, d_cap].
    const DistanceCarry* carry = field_.carry_.get();
    for (size_t t = 0; t < targets.size(); ++t) {
      const double c = carry && !p.id.empty() ? carry->find(p.id[targets[t]])
                                              : std::numeric_limits<double>::quiet_NaN();
      d[t] = std::clamp(std::isnan(c) ? s.particle_radius : c, 0.0, s.d_cap);
    }
  } else {
    // One sweep from the previous pass's values, on the zone of the targets.
    if (p.quantity_channels != 2)
      throw Error(Stage::field, "apkg07: a sweep without the previous distances");
    std::vector<double> init(p.size());
    for (size_t i = 0; i < p.size(); ++i) init[i] = distance(p, i);
    DistanceZone zone;
    zone.all = false;
    for (int a = 0; a < 3; ++a) {
      zone.lo[a] = INFINITY;
      zone.hi[a] = -INFINITY;
    }
    for (uint32_t i : targets) {
      const double c[3] = {p.x[i], p.y[i], p.z[i]};
      for (int a = 0; a < 3; ++a) {
        zone.lo[a] = std::min(zone.lo[a], c[a]);
        zone.hi[a] = std::max(zone.hi[a], c[a]);
      }
    }
    // Only the targets' values are needed (not every particle within R of them, as for a
    // node box): shrinking the zone by R limits the kinds computed to the particles within
    // d_cap of the targets — the only ones a target's propagation can pass through — and the
    // initial values to those within L (the box may invert; the zone tests stay right).
    for (int a = 0; a < 3; ++a) {
      zone.lo[a] += s.support_radius;
      zone.hi[a] -= s.support_radius;
    }
    AdamsSettings one = s;
    one.sweeps = 1;
    NeighborGrid grid;
    grid.build(p, s.support_radius);
    std::vector<double> all;
    apkg07_distances(one, p, grid, init, zone, all);
    for (size_t t = 0; t < targets.size(); ++t) d[t] = all[targets[t]];
  }
  for (size_t t = 0; t < targets.size(); ++t) put_distance(d[t], out.data() + 2 * t);
  if (pass + 1 == passes()) field_.record(p, targets, d);
}

void AdamsField::record(const LatticeParticles& p, std::span<const uint32_t> targets,
                        std::span<const double> d) const {
  std::lock_guard<std::mutex> lock(record_mutex_);
  if (!recording_ || p.id.empty()) return;
  for (size_t t = 0; t < targets.size(); ++t) recorded_.push_back({p.id[targets[t]], d[t]});
}

size_t AdamsField::workspace_bytes(const NodeBox& box) const {
  return size_t(simd::padded_row(box.size(0)) * box.size(1) * box.size(2)) * 5 * sizeof(float);
}

void AdamsField::set_recording(bool on) {
  std::lock_guard<std::mutex> lock(record_mutex_);
  recording_ = on;
  if (!on) recorded_.clear();
}

size_t AdamsField::recorded_bytes() const {
  std::lock_guard<std::mutex> lock(record_mutex_);
  return recorded_.capacity() * sizeof(recorded_[0]);
}

DistanceCarry AdamsField::take_recorded() {
  std::vector<std::pair<int64_t, double>> v;
  {
    std::lock_guard<std::mutex> lock(record_mutex_);
    v.swap(recorded_);
    recording_ = false;
  }
  std::sort(v.begin(), v.end());
  DistanceCarry c;
  for (const auto& [id, d] : v)
    if (c.id.empty() || c.id.back() != id) {
      c.id.push_back(id);
      c.d.push_back(d);
    }
  return c;
}

void AdamsField::evaluate(const Lattice& lattice, const NodeBox& box, const LatticeParticles& p,
                          std::span<float> phi, FieldWorkspace& ws) const {
  if (p.size() > 0 && (p.quantity_channels != 2 || p.quantities.size() != 2 * p.size()))
    throw Error(Stage::field, "apkg07: the gathered particles carry no distances (the "
                              "per-particle pass did not run)");
  scatter(lattice, box, p, [&](size_t i) { return AdamsDistances::distance(p, i); }, phi, ws);
}

void AdamsField::evaluate_with_init(const Lattice& lattice, const NodeBox& box,
                                    const LatticeParticles& p, std::span<const double> init,
                                    std::span<float> phi, FieldWorkspace& ws) const {
  if (!init.empty() && init.size() != p.size())
    throw Error(Stage::settings, "apkg07: one initial distance per particle expected");
  std::vector<double> d;
  if (p.size() > 0) {
    NeighborGrid grid;
    grid.build(p, settings_.support_radius);
    DistanceZone zone;
    zone.all = false;
    for (int a = 0; a < 3; ++a) {
      zone.lo[a] = double(lattice.rel(box.lo[a]));
      zone.hi[a] = double(lattice.rel(box.hi[a]));
    }
    apkg07_distances(settings_, p, grid, init, zone, d);
  }
  scatter(lattice, box, p, [&](size_t i) { return d[i]; }, phi, ws);
}

void AdamsField::scatter(const Lattice& lattice, const NodeBox& box, const LatticeParticles& p,
                         const std::function<double(size_t)>& d, std::span<float> phi,
                         FieldWorkspace& ws) const {
  scatter::NodeAxes nodes;
  scatter::node_axes(lattice, box, nodes);
  const size_t n = nodes.padded_count();
  ws.acc.assign(5 * n, 0.0f);
  float* S = ws.acc.data();
  float* Dx = S + n;
  float* Dy = Dx + n;
  float* Dz = Dy + n;
  float* E = Dz + n;
  const double R = settings_.support_radius;

  std::vector<uint32_t> active;
  scatter::active_particles(lattice, box, p, R, active);
  if (!active.empty()) {
    const float R2 = float(R * R);
    const float invR2 = 1.0f / R2;
    const float Rn = float(R / lattice.dx);
    const float* nx = nodes.x.data();
    static const auto row_kernel = simd::use_avx2() ? k_avx2::adams_row : k_sse::adams_row;
    for (uint32_t q : active) {
      const float px = p.x[q], py = p.y[q], pz = p.z[q];
      const float dq = float(d(q));
      scatter::for_each_sphere_row(
          nodes, px, py, pz, R2, Rn, [&](size_t row, int i0, int i1, float dy, float dz, float a) {
            row_kernel(S + row, Dx + row, Dy + row, Dz + row, E + row, nx, i0, i1, px, dy, dz, a,
                       invR2, dq);
          });
    }
  }
  const float far = float(settings_.far_value);
  for (int64_t row = 0; row < nodes.ny * nodes.nz; ++row)
    for (int64_t i = 0; i < nodes.nx; ++i) {
      const size_t m = size_t(row) * size_t(nodes.sx) + size_t(i);
      const float sm = S[m];
      float v = far;
      if (sm > 0.0f) {
        const float len = std::sqrt(Dx[m] * Dx[m] + Dy[m] * Dy[m] + Dz[m] * Dz[m]);
        v = std::min(len / sm - E[m] / sm, far);
      }
      phi[size_t(row * nodes.nx + i)] = v;
    }
}

}  // namespace surfstream
