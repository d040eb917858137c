// sph_color.h — the SPH colour field splashsurf reconstructs (methods.md §10):
//   c(x) = Σ_j (m/ρ_j) W(x − x_j),  ρ_j = m Σ_k W(x_j − x_k),
// W the cubic spline with compact support h_c = K·r (sph_kernel.h; K = --kernel-radius, so
// splashsurf's -l L is K = 2L and its default -l 2 is our default K = 4). m cancels.
//
// Sign convention (documented): the engine meshes φ < iso as inside, the colour field is inside
// where c > iso_c, so the node value is φ = iso_c − c and iso() = 0. --iso sets iso_c (default
// 0.6, splashsurf's -t); it must lie in (0, 1]. Unreached nodes hold outside_value() = iso_c
// (c = 0 far from every particle).
//
// Densities: computed once per particle by the per-particle pass (particle_quantities.h) as the
// quantity 1/ρ̂_j (SphInverseDensity: neighbours within h_c in the global order, summed in
// double, stored as the float weight the scatter uses), so the halo is the kernel support h_c
// alone: particle_reach = h_c.
//
// Known differences from splashsurf: (1) splashsurf computes densities once over all particles,
// as we do (the same neighbour sets, hence the same values to float/double rounding: ours are
// summed in double in the global order).
// (2) splashsurf evaluates c in double (f64 builds) or f32 on its own sparse grid; we scatter in
// float with the cubic spline evaluated per node as 6q²(q − 1) + 1 / 2(1 − q)³. (3) With the
// actual ρ_j (both codes) an isolated particle peaks at c = 1 and gives a sphere of radius
// q*·h_c, P(q*) = iso_c (≈ 0.311 h_c = 1.244 r at the defaults); with a rest density ρ₀ = m/(2r)³
// it would peak at (2r)³ W(0) = 1/π ≈ 0.32 < 0.6 and vanish (not done here).
// Cost: O(neighbours) per particle once (the pass), then per brick one accumulator per node and
// O(support nodes) per active particle.
#pragma once
#include "engine/fields/field.h"
#include "engine/fields/field_factory.h"

namespace surfstream {

struct SphColorSettings {
  double particle_radius = 0.0;  ///< r, world units, > 0
  double support_radius = 0.0;   ///< h_c, world units (K·r; default 4 r)
  double iso_color = 0.6;        ///< iso_c: inside is c > iso_c; in (0, 1]
};

/// The per-particle weight of the colour field: float(1/ρ̂_j), ρ̂_j = Σ_k P(|x_j − x_k|/h_c).
class SphInverseDensity final : public ParticleQuantity {
 public:
  explicit SphInverseDensity(double support) : support_(support) {}
  std::string signature() const override;
  uint32_t channels() const override { return 1; }
  double reach() const override { return support_; }
  void compute(int pass, const Lattice& lattice, const LatticeParticles& p,
               std::span<const uint32_t> targets, std::span<float> out) const override;

 private:
  double support_;
};

class SphColorField final : public FieldMethod {
 public:
  explicit SphColorField(const SphColorSettings& s);
  std::string name() const override { return "sph"; }
  float iso() const override { return 0.0f; }
  HaloSpec halo() const override { return {0, settings_.support_radius}; }
  const ParticleQuantity* particle_quantity() const override { return &density_; }
  float outside_value() const override { return float(settings_.iso_color); }
  void evaluate(const Lattice& lattice, const NodeBox& box, const LatticeParticles& particles,
                std::span<float> phi, FieldWorkspace& workspace) const override;
  size_t workspace_bytes(const NodeBox& box) const override;
  const SphColorSettings& settings() const { return settings_; }

 private:
  SphColorSettings settings_;
  SphInverseDensity density_;
};

/// The --method sph entry of the field registry (field_factory.cpp).
std::unique_ptr<FieldMethod> make_sph_field(const FieldOptions& o, const FieldScale& s);

}  // namespace surfstream
