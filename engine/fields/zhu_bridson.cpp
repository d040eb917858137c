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
#include <vector>

#include "engine/error.h"
#include "engine/fields/field_factory.h"
#include "engine/fields/scatter.h"

namespace surfstream {
namespace {

#define SURFSTREAM_ROWS "engine/fields/zhu_bridson_rows.inc"
#include "engine/fields/row_kernels.inc"

using ScatterFn = void (*)(float*, float*, float*, float*, const scatter::NodeAxes&,
                           const LatticeParticles&, float, float, float);

// Normalises v in place; false when degenerate.
bool normalise(double v[3]) {
  const double len = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  if (!(len > 0.0) || !std::isfinite(len)) return false;
  for (int a = 0; a < 3; ++a) v[a] /= len;
  return true;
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
  // Rows padded (simd::padded_row), so a row's last SIMD step never leaves its own row; the
  // padding nodes carry finite coordinates and are never read back.
  scatter::NodeAxes nodes;
  scatter::node_axes(lattice, box, nodes);
  const int64_t nx = nodes.nx, ny = nodes.ny, sx = nodes.sx;
  const size_t n = nodes.padded_count();
  ws.acc.assign(4 * n, 0.0f);
  float* S = ws.acc.data();
  float* Dx = S + n;
  float* Dy = Dx + n;
  float* Dz = Dy + n;

  const double R = settings_.support_radius;
  const float R2 = float(R * R);
  const float invR2 = 1.0f / R2;
  const float Rn = float(R / lattice.dx);  // support in cells
  static const ScatterFn scatter_all = simd::use_avx2() ? k_avx2::zb_scatter : k_sse::zb_scatter;
  scatter_all(S, Dx, Dy, Dz, nodes, p, R2, Rn, invR2);

  const float r = float(settings_.particle_radius);
  const float far = float(settings_.far_value);
  for (int64_t row = 0; row < ny * nodes.nz; ++row)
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

void zb05_gradient_normals(const Lattice& lattice, const LatticeParticles& p,
                           double support_radius, std::span<const float> world_positions,
                           std::span<float> normals) {
  const size_t nv = world_positions.size() / 3;
  const double R = support_radius, R2 = R * R, inv_R2 = 1.0 / R2;
  // A uniform grid of cell size R over the particles' bounding box, only to find candidates;
  // the candidates of a vertex are then sorted by particle index, so the sum runs in the global
  // order whatever the grid (and the brick) looks like.
  const size_t np = p.size();
  if (np == 0) {
    std::fill(normals.begin(), normals.end(), 0.0f);
    return;
  }
  double lo[3] = {p.x[0], p.y[0], p.z[0]}, hi[3] = {lo[0], lo[1], lo[2]};
  const std::vector<float>* c[3] = {&p.x, &p.y, &p.z};
  for (int a = 0; a < 3; ++a)
    for (float v : *c[a]) {
      lo[a] = std::min(lo[a], double(v));
      hi[a] = std::max(hi[a], double(v));
    }
  int64_t dim[3];
  for (int a = 0; a < 3; ++a) dim[a] = std::max<int64_t>(1, int64_t((hi[a] - lo[a]) / R) + 1);
  auto cell = [&](int a, double x) {
    return std::clamp<int64_t>(int64_t(std::floor((x - lo[a]) / R)), 0, dim[a] - 1);
  };
  std::vector<uint32_t> start(size_t(dim[0] * dim[1] * dim[2]) + 1, 0), order(np);
  std::vector<uint32_t> cell_of(np);
  for (size_t q = 0; q < np; ++q) {
    cell_of[q] = uint32_t((cell(2, p.z[q]) * dim[1] + cell(1, p.y[q])) * dim[0] + cell(0, p.x[q]));
    start[cell_of[q] + 1]++;
  }
  for (size_t s = 1; s < start.size(); ++s) start[s] += start[s - 1];
  {
    std::vector<uint32_t> fill(start.begin(), start.end() - 1);
    for (size_t q = 0; q < np; ++q) order[fill[cell_of[q]]++] = uint32_t(q);
  }
  std::vector<uint32_t> cand;
  std::vector<double> w, gk;  // per candidate: kernel value, kernel derivative factor
  for (size_t v = 0; v < nv; ++v) {
    // Vertex in the lattice-relative frame, in double (the same operation in every brick).
    double x[3];
    for (int a = 0; a < 3; ++a) x[a] = double(world_positions[3 * v + a]) - lattice.anchor[a];
    cand.clear();
    int64_t c0[3], c1[3];
    for (int a = 0; a < 3; ++a) {
      c0[a] = cell(a, x[a] - R);
      c1[a] = cell(a, x[a] + R);
    }
    for (int64_t k = c0[2]; k <= c1[2]; ++k)
      for (int64_t j = c0[1]; j <= c1[1]; ++j)
        for (int64_t i = c0[0]; i <= c1[0]; ++i) {
          const size_t s = size_t((k * dim[1] + j) * dim[0] + i);
          cand.insert(cand.end(), order.begin() + start[s], order.begin() + start[s + 1]);
        }
    std::sort(cand.begin(), cand.end());
    // Pass 1: S = Σ k_j and D = Σ k_j (x_j − x); keep only particles strictly inside R.
    double S = 0, D[3] = {0, 0, 0};
    size_t used = 0;
    for (uint32_t q : cand) {
      const double d[3] = {double(p.x[q]) - x[0], double(p.y[q]) - x[1], double(p.z[q]) - x[2]};
      const double s2 = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) * inv_R2;
      if (!(s2 < 1.0)) continue;
      const double t = 1.0 - s2;
      const double kj = t * t * t;
      S += kj;
      for (int a = 0; a < 3; ++a) D[a] += kj * d[a];
      cand[used++] = q;
    }
    cand.resize(used);
    float* out = &normals[3 * v];
    if (!(S > 0.0)) {
      out[0] = out[1] = out[2] = 0.0f;
      continue;
    }
    const double m[3] = {D[0] / S, D[1] / S, D[2] / S};  // x̄ − x
    double u[3] = {-m[0], -m[1], -m[2]};                  // (x − x̄)/|x − x̄|
    if (!normalise(u)) {
      out[0] = out[1] = out[2] = 0.0f;
      continue;
    }
    // Pass 2: Jᵀu = (1/S) Σ_j ((x_j − x̄)·u) ∇k_j, ∇k_j = −6(1 − s²)² (x − x_j)/R².
    double Ju[3] = {0, 0, 0};
    for (uint32_t q : cand) {
      const double d[3] = {double(p.x[q]) - x[0], double(p.y[q]) - x[1], double(p.z[q]) - x[2]};
      const double s2 = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) * inv_R2;
      const double t = 1.0 - s2;
      const double f = -6.0 * t * t * inv_R2;  // ∇k_j = f · (x − x_j) = −f · d
      const double proj = (d[0] - m[0]) * u[0] + (d[1] - m[1]) * u[1] + (d[2] - m[2]) * u[2];
      for (int a = 0; a < 3; ++a) Ju[a] += proj * (-f * d[a]);
    }
    double g[3];
    for (int a = 0; a < 3; ++a) g[a] = u[a] - Ju[a] / S;
    if (!normalise(g)) g[0] = g[1] = g[2] = 0.0;
    for (int a = 0; a < 3; ++a) out[a] = float(g[a]);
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
