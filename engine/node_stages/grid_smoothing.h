// grid_smoothing.h — N passes of a separable 3×3×3 filter over a brick's node grid.
// Modes: box ([1,1,1]/3 per axis), gaussian ([1,2,1]/4 per axis), min (the box filter, but a
// node keeps the smoothed value only where it is lower than its value before the pass: the
// "7-point / keep-lower" public ZB05 variant of methods.md §1, with the 27-point box kernel).
// One pass = an x sweep, then a y sweep, then a z sweep, each reading one node per side, so a
// pass reads the 27-neighbourhood and halo() = passes. Nodes outside the box read `outside`.
// Determinism: every node's value is computed by the same float operations in the same order
// from the same neighbours ((a + b) + c) · (1/3), or ((a + 2b) + c) · 0.25), so it is identical
// in every brick whose box holds the node's stencil. Cost: O(passes · box nodes), two buffers.
#pragma once
#include "engine/node_stages/node_stage.h"

namespace surfstream {

struct GridSmoothingSettings {
  enum class Mode { box, gaussian, min };
  int passes = 1;  ///< N ≥ 0
  Mode mode = Mode::box;
};

class GridSmoothing final : public NodeStage {
 public:
  explicit GridSmoothing(const GridSmoothingSettings& s);
  std::string name() const override;
  int halo() const override { return settings_.passes; }
  void apply(const Lattice& lattice, const NodeBox& box, std::span<float> phi, float iso,
             float outside) const override;

 private:
  GridSmoothingSettings settings_;
};

}  // namespace surfstream
