// sph_color.h — the SPH colour field splashsurf reconstructs (methods.md §10):
//   c(x) = Σ_j (m/ρ_j) W(x − x_j),  ρ_j = m Σ_k W(x_j − x_k),
// W the cubic spline with support h_c = K·r (splashsurf's -l L is K = 2L). φ = iso_c − c,
// iso() = 0, --iso sets iso_c in (0, 1] (default 0.6); unreached nodes hold iso_c.
// Densities once per particle in the per-particle pass (SphInverseDensity, summed in double in
// the global order), so the halo is h_c alone. Differences from splashsurf: docs/methods.md.
// Cost: O(neighbours) per particle once, then per brick O(support nodes) per active particle.
#pragma once
#include "engine/fields/field.h"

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

}  // namespace surfstream
