// Tests for engine/scenes.h: scene_shape() is the shape the generator samples (bench/quality's
// reference surface depends on it).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>

#include "engine/particles.h"
#include "engine/scenes.h"

using namespace surfstream;

namespace {

// Largest membership value over the scene's particles: |x − c| / a for a ball, the torus
// tube distance / b for a torus; also the particle count.
double max_extent(const SceneSpec& spec, const SceneShape& s, uint64_t* count) {
  SceneGenerator gen(spec);
  ParticleBlock block;
  double far = 0;
  *count = 0;
  while (gen.next(block, 4096) > 0) {
    for (size_t i = 0; i < block.size(); ++i) {
      const double dx = block.x[i] - s.cx, dy = block.y[i] - s.cy, dz = block.z[i] - s.cz;
      if (s.kind == "ball") {
        far = std::max(far, std::sqrt(dx * dx + dy * dy + dz * dz) / s.a);
      } else {
        const double q = std::sqrt(dx * dx + dz * dz) - s.a;
        far = std::max(far, std::sqrt(q * q + dy * dy) / s.b);
      }
    }
    *count += block.size();
  }
  return far;
}

}  // namespace

TEST_CASE("scenes: scene_shape is the ball/torus the generator fills", "[scenes]") {
  for (const char* text : {"scene:ball:30000", "scene:torus:30000"}) {
    SceneSpec spec = parse_scene(text);
    spec.radius = 0.01;
    const SceneShape s = scene_shape(spec);
    CHECK(s.kind == spec.name);
    uint64_t n = 0;
    const double far = max_extent(spec, s, &n);
    // Every lattice point is inside the shape, and the outermost ones reach to within one
    // lattice spacing (2r) of its boundary.
    CHECK(far <= 1.0);
    const double size = s.kind == "ball" ? s.a : s.b;
    CHECK(far * size >= size - 2 * spec.radius);
    // The lattice fills the shape: N·(2r)³ is its volume to within a few per cent.
    const double h = 2 * spec.radius;
    const double v = s.kind == "ball" ? 4.0 / 3.0 * M_PI * s.a * s.a * s.a
                                      : 2.0 * M_PI * M_PI * s.a * s.b * s.b;
    CHECK(double(n) * h * h * h == Approx(v).epsilon(0.03));
  }
  SceneSpec block = parse_scene("scene:dambreak:1000");
  CHECK(scene_shape(block).kind == "none");
}
