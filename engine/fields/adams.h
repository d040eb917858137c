// adams.h — per-particle distance field of Adams, Pauly, Keiser & Guibas 2007 ("Adaptively
// sampled particle fluids", methods.md §3):
//   φ(x) = |x − x̄(x)| − d̄(x),   x̄ = Σ w_j x_j,  d̄ = Σ w_j d_j,  w_j = k_j / Σ k,
// ZB05's kernel k(s) = max(0, 1 − s²)³, s = |x − x_j|/R, R = K·r (default 4 r, as ZB05: the
// proposal's r_mc = r_p leaves holes when r_p is half the spacing). d_i ≥ 0 is the distance
// from particle i's centre to the surface, positive inside. Planes are reproduced exactly.
//
// Per-particle distances (apkg07_distances), in double, neighbours visited in the global
// particle order (NeighborGrid returns ascending indices), so every brick computes the same
// values for the particles it needs:
//  1. Initialisation d_i⁰ = r (clamped to [0, d_cap]; apkg07_distances also takes given
//     values, for tests: NaN = r). With d ≡ r the field is exactly ZB05's
//     φ_ZB, so the first sweep gives each surface particle its distance to the ZB05 surface
//     along ∇φ_ZB: the "initialisation from the Zhu–Bridson φ". (The literal d_i⁰ = −φ_ZB(x_i)
//     = r − |x_i − x̄(x_i)| was tried: φ_ZB is not a distance, so it under-estimates, and the
//     plane of the tests settles 0.74 r low at R = 2Δp instead of 0.13 r.)
//  2. `sweeps` rounds of redistancing, each from the previous round's d:
//     - at x_i: φ_i and the full analytic gradient ∇φ = (I − J)ᵀu − ∇d̄ (u = (x − x̄)/|x − x̄|,
//       J = ∂x̄/∂x as in solenthaler.h, ∇d̄ = (1/S) Σ (d_j − d̄)∇k_j);
//     - search along σn, n = ∇φ/|∇φ|, σ = +1 when φ_i < 0 (towards the outside) else −1:
//       f(s) = φ(x_i + σ s n) at s = 0, ℓ/2, ℓ; the first half with a sign change gets one
//       bisection step, then linear interpolation gives the crossing s*.
//     SURFACE PARTICLES (documented definition, methods.md §3 "small d_i"): those whose search
//     finds a crossing within ℓ — they take d_i = s* if inside (σ = +1), else 0 (the clamp
//     d ≥ 0) — and those outside by more than ℓ (φ_i > 0, no crossing: d_i = 0). They are the
//     fixed sources of the interior propagation.
//     ℓ = 2 r (the particle diameter; the "r_p"): a particle of the outer layer of a
//     lattice of spacing 2r sits exactly r below its surface, so ℓ = r would put that root on
//     the end of the bracket and rounding would decide whether the layer counts as surface.
//     MEDIAL particles (x̄ = x_i, or |∇φ| < 1e-4: lattice-exact interior sites, a sheet's
//     mid-plane, an isolated particle) are propagated like interior ones; left unreached, an
//     isolated particle (no neighbour within R) keeps its old d, any other takes d_cap.
//     INTERIOR particles (φ_i < 0, no crossing within ℓ): d_i = min_j (d_j + |x_i − x_j|)
//     over neighbours within R, propagated inward from the sources by Dijkstra (an
//     order-independent minimum: float addition is monotone), capped at d_cap; unreached
//     particles get d_cap. Every d is clamped to [0, d_cap].
//  3. Node values: ZB05's scatter with one more sum, E = Σ k_j d_j; φ = (|D| − E)/S, nodes no
//     particle reaches get far_value (R).
//
// Reach (derived): a sweep's value at i depends on old d within ℓ + R (φ on the search
// segment) of the sources within d_cap of i, so one sweep reaches L = R + ℓ + d_cap; the
// initialisation is per particle; the node kernel reaches R. particle_reach = R + sweeps·L
// (the sweeps·(K r + r + d_cap) + K r, with ℓ = 2r for r).
// The pipeline computes the d_i once per particle in the per-particle pass (AdamsDistances),
// so a brick's halo is the node kernel's R alone and its d_i arrive with its particles:
// bricked == monolithic and out-of-core == in-core follow from the pass
// (particle_quantities.h). Each sweep takes two passes over the bins: its KINDS for the bin's
// own particles (gather R + ℓ: φ on the search segment from the previous values; a source's
// crossing distance, +∞ interior/medial, −old tentative) and its PROPAGATION (gather d_cap: the
// Dijkstra over the kinds within d_cap of the bin's particles), so each kind is computed once
// per particle instead of in every bin within d_cap of it; without a sweep a first
// pass initialises. apkg07_distances runs whole sweeps on a zone (evaluate_with_init, tests):
// sweep s recomputes only the particles within R + (sweeps − s)·L + d_cap of the zone box;
// the values of particles within R + (sweeps − s)·L are then those of one global pass, bit for
// bit (tests/engine/test_fields_apkg07.cpp checks it, and the pass, against a global pass).
// Neighbours come from a fine NeighborGrid (cells of R/2; the same sets and order: each
// particle's set within R + ℓ, picked from one sorted gather shared by a block of neighbouring
// particles, which each of its φ evaluations filters to R), and a
// particle whose neighbours within R + ℓ all hold d_cap (≥ R) is interior without any φ
// evaluation (proved in adams.cpp; apkg07_distances_reference is the plain form, for tests).
//
// Temporal carry (issue #18): the sweeps are not a contraction towards one surface (d + c is
// nearly a fixed point, planes exactly, and each sweep shrinks convex parts like a curvature
// flow), so the previous frame's d_i as the next frame's d_i⁰ drifted: 16 sweeps over 8 dam
// break frames lost 13 % of the area and 57 % of the components. The carry is therefore a
// relaxation towards this frame's cold start instead: d_i = d_cold + α (d_prev − d_cold)
// (AdamsSettings::carry_weight, default 0.5), whose only fixed point is d_cold (a static scene
// gives the cold-start surface bit for bit from the second frame on) and which low-passes the
// per-particle jitter of d_cold in time (lag α/(1 − α) frames).
// Sign convention and iso: a distance-like field, φ < 0 inside, iso 0 (fixed; --iso other than 0
// is refused). Temporal carry: see DistanceCarry. Cost: per sweep O(N · 3–4 · neighbours)
// (three or four φ evaluations per particle, none for capped deep-interior ones) plus a
// Dijkstra over the surface layer; per bin and pass a gather of R + ℓ or d_cap around it;
// per brick ZB05's node scatter with 5 instead of 4 sums.
#pragma once
#include <functional>
#include <memory>
#include <mutex>
#include <span>
#include <vector>

