// scenes.h — built-in particle scenes, generated in bounded blocks (never held whole).
// Lattice-sampled shapes with spacing 2r (r the particle radius): a ball, a torus, a slab
// pair with a gap, a single particle, a slab with isolated particles above it (spray), and a
// dam-break-like block with a falling drop and droplets (animated with :frame=N: the column
// shears, the drop falls). Used by the demo, tests and benchmarks; cost O(bounding box lattice
// points).
#pragma once
#include <cstdint>
#include <memory>
#include <string>

#include "engine/particles.h"

namespace surfstream {

struct SceneSpec {
  /// "ball", "torus", "dambreak", "single", "gap", "block", "spray".
  std::string name = "dambreak";
  /// Approximate particle count (the shape is scaled to it; "single" ignores it).
  uint64_t count = 200000;
  /// Particle radius r, world units; spacing is 2r.
  double radius = 0.01;
  /// Deterministic jitter amplitude as a fraction of r (0 = exact lattice).
  double jitter = 0.0;
  /// Gives every particle an id (its generation index) when true.
  bool ids = true;
  /// Animation frame (24 per second) of the dambreak scene, ":frame=N"; -1 = the static scene.
  /// Frame 0 has the static scene's shape; ids are the same in every frame.
  int64_t frame = -1;
};

/// The analytic shape a scene's lattice points are selected from (before jitter): a ball
/// |x − c| ≤ a, or a torus around the y axis through c, (√(dx² + dz²) − a)² + dy² ≤ b².
/// kind "none" for the other scenes. World units. Used by bench/quality as the reference.
struct SceneShape {
  std::string kind = "none";  ///< "ball", "torus" or "none"
  double cx = 0, cy = 0, cz = 0;
  double a = 0;  ///< ball radius / torus major radius
  double b = 0;  ///< torus minor radius (0 for a ball)
};
SceneShape scene_shape(const SceneSpec& spec);

/// Parses "scene:NAME[:COUNT][:jitter=J][:frame=N]" (e.g. "scene:ball:50000"). Throws Error(settings).
SceneSpec parse_scene(const std::string& text);
bool is_scene(const std::string& text);

/// Streams the scene's particles; each call fills up to max_count (clears the block first).
class SceneGenerator {
 public:
  explicit SceneGenerator(const SceneSpec& spec);
  ~SceneGenerator();
  size_t next(ParticleBlock& block, size_t max_count);
  const SceneSpec& spec() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace surfstream
