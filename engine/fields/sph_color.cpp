// SPH colour field by particle scatter. See sph_color.h.
//
// Per brick: each active particle (within h_c of the box on every axis) adds P(q)/ρ̂_j to the
// nodes of its support, in the global order, in float, with 1/ρ̂_j the quantity the
// per-particle pass computed once (SphInverseDensity, sph_kernel.h); φ = iso_c − c.
#include "engine/fields/sph_color.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "engine/error.h"
#include "engine/fields/field_factory.h"
#include "engine/fields/scatter.h"
#include "engine/kernels/sph_kernel.h"
#include "engine/neighbor_grid.h"

namespace surfstream {
namespace {

#define SURFSTREAM_ROWS "engine/fields/sph_color_rows.inc"
#include "engine/fields/row_kernels.inc"

using ScatterFn = void (*)(float*, const scatter::NodeAxes&, const LatticeParticles&,
                          const std::vector<uint32_t>&, float, float, float);

}  // namespace

std::string SphInverseDensity::signature() const {
  char buf[64];
  std::snprintf(buf, sizeof buf, "sph_inverse_density h=%.17g", support_);
  return buf;
}

void SphInverseDensity::compute(int, const Lattice&, const LatticeParticles& p,
                                std::span<const uint32_t> targets, std::span<float> out) const {
  // Cells of half the support: fewer candidates per query, the same neighbour lists.
  NeighborGrid grid;
  grid.build(p, support_, 2);
  std::vector<uint32_t> active(targets.begin(), targets.end()), scratch;
  std::vector<double> rho;
  sph_densities(p, grid, active, support_, rho, scratch);
  for (size_t t = 0; t < targets.size(); ++t) out[t] = float(1.0 / rho[t]);
}

SphColorField::SphColorField(const SphColorSettings& s)
    : settings_(s), density_(s.support_radius) {
  if (!(s.particle_radius > 0.0) || !std::isfinite(s.particle_radius))
    throw Error(Stage::settings, "particle radius must be positive and finite");
  if (!(s.support_radius > 0.0) || !std::isfinite(s.support_radius))
    throw Error(Stage::settings, "kernel support radius must be positive and finite");
  if (!(s.iso_color > 0.0 && s.iso_color <= 1.0))
    throw Error(Stage::settings, "sph: the colour iso value must lie in (0, 1]");
}

size_t SphColorField::workspace_bytes(const NodeBox& box) const {
  return size_t(simd::padded_row(box.size(0)) * box.size(1) * box.size(2)) * sizeof(float);
}

void SphColorField::evaluate(const Lattice& lattice, const NodeBox& box,
                             const LatticeParticles& p, std::span<float> phi,
                             FieldWorkspace& ws) const {
  scatter::NodeAxes nodes;
  scatter::node_axes(lattice, box, nodes);
  const size_t n = nodes.padded_count();
  ws.acc.assign(n, 0.0f);
  float* c = ws.acc.data();
  const double h = settings_.support_radius;

  std::vector<uint32_t> active;
  scatter::active_particles(lattice, box, p, h, active);
  if (!active.empty()) {
    if (p.quantity_channels != 1 || p.quantities.size() != p.size())
      throw Error(Stage::field, "sph: the gathered particles carry no densities (the "
                                "per-particle pass did not run)");

    const float R2 = float(h * h);
    const float invH = float(1.0 / h);
    const float Rn = float(h / lattice.dx);
    static const ScatterFn scatter_all = simd::use_avx2() ? k_avx2::sph_scatter : k_sse::sph_scatter;
    scatter_all(c, nodes, p, active, R2, Rn, invH);
  }
  const float iso_c = float(settings_.iso_color);
  for (int64_t row = 0; row < nodes.ny * nodes.nz; ++row)
    for (int64_t i = 0; i < nodes.nx; ++i)
      phi[size_t(row * nodes.nx + i)] = iso_c - c[size_t(row * nodes.sx + i)];
}

std::unique_ptr<FieldMethod> make_sph_field(const FieldOptions& o, const FieldScale& s) {
  return std::make_unique<SphColorField>(
      SphColorSettings{s.particle_radius, s.support_radius, o.iso.value_or(0.6)});
}

}  // namespace surfstream