#include "engine/fields/field.h"
#include "engine/neighbor_grid.h"

namespace surfstream {

struct AdamsSettings {
  double particle_radius = 0.0;  ///< r, world units, > 0
  double support_radius = 0.0;   ///< R, world units; default 4 r (--kernel-radius)
  int sweeps = 2;                ///< --apkg-sweeps: redistancing rounds (0 … 16)
  double d_cap = 0.0;            ///< --apkg-d-cap (world units here; the CLI takes multiples of
                                 ///< r, default K): upper bound of d_i; 0 means R
  double far_value = 0.0;        ///< value of unreached nodes, world units; 0 means R
  /// ℓ, the projection search length (world units); 0 means 2 r.
  double search_length = 0.0;
  /// α, the weight of the carried d_i (temporal carry, DistanceCarry) in [0, 1): the frame's
  /// d_i = d_cold + α (d_prev − d_cold), d_cold this frame's cold start (d ≡ r, then the sweeps).
  double carry_weight = 0.5;
};

/// d_i of the previous frame by particle id: ids ascending and unique (the smallest d on a
/// duplicated id). The field relaxes the next frame's cold-start values towards it
/// (d_cold + α (d_prev − d_cold) where the id exists, else d_cold).
struct DistanceCarry {
  std::vector<int64_t> id;
  std::vector<double> d;
  size_t bytes() const { return id.capacity() * 8 + d.capacity() * 8; }
  /// The carried d of `id`, or NaN.
  double find(int64_t id) const;
};

/// One sweep's zone: particles within `margin` of the box on every axis (lattice-relative
/// world coordinates), or every particle when `all`.
struct DistanceZone {
  bool all = true;
  double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};  ///< the node box (world, lattice-relative)
};

/// Per-particle distances of methods.md §3 for the particles of `p` (global order) from a
/// neighbour grid over them built with radius ≥ R. `init` is empty (ZB05 initialisation) or
/// p.size() values (NaN where no initial value: ZB05 there). With zone.all = false only the
/// values of particles within R of the zone box are guaranteed global (see the header comment).
/// (It builds its own neighbour structure; see adams.cpp for the exact shortcut it takes.)
/// `counts` (optional) receives how many kinds the sweeps computed and how many of them took
/// the deep-interior shortcut.
struct DistanceCounts {
  size_t kinds = 0, deep_interior = 0;
};
void apkg07_distances(const AdamsSettings& s, const LatticeParticles& p,
                      std::span<const double> init, const DistanceZone& zone,
                      std::vector<double>& d, DistanceCounts* counts = nullptr);
/// The same values by the straightforward computation (a NeighborGrid over p built with radius
/// ≥ R, four grid queries per particle, no deep-interior shortcut): the tests' reference,
/// bit-identical to apkg07_distances.
void apkg07_distances_reference(const AdamsSettings& s, const LatticeParticles& p,
                                const NeighborGrid& grid, std::span<const double> init,
                                const DistanceZone& zone, std::vector<double>& d);

