// spray_classification.h — which particles are spray: members of a connected cluster (particles
// linked when |x_i − x_j| ≤ L) with fewer than N particles (methods.md §8, the union–find recipe).
// Per bin (a BrickSource's home-brick bins): local components on a grid of cell L/2 (particles of
// one cell are always linked; cell pairs already joined are skipped); then the labels of the
// particles within L of a bin's faces are joined across neighbouring bins by union–find over
// labels only (memory: one entry per local component, the boundary particles and the members of
// local pieces smaller than N, the only candidates). The partition depends only on the particle
// positions: identical for any brick size, thread count, spill split or input order.
// Cost: O(N·k) for k particles within L of each other, one read of each bin.
#pragma once
#include <array>
#include <cstdint>
#include <functional>
#include <vector>

#include "engine/particle_bins.h"

namespace surfstream {

struct SpraySettings {
  double link_distance = 0;  ///< L, lattice units (world units); > 0
  uint32_t min_cluster = 16; ///< N: clusters with fewer particles are spray; ≥ 1
  /// Also return every particle's cluster key and size (tests; O(N) memory).
  bool keep_labels = false;
};

/// A cluster's canonical key: its smallest member by (z, y, x, id) — the same whatever the bins.
struct ClusterKey {
  float z = 0, y = 0, x = 0;
  int64_t id = 0;
  auto operator<=>(const ClusterKey&) const = default;
};

struct SprayClassification {
  /// Per bin (index into source.bin_keys()): indices, in the bin's storage order, ascending,
  /// of its spray particles (empty for most bins).
  std::vector<std::vector<uint32_t>> spray;
  uint64_t spray_particles = 0;
  uint64_t clusters = 0;          ///< connected clusters in the frame
  uint64_t spray_clusters = 0;    ///< of which have fewer than N particles
  uint64_t local_components = 0;  ///< per-bin components before the merge
  uint64_t merged = 0;            ///< unions across bin faces that joined two clusters
  uint64_t boundary_particles = 0;
  /// With keep_labels: per bin, per particle (storage order) its cluster's key and size.
  std::vector<std::vector<ClusterKey>> cluster_key;
  std::vector<std::vector<uint32_t>> cluster_size;
};

/// Classifies every particle of `source` (its bins read twice at most, in parallel).
/// `cancelled` (optional) is polled per bin.
SprayClassification classify_spray(const BrickSource& source, const SpraySettings& s,
                                   const std::function<bool()>& cancelled = {});

/// A view of `inner` without the spray particles of `c` (same bricks and bin keys; a bin's
/// remaining particles keep their storage order). Per-particle quantities attach to this view.
class SprayFilteredSource final : public BrickSource {
 public:
  SprayFilteredSource(const BrickSource& inner, const SprayClassification& c)
      : inner_(inner), c_(c) {}
  const std::vector<Index3>& bricks() const override { return inner_.bricks(); }
  const std::vector<uint64_t>& bin_keys() const override { return inner_.bin_keys(); }
  ParticleSpan bin(size_t i, BinHold& hold) const override;
  const BrickPlan& plan() const override { return inner_.plan(); }

 private:
  const BrickSource& inner_;
  const SprayClassification& c_;
};

}  // namespace surfstream
