// solenthaler.h — ZB05 with the Jacobian correction of Solenthaler, Schläfli & Pajarola 2007
// ("A unified particle model for fluid–solid interactions", methods.md §2):
//   φ(x) = |x − x̄(x)| − r·f(EVmax(J)),   J = ∂x̄/∂x,
// with ZB05's kernel k(s) = max(0, 1 − s²)³, s = |x − x_j|/R, x̄ the normalised kernel mean.
// J = (1/S) Σ_j (x_j − x̄) ∇k_jᵀ, ∇k_j = −6(1 − s_j²)² (x − x_j)/R², S = Σ_j k_j.
// f = 1 if EVmax < t_low, else f = γ³ − 3γ² + 3γ with γ = (t_high − EVmax)/(t_high − t_low),
// clamped to [0, 1]. Where x̄ moves fast with x (concave gaps, the ZB05 "webbing"), EVmax is
// large, f → 0 and the spurious surface is removed; interior J ≈ I (f ≈ 0.99).
//
// EVmax (documented choice): the largest eigenvalue of the symmetric part (J + Jᵀ)/2, by the
// analytic (trigonometric) formula for symmetric 3×3 matrices — in the field, in float SIMD with
// cos(acos(ρ)/3) as a polynomial (error 1e-7); in ssp07_ev_max, in double. It is real and never
// below the largest real part of J's eigenvalues (the numerical range of J contains them), so
// f is never larger than with the "largest real part" choice. For the symmetric-dominated J of
// particle fields the two agree closely (the lattice interior and gap values of methods.md §2).
//
// Sign convention and iso: a distance-like field, φ < 0 inside, iso 0 (fixed). Nodes that no
// particle reaches hold far_value (default R). Halo: particle_reach = R (no per-particle
// quantities). Cost: ZB05's per-(particle, node) work with 13 instead of 4 sums per node (S,
// Σk·d, Σ∇k, Σ∇k⊗d), then one 3×3 eigenvalue per node. Evaluated row by row (default): the
// particles touching a node row are listed in the global order from a (cell z, cell y)
// pencil table, and each block of 8 nodes keeps its 13 sums in registers while they are
// added (the particle-major scatter stores 13 sums per particle and node: store-bound), then
// the row is finished at once, so no 13-sum box is held (workspace_bytes still reports that
// box: the bound of the scatter fallback). Same tests and float operations per (particle,
// node) as the scatter in the same order, so the values are bit-identical to it.
#pragma once
#include <array>
#include <vector>

#include "engine/fields/field.h"
#include "engine/fields/field_factory.h"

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

/// The --method ssp07 entry of the field registry (field_factory.cpp).
std::unique_ptr<FieldMethod> make_ssp07_field(const FieldOptions& o, const FieldScale& s);

}  // namespace surfstream
