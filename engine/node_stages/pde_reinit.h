// pde_reinit.h — Foster & Fedkiw 2001 smoothing / reinitialisation of a brick's node grid:
// φ_τ + S(φ₀)(|∇φ| − 1) = 0, solved in ψ = φ − iso (so the zero set is the iso surface) with
// Godunov upwinding, explicit Euler, Δτ = 0.5 Δx, Jacobi updates (two buffers), `iterations`
// steps. Each step reads the 6 face neighbours, so halo() = iterations (methods.md §4, §7).
//
// Sign function (computed once from ψ₀; the PDE is written with S(φ₀)):
//   classic  S = ψ₀ / √(ψ₀² + Δx²)
//   peng     S = ψ₀ / √(ψ₀² + |∇ψ₀|² Δx²), |∇ψ₀| by central differences (better when |∇ψ₀| ≠ 1,
//            as for particle fields; Peng, Merriman, Osher, Zhao, Kang 1999).
// Russo–Smereka 2000 subcell fix (on by default): a node with a face neighbour of the other
// sign in ψ₀ ("inside" = ψ₀ < 0, as in marching cubes) is updated with
//   ψ ← ψ − (Δτ/Δx) (sgn(ψ₀)|ψ| − D),  D = Δx ψ₀ / Δψ₀,
//   Δψ₀ = max(½|central difference vector of ψ₀|, one-sided |differences| over axes, ε),
// i.e. it relaxes to the distance D estimated from ψ₀ alone, so the interface does not move
// (plain Godunov moves it by up to 1.7Δx on |x|²−R₀²). Far nodes use the Godunov update.
//
// Colour-field methods produce φ = iso − c, which is not a distance: this stage turns it into
// a signed distance near the surface (|∇φ| → 1 within ~iterations·Δτ of it) while the subcell
// fix keeps the zero set — use ≈ band/(0.5Δx) iterations for a full reinitialisation, 2–5 to
// smooth particle bumps.
//
// Measured (test_smoothing.cpp, Δτ = 0.5Δx): plane 2(x − ½) → x − ½ to 2e-4Δx in a 3Δx band
// after 20 iterations, 5e-7Δx after 30, zero crossing fixed to 1e-7Δx from step one; sphere
// |x|² − R₀², R₀ = 20Δx: ‖|∇φ| − 1‖∞ < 0.05 in |φ| < 3Δx after 16 iterations (floor 0.034:
// first-order Godunov has an O(Δx/R₀) error on curved fronts, 0.066 at R₀ = 10Δx), zero set
// within 0.006Δx (0.013Δx at R₀ = 10Δx) vs 0.16–0.6Δx without the subcell fix.
//
// Nodes outside the box read as ψ = outside − iso in every step (both ψ₀ and ψ).
// Determinism: fixed per-node operation order, Jacobi sweeps, no reductions across nodes.
// Cost: O(iterations · box nodes); three box-sized float buffers.
#pragma once
#include "engine/node_stages/node_stage.h"

namespace surfstream {

struct PdeReinitSettings {
  enum class Sign { classic, peng };
  int iterations = 3;  ///< N ≥ 0 (halo N)
  Sign sign = Sign::peng;
  bool subcell_fix = true;  ///< Russo–Smereka near the interface
};

class PdeReinit final : public NodeStage {
 public:
  explicit PdeReinit(const PdeReinitSettings& s);
  std::string name() const override { return "pde-reinit"; }
  int halo() const override { return settings_.iterations; }
  void apply(const Lattice& lattice, const NodeBox& box, std::span<float> phi, float iso,
             float outside) const override;

 private:
  PdeReinitSettings settings_;
};

}  // namespace surfstream
