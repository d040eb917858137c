// anisotropic.h — Yu & Turk 2013 anisotropic kernels ("Reconstructing surfaces of particle-based
// fluids using anisotropic kernels", methods.md §9) as an SPH colour field:
//   c(x) = Σ_j (m_j/ρ_j) W(x − x̄_j, G_j),  W(d, G) = σ det(G) P(|G d|),
// P the cubic spline with support |G d| ≤ 2 (the classic M4 with smoothing length h), so an
// isotropic G = I/h is exactly the sph method's kernel with support h_c = 2h.
// Per particle i (neighbours within r_i = 4h, visited in the global order):
//   w_ij = 1 − (|x_ij|/r_i)³, x_iʷ = Σ w_ij x_j / Σ w_ij, C_i = Σ w_ij (x_j − x_iʷ)(x_j − x_iʷ)ᵀ/Σ w_ij
//   = R diag(σ1 ≥ σ2 ≥ σ3) Rᵀ (Jacobi, double);
//   N_i > N_ε: Σ̃ = k_s diag(σ1, max(σ2, σ1/k_r), max(σ3, σ1/k_r)), else Σ̃ = k_n I;
//   G_i = (1/h) R Σ̃⁻¹ Rᵀ; centre x̄_i = (1 − λ) x_i + λ x_iʷ; ρ_i isotropic (the sph density
//   with h_c = 2h) at the original positions; smoothed centres are never written back.
// Parameters (defaults): h = K·r/2 (K = --kernel-radius, 4), r_i = 4h, k_r = 4, k_n = 0.5,
// λ = 0.9, scale-free k_s = κ/r_i² with κ = 1/0.15 (a full, uniform neighbourhood has
// σ = 0.15 r_i², so interior Σ̃ ≈ I, G ≈ I/h), scale-free N_ε = ⌊(3/32)·N_full⌋ (neighbours
// excluding the particle itself; N_full = (4π/3)(r_i/2r)³ at the 2r rest spacing: 25 at K = 4).
//
// Issue #4 (why r_i = 4h): methods.md's kernel has support h_m (|G d| ≤ 1) and r_i = 2h_m, so
// the PCA sees twice the kernel's reach; ours has support 2h, so r_i = 2·2h. The earlier
// r_i = 2h = 2 spacings held only 26 (lattice) to ~34 neighbours: N_ε = 25 then made every
// surface particle and, with jitter, random interior ones "sparse" (k_n kernels, half the
// support, 8× the peak), and the ~30-sample covariances were noisy enough that kernels shrank
// away from jitter gaps (interior voids). scene:ball:20000:jitter=0.3: 113 components, −7.3 %,
// 38° RMS normals before; 1 component, 6.2° after (λ pulled the surface in by ≈ 2 r: see the
// boundary compensation below).
//
// Convention differences from methods.md §9 (whose kernel has support |G d| ≤ 1): with our P
// the isolated-particle support is 2h·k_n = h (methods.md: h/2) and the major-axis support is
// 2h·Σ̃1 (methods.md: h·k_s·σ1); r_i is rescaled with it (4h here, 2h_m there).
//
// Halo (derived, never guessed): σ1 < r_i² (a weighted variance of points within r_i of x_i),
// so Σ̃ ≤ Σ̃max = max(k_n, min(κ, s_max)) on every axis, s_max = --aniso-max-stretch (an explicit
// clamp Σ̃_k ← min(Σ̃_k, s_max) applied after Yu & Turk's; default: κ, i.e. no clamp). A particle
// touches nodes within 2h·Σ̃max of x̄_i, and |x̄_i − x_i| < λ r_i, so
//   particle_reach = kernel reach = 2h·Σ̃max + λ·r_i
// (13.3 h + 3.6 h ≈ 34 r with the defaults; --aniso-max-stretch 1.5 bounds it at 6.6 h). The
// kernel data need the neighbours within r_i: they are computed once per particle by the
// per-particle pass (AnisotropicKernels, reach r_i; particle_quantities.h) and arrive with the
// gathered particles as 16 floats (centre, Q, weight, box half-extents: 64 B a particle), so
// the halo no longer adds r_i (it was kernel reach + a tile + r_i ≈ 46 r).
//
// Per-frame halo (issue #4): the bound above is what any input could need; the particles of a
// frame reach far less (1M ball: ≈ 8 r). Each kernel record carries its ellipsoid's box
// half-extents e (node units), so after the pass the frame's actual reach is derived from the
// per-particle quantities, never guessed: node_reach_i = max_a (|x̄_i,a − x_i,a| + e_i,a·Δx),
// widened by 1e-4 against the float rounding of Q, and the frame reach is its maximum over
// every particle (ParticlePassStats::node_reach: a maximum, so independent of bins, brick size,
// threads and in-core / out-of-core, since the records are). run_bricks (pipeline.h) gathers
// each brick with min(bound, max(frame reach, the hooks' query radii)); every particle dropped
// by the narrower gather adds exactly +0 to every node of the brick, so the chunks are
// bit-identical to the bound's (tested at several brick sizes against a monolithic run).
//
// Cost: the pass, O(neighbours within r_i) per particle once (three times with the
// compensation: 1.5× the dam break frame's time); per brick, per gathered particle, the nodes
// of its ellipsoid.
//
// Boundary compensation (issue #17; on by default, --aniso-no-compensation is Yu & Turk's
// plain smoothing): x̄ pulls a surface particle in by λ|μ| ≈ λ·0.26 r_i (≈ 2 r), the centroid
// of its half neighbourhood, which shrank every surface by ≈ 2 r. That shift cannot be undone
// per particle (|μ| also carries the depth variation whose compression is the smoothing), so a
// second pass moves each centre out along the neighbour mean of the shifts,
//   x̃_i = x̄_i − λ c ⟨μ⟩/|⟨μ⟩|,  c = min(f₀, g |⟨μ⟩|),  ⟨μ⟩ = Σ w_ij μ_j / Σ w_ij,
// f₀ = |μ| of a flat lattice's top layer (rest spacing 2r, this r_i) and g = f₀ / ⟨μ⟩ there:
// that top layer keeps its height, and ⟨μ⟩ (a mean over ~250 particles) barely follows one
// particle's jitter, so the layers below keep their relative compression. A third pass divides
// the weight by ρ̂ at the new centres (× ρ̂(x)/ρ̂(x̃)) against the voids the slower shift of
// deeper layers leaves. |x̃ − x| is clamped to λ r_i (the halo bound). The colour iso is then
// 1/2, the boundary level of a normalised colour (0.6 without the compensation).
// Sign convention and iso: as sph (sph_color.h): φ = iso_c − c, iso() = 0, --iso sets iso_c
// (default 0.5; 0.6 with --aniso-no-compensation), outside_value() = iso_c.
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
inline constexpr uint32_t kKernelChannels = 16;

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
