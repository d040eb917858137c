// zhu_bridson.h — the averaged-position sphere field φ(x) = |x − x̄(x)| − r.
// Zhu & Bridson, "Animating sand as a fluid", SIGGRAPH 2005 (methods.md §1): kernel
// k(s) = max(0, 1 − s²)³ with s = |x − x_i|/R, x̄ the kernel-weighted mean of particle centres.
// Limits: fills grooves ("webbing") and erodes flat surfaces for large R; cost O(N·(R/Δx)³)
// kernel evaluations, scattered particle by particle, SIMD over node rows.
#pragma once
#include "engine/fields/field.h"

namespace surfstream {

struct ZhuBridsonSettings {
  double particle_radius = 0.0;  ///< r, world units, > 0 (all particles share it)
  double support_radius = 0.0;   ///< R, world units; default 4 r. Must exceed r + √3 Δx.
  /// Value of nodes no particle reaches, world units; 0 means R (bounded, never huge).
  double far_value = 0.0;
};

class ZhuBridsonField final : public FieldMethod {
 public:
  explicit ZhuBridsonField(const ZhuBridsonSettings& s);
  std::string name() const override { return "zb05"; }
  bool distance_field() const override { return true; }
  bool analytic_normals() const override { return true; }
  float iso() const override { return 0.0f; }
  HaloSpec halo() const override { return {0, settings_.support_radius}; }
  float outside_value() const override { return float(settings_.far_value); }
  void evaluate(const Lattice& lattice, const NodeBox& box, const LatticeParticles& particles,
                std::span<float> phi, FieldWorkspace& workspace) const override;
  size_t workspace_bytes(const NodeBox& box) const override {
    return size_t(((box.size(0) + 7) / 8 * 8 + 8) * box.size(1) * box.size(2)) * 4 * sizeof(float);
  }
  /// Analytic ZB05 gradient (methods.md §1–2), see zb05_gradient_normals below.
  bool vertex_normals(const Lattice& lattice, const LatticeParticles& particles,
                      std::span<const float> world_positions,
                      std::span<float> normals) const override;

 private:
  ZhuBridsonSettings settings_;
};

/// The ZB05 analytic gradient ∇φ = u − (1/S) Σ_j ((x_j − x̄)·u) ∇k_j at each world position,
/// kernel k(s) = (1 − s²)³, support R, with u = (x − x̄)/|x − x̄| and
/// ∇k_j = −6(1 − s_j²)² (x − x_j)/R² (the closed form of (I − J)ᵀ u; ∇r̄ = 0 for equal radii).
/// Particles are summed in their array order (the global order), in double, so equal inputs give
/// bit-identical normals in every brick. Writes unit vectors, or (0,0,0) where degenerate.
void zb05_gradient_normals(const Lattice& lattice, const LatticeParticles& particles,
                           double support_radius, std::span<const float> world_positions,
                           std::span<float> normals);

}  // namespace surfstream
