// node_stage.h — the interface of a stage that transforms a brick's node grid before meshing.
// Grid smoothing and PDE reinitialisation implement it. Each stage reads a stencil of
// `halo()` nodes per side, so the brick planner widens the node halo by the sum over stages
// and the owned nodes end up with values independent of the brick split.
#pragma once
#include <span>
#include <string>

#include "engine/brick_plan.h"

namespace surfstream {

class NodeStage {
 public:
  virtual ~NodeStage() = default;
  virtual std::string name() const = 0;
  /// Nodes per side the stage reads around a node (its stencil radius over all passes).
  virtual int halo() const = 0;
  /// Transforms `phi` (box.count() values, x fastest) in place. Nodes outside `box` read as
  /// `outside` (the field's value beyond the reach of every particle). Values within halo()
  /// nodes of the box faces may be wrong afterwards; the planner never meshes them.
  virtual void apply(const Lattice& lattice, const NodeBox& box, std::span<float> phi, float iso,
                     float outside) const = 0;
};

}  // namespace surfstream
