// pde_reinit.h — Foster & Fedkiw 2001 smoothing / reinitialisation of a brick's node grid:
// φ_τ + S(φ₀)(|∇φ| − 1) = 0 in ψ = φ − iso, Godunov upwinding, explicit Euler, Δτ = 0.5 Δx,
// Jacobi updates, `iterations` steps (methods.md §4, §7). Sign S: classic ψ₀/√(ψ₀² + Δx²) or
// peng ψ₀/√(ψ₀² + |∇ψ₀|²Δx²) (Peng et al. 1999). Russo–Smereka 2000 subcell fix (default on)
// keeps the interface in place. Turns a colour field into a signed distance near the surface.
// Halo: one node per iteration (6 face neighbours). Nodes outside the box read as
// outside − iso. Deterministic: fixed per-node operations, no reductions across nodes.
// Cost: O(iterations · box nodes); three box-sized float buffers. Measurements: docs/methods.md.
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
