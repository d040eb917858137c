// stages.h — a job's per-brick computation, built once from its settings: the field method
// (make_field), the node stages in order (grid smoothing, then PDE smoothing), the normals, the
// per-vertex particle queries, and the brick plan whose halo is derived from all of them
// (derive_halo, brick_pipeline.h; plus one node for --field-vdb's colour-field gradient).
#pragma once
#include <memory>
#include <optional>

#include "engine/fields/field.h"
#include "engine/pipeline/brick_pipeline.h"
#include "io/job/settings.h"

namespace surfstream {

class JobStages {
 public:
  /// Throws Error(Stage::settings) for method options the method refuses (make_field) and for
  /// --normals field on a method without analytic normals.
  explicit JobStages(const JobSettings& s);
  JobStages(const JobStages&) = delete;
  JobStages& operator=(const JobStages&) = delete;

  FieldMethod& field() { return *field_; }
  const FieldMethod& field() const { return *field_; }
  const BrickStages& stages() const { return stages_; }
  const BrickPlan& plan() const { return plan_; }
  /// World radius of the weighted mesh smoothing's neighbour counts: min(R, particle reach).
  double count_radius() const;

 private:
  std::unique_ptr<FieldMethod> field_;
  std::optional<GridSmoothing> grid_smoothing_;
  std::optional<PdeReinit> pde_;
  std::optional<SolidBoundary> solid_;
  std::optional<BoundaryExtension> extension_;
  BrickStages stages_;
  BrickPlan plan_;
  double support_radius_ = 0;
};

}  // namespace surfstream
