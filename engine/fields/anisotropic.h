// anisotropic.h — Yu & Turk 2013 anisotropic kernels ("Reconstructing surfaces of particle-based
// fluids using anisotropic kernels", methods.md §9) as an SPH colour field:
//   c(x) = Σ_j (m_j/ρ_j) W(x − x̄_j, G_j),  W(d, G) = σ det(G) P(|G d|),  P the cubic spline;
// G_j from a weighted PCA of the neighbours within r_i = 4h (h = K·r/2), stretched at most k_r,
// isotropic k_n for sparse particles, centres smoothed by λ; computed once per particle by the
// per-particle pass (AnisotropicKernels, 13 floats) and carried with the gathered particles.
// Boundary compensation (default): centres moved back out along the neighbour mean of the
// smoothing shifts so a flat lattice keeps its top layer + half a spacing; iso_c 0.5
// (--aniso-no-compensation: Yu & Turk's plain smoothing, iso_c 0.6, ≈ 2 r inside).
// Halo (derived): 2h·Σ̃max + λ·r_i, narrowed per frame to the kernels' actual reach (bit-identical).
// Sign as sph (sph_color.h): φ = iso_c − c, iso() = 0, --iso sets iso_c.
// Cost: the pass, O(neighbours within r_i) per particle once; per brick, per gathered particle,
// the nodes of its ellipsoid. Parameters, conventions, history: docs/methods.md.
#pragma once
#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "engine/fields/field.h"

namespace surfstream {

struct AnisotropicSettings {
  double particle_radius = 0.0;  ///< r, world units, > 0
  double h = 0.0;                ///< smoothing length, world units (K·r/2; default 2 r)
  double iso_color = 0.5;        ///< iso_c: inside is c > iso_c, in (0, 1] (0.6 uncompensated)
  double k_r = 4.0;              ///< --aniso-kr: max ratio σ1/σ_k (≥ 1)
  double k_n = 0.5;              ///< --aniso-kn: Σ̃ = k_n I for sparse neighbourhoods (> 0)
  /// --aniso-neighbors: N_ε, anisotropic when N > N_ε; −1 (default) = scale-free
  /// ⌊(3/32)·N_full⌋ with N_full = (4π/3)(r_i/2r)³ (neighbor_threshold(); 25 at K = 4).
  int n_eps = -1;
  double lambda = 0.9;           ///< --aniso-lambda: centre smoothing λ ∈ [0, 1]
  double kappa = 1.0 / 0.15;     ///< --aniso-ks: k_s·r_i² (dimensionless, > 0)
  double max_stretch = 0.0;      ///< --aniso-max-stretch: clamp on Σ̃_k; 0 = none (κ bound)
  /// r_i / h: the PCA / centre-smoothing radius r_i = 2·(interior kernel support) = 4h, as in
  /// methods.md (r_i = 2h there, with their kernel's support h; ours is 2h). Not a CLI option.
  double ri_over_h = 4.0;
  /// Boundary compensation of the centre smoothing (see the header comment); false
  /// (--aniso-no-compensation) is Yu & Turk's plain x̄ = x + λμ, whose surface lies ≈ 2 r inside.
  bool compensate = true;
  /// --aniso-compensation-cap: the compensation per particle is at most this multiple of the
  /// flat lattice's shift f₀ (1: a flat top stays, curved surfaces keep the centre smoothing's
  /// curvature shrink, sphere R = 25 r −0.36 r; 1.15 takes that shrink back, −0.02 r). [1, 4].
  double compensation_cap = 1.0;
};


/// Per-particle kernel data (double), as the field computes it from a neighbour list.
struct AnisoParticle {
  std::array<double, 3> centre{};   ///< x̄_i
  std::array<double, 9> G{};        ///< row-major, symmetric
  std::array<double, 3> sigma{};    ///< C's eigenvalues σ1 ≥ σ2 ≥ σ3
  std::array<double, 3> stretch{};  ///< Σ̃ diagonal (per principal axis)
  std::array<double, 9> axes{};     ///< columns: principal axes (R), matching sigma
  std::array<double, 3> mean_offset{};  ///< μ = x_iʷ − x_i
  double rho_hat = 0.0;             ///< Σ_k P(|x_ik|/2h) (self included)
  int neighbors = 0;                ///< N_i, excluding i
  bool anisotropic = false;         ///< N_i > N_ε
};

class AnisotropicField;

/// Floats per particle of the kernel data (AnisotropicKernels).
inline constexpr uint32_t kKernelChannels = 13;

/// The kernel data as a per-particle quantity (particle_quantities.h): one pass, reach r_i.
class AnisotropicKernels final : public ParticleQuantity {
 public:
  explicit AnisotropicKernels(const AnisotropicField& field) : field_(field) {}
  std::string signature() const override;
  uint32_t channels() const override { return kKernelChannels; }
  double reach() const override;
  int passes() const override;
  void compute(int pass, const Lattice& lattice, const LatticeParticles& p,
               std::span<const uint32_t> targets, std::span<float> out) const override;
  /// max_a (|x̄_a − x_a| + e_a·Δx)·(1 + 1e-4): the kernel record's ellipsoid box from the
  /// particle's position (the frame halo, see the header comment).
  double node_reach(const float* values, float x, float y, float z,
                    const Lattice& lattice) const override;

