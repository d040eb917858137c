// adams.h — per-particle distance field of Adams, Pauly, Keiser & Guibas 2007 ("Adaptively
// sampled particle fluids", methods.md §3): φ(x) = |x − x̄(x)| − d̄(x), x̄ and d̄ the ZB05-kernel
// means (support R = K·r) of the positions and of per-particle distances d_i ≥ 0 to the surface.
// d_i: r, then `sweeps` rounds of redistancing (surface particles by a projection search along ∇φ within ℓ = 2r,
// interior ones by a Dijkstra propagation capped at d_cap), in double, neighbours in the global
// order, once per particle in the per-particle pass (AdamsDistances): bricked == monolithic.
// Carry (begin_frame): each frame's cold start is relaxed toward the previous frame's d_i by
// particle id, d = d_cold + α(d_prev − d_cold); its only fixed point is the cold start.
// Halo: the node kernel's R (the d_i arrive with the particles). φ < 0 inside, iso 0.
// Cost: per sweep O(N · 3–4 φ evaluations) plus a Dijkstra over the surface layer; per brick
// ZB05's scatter with one more sum. Derivations and measurements: docs/methods.md.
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
  /// Temporal carry of d_i between frames by particle id (begin_frame; --apkg-no-carry).
  bool carry = true;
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

  /// The carry policy between the frames of a run: the d_i of the previous frame computed in
  /// this run initialise the next one, while frames run in core (no spill), carry ids, and the
  /// previous table plus the recording fit the memory plan (frame_state_bytes); otherwise the
  /// carry is off for the frame (FrameState: "apkg07_carry" in the frame stats, and a note).
  /// A frame resumed mid-way, or not computed in this run, leaves nothing to carry.
  uint64_t frame_state_bytes(uint64_t particles, bool has_ids) const override;
  FrameState begin_frame(const FrameStart& start) override;
  void end_frame(bool partial) override;
  void skip_frame() override { held_.reset(); }
  /// The d_i kept for the next frame (null: none), and its replacement: distributed runs
  /// route it to the ranks holding those ids between frames (io/mpi/exchange.h).
  std::shared_ptr<const DistanceCarry> held() const { return held_; }
  void set_held(std::shared_ptr<const DistanceCarry> h) { held_ = std::move(h); }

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
  std::shared_ptr<const DistanceCarry> held_;  ///< the last frame's d_i, for the next frame
  bool carrying_ = false;                      ///< this frame's carry is on
  bool recording_ = false;
  mutable std::mutex record_mutex_;
  mutable std::vector<std::pair<int64_t, double>> recorded_;
};

}  // namespace surfstream