class AdamsField;

/// The d_i as a per-particle quantity (particle_quantities.h): without sweeps one pass
/// initialises (d ≡ r); otherwise each sweep takes two passes (below), the first from d ≡ r (reach L = R + ℓ + d_cap: a sweep's value at i reads the kinds of the particles within
/// d_cap of i, each from φ within ℓ + R of it). The double d_i travels bit for bit as two float
/// channels. The last pass relaxes d_i towards the carried value (a carry set) and records
/// (id, d_i) for the next frame when recording is on.
class AdamsDistances final : public ParticleQuantity {
 public:
  explicit AdamsDistances(const AdamsField& field) : field_(field) {}
  std::string signature() const override;
  uint32_t channels() const override { return 2; }
  double reach() const override;
  int passes() const override;
  double pass_reach(int pass) const override;
  void compute(int pass, const Lattice& lattice, const LatticeParticles& p,
               std::span<const uint32_t> targets, std::span<float> out) const override;
  /// d_i of particle i of `p` (which carries this quantity).
  static double distance(const LatticeParticles& p, size_t i);

 private:
  /// What a pass computes: with no sweep one pass initialises; else each sweep
  /// takes two passes, its kinds for the bin's own particles (reach R + ℓ, from the previous
  /// values; the first sweep from d ≡ r) and its propagation (reach d_cap).
  enum class Role { init, kinds, propagation };
  bool init_pass() const;
  Role role(int pass) const;
  const AdamsField& field_;
};

class AdamsField final : public FieldMethod {
 public:
  explicit AdamsField(const AdamsSettings& s);
  AdamsField(const AdamsField&) = delete;
  AdamsField& operator=(const AdamsField&) = delete;
  std::string name() const override { return "apkg07"; }
  float iso() const override { return 0.0f; }
  /// The node field's own reach: the d_i arrive with the particles (AdamsDistances).
  HaloSpec halo() const override { return {0, settings_.support_radius}; }
  const ParticleQuantity* particle_quantity() const override { return &distances_; }
  float outside_value() const override { return float(settings_.far_value); }
  void evaluate(const Lattice& lattice, const NodeBox& box, const LatticeParticles& particles,
                std::span<float> phi, FieldWorkspace& workspace) const override;
  size_t workspace_bytes(const NodeBox& box) const override;
  /// Per gathered particle: init, d and sweep arrays, Dijkstra state and the neighbour grid.
  size_t bytes_per_gathered_particle() const override { return 64; }

  /// The node field from given initial d_i (one per particle of `particles`, NaN = ZB05
  /// initialisation), then the sweeps (tests: exact-plane initialisation).
  void evaluate_with_init(const Lattice& lattice, const NodeBox& box,
                          const LatticeParticles& particles, std::span<const double> init,
                          std::span<float> phi, FieldWorkspace& workspace) const;

  /// Temporal carry (call between frames, not while bricks run): the particles whose id
  /// `previous` holds relax towards its values; nullptr turns it off.
  void set_carry(std::shared_ptr<const DistanceCarry> previous) {
    carry_ = std::move(previous);
    ++carry_generation_;  // new carried values: sources must run a new pass
  }
  /// While on, evaluate() records (id, d_i) of every particle inside its node box (each
  /// particle lies in its home brick's box, with its global value there).
  void set_recording(bool on);
  /// The recorded distances, sorted and unique by id (recording is turned off).
  DistanceCarry take_recorded();
  /// Bytes the recording holds so far.
  size_t recorded_bytes() const;

  /// R + sweeps·L: the reach of every particle's d_i from the particles it depends on (the
  /// halo a brick computing the d_i itself, as evaluate_with_init does, would need).
  double particle_reach() const;
  /// L = R + ℓ + d_cap: one sweep's reach.
  double sweep_reach() const;
  const AdamsSettings& settings() const { return settings_; }

 private:
  friend class AdamsDistances;
  /// The node scatter from per-particle distances d (one per particle of p).
  void scatter(const Lattice& lattice, const NodeBox& box, const LatticeParticles& p,
               const std::function<double(size_t)>& d, std::span<float> phi,
               FieldWorkspace& ws) const;
  void record(const LatticeParticles& p, std::span<const uint32_t> targets,
              std::span<const double> d) const;
  AdamsSettings settings_;
  AdamsDistances distances_{*this};
  uint64_t carry_generation_ = 0;
  std::shared_ptr<const DistanceCarry> carry_;
  bool recording_ = false;
  mutable std::mutex record_mutex_;
  mutable std::vector<std::pair<int64_t, double>> recorded_;
};

}  // namespace surfstream