 private:
  const AnisotropicField& field_;
};

class AnisotropicField final : public FieldMethod {
 public:
  explicit AnisotropicField(const AnisotropicSettings& s);
  AnisotropicField(const AnisotropicField&) = delete;
  AnisotropicField& operator=(const AnisotropicField&) = delete;
  ~AnisotropicField() override;
  std::string name() const override { return "anisotropic"; }
  float iso() const override { return 0.0f; }
  HaloSpec halo() const override { return {0, kernel_reach()}; }
  const ParticleQuantity* particle_quantity() const override { return &kernels_; }
  float outside_value() const override { return float(settings_.iso_color); }
  void evaluate(const Lattice& lattice, const NodeBox& box, const LatticeParticles& particles,
                std::span<float> phi, FieldWorkspace& workspace) const override;
  size_t workspace_bytes(const NodeBox& box) const override;
  size_t bytes_per_gathered_particle() const override;
  const AnisotropicSettings& settings() const { return settings_; }
  /// r_i: radius of the PCA / centre-smoothing neighbourhood, world units.
  double pca_radius() const { return settings_.ri_over_h * settings_.h; }

  /// N_ε in effect: settings().n_eps, or when it is −1 the scale-free ⌊(3/32)·N_full⌋ with
  /// N_full = (4π/3)(r_i/2r)³ the neighbours a full neighbourhood holds at the 2r rest spacing
  /// (K = 4: r_i = 8r, N_full = 268 → Yu & Turk's 25).
  int neighbor_threshold() const { return n_eps_; }
  /// Largest Σ̃ eigenvalue any particle can get, and the reach of a particle's kernel from its
  /// original position (2h·Σ̃max + λ·r_i).
  double max_stretch_bound() const;
  double kernel_reach() const;
  /// The kernel data of particle i of `p` from every particle of `p` before the boundary
  /// compensation (Yu & Turk's, brute force, for tests).
  AnisoParticle particle(const std::vector<std::array<double, 3>>& p, size_t i) const;
  /// The final kernel data of every particle of `p` (compensated centres; rho_hat is the
  /// density the weight divides by, ρ̂(x)·ρ̂(x̃)/ρ̂(x)), brute force, for tests.
  std::vector<AnisoParticle> particles(const std::vector<std::array<double, 3>>& p) const;
  /// g of the boundary compensation (f₀ / m̄₀ of a flat lattice), 0 when it is off.
  double compensation_gain() const { return gain_; }
  /// x̃ from x, x̄ and the neighbour sums Σw, m = Σ w (x̄_j − x_j) (see the header comment).
  std::array<double, 3> compensated(const double x[3], const double c[3], double sw,
                                    const double m[3]) const;
  /// The cubic spline shape P(q) of ρ̂ (support q < 1).
  static double density_shape(double qc);

 private:
  AnisotropicSettings settings_;
  double gain_ = 0.0, cap_ = 0.0;
  int n_eps_ = 25;
  AnisotropicKernels kernels_;
};

}  // namespace surfstream
