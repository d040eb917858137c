// solenthaler.h — ZB05 with the Jacobian correction of Solenthaler, Schläfli & Pajarola 2007
// ("A unified particle model for fluid–solid interactions", methods.md §2):
//   φ(x) = |x − x̄(x)| − r·f(EVmax(J)),   J = ∂x̄/∂x,  ZB05's kernel (support R = K·r),
// f = 1 below t_low, 0 from t_high, a smooth cubic between: where x̄ moves fast with x (the
// ZB05 "webbing" in concave gaps) EVmax is large and the spurious surface goes. EVmax: the
// largest eigenvalue of (J + Jᵀ)/2 (analytic 3×3 formula; float SIMD in the field).
// Distance-like, φ < 0 inside, iso 0; unreached nodes hold R. Halo: particle_reach = R.
// Cost: ZB05's per-(particle, node) work with 13 sums instead of 4, then one eigenvalue per
// node; evaluated row by row, bit-identical to the particle-major scatter. Notes:
// docs/methods.md.
#pragma once
#include <array>
#include <vector>

#include "engine/fields/field.h"

namespace surfstream {

struct SolenthalerSettings {
  double particle_radius = 0.0;  ///< r, world units, > 0
  double support_radius = 0.0;   ///< R, world units; default 4 r (--kernel-radius)
  double t_low = 0.4;            ///< --ssp-t-low: EVmax below this keeps f = 1 (dimensionless)
  double t_high = 3.5;           ///< --ssp-t-high: EVmax at or above this gives f = 0
  double far_value = 0.0;        ///< value of unreached nodes, world units; 0 means R
  /// Evaluation order (same values either way): true, row by row with each row's sums in
  /// registers (needs the particles in the global order; otherwise it falls back); false, the
  /// particle-major scatter (the reference the tests compare against).
  bool row_major = true;
};

class SolenthalerField final : public FieldMethod {
 public:
  explicit SolenthalerField(const SolenthalerSettings& s);
  std::string name() const override { return "ssp07"; }
  bool distance_field() const override { return true; }
  float iso() const override { return 0.0f; }
  HaloSpec halo() const override { return {0, settings_.support_radius}; }
  float outside_value() const override { return float(settings_.far_value); }
  void evaluate(const Lattice& lattice, const NodeBox& box, const LatticeParticles& particles,
                std::span<float> phi, FieldWorkspace& workspace) const override;
  size_t workspace_bytes(const NodeBox& box) const override;
  const SolenthalerSettings& settings() const { return settings_; }

 private:
  bool evaluate_rows(const Lattice& lattice, const NodeBox& box, const LatticeParticles& p,
                     std::span<float> phi) const;
  void evaluate_scatter(const Lattice& lattice, const NodeBox& box, const LatticeParticles& p,
                        std::span<float> phi, FieldWorkspace& workspace) const;
  SolenthalerSettings settings_;
};

/// x̄ and J = ∂x̄/∂x (row-major, J[3a + b] = ∂x̄_a/∂x_b) at a point, in double precision, from
/// every particle of the list (the reference for tests; S = 0 leaves x̄ = x and J = 0).
struct SspPointValue {
  std::array<double, 3> xbar{0, 0, 0};
  std::array<double, 9> J{};
  double S = 0.0;  ///< Σ k_j
};
SspPointValue ssp07_reference(const std::array<double, 3>& x,
                              const std::vector<std::array<double, 3>>& particles, double R);

/// Largest eigenvalue of (J + Jᵀ)/2 (row-major J), the EVmax used by the field.
double ssp07_ev_max(const std::array<double, 9>& J);
/// The correction factor f(EVmax) ∈ [0, 1].
double ssp07_factor(double ev_max, double t_low, double t_high);

}  // namespace surfstream
