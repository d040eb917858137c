// The flat-slab check shared by the constrained-smoothing and quality-recipe tests: mean and
// std (units of r) of a mesh's top-face heights against top + r (half a spacing), over the
// vertices 8 r from every side of the 24 × 24-particle slab (x, y in [8 r, 38 r], z ≥ top).
#pragma once
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <utility>

namespace surfstream::testing {

template <class Positions>
std::pair<double, double> slab_top_stats(const Positions& positions, double top, double r) {
  double sum = 0, sum2 = 0;
  size_t n = 0;
  for (size_t v = 0; v < positions.size() / 3; ++v) {
    const double x = positions[3 * v], y = positions[3 * v + 1], z = positions[3 * v + 2];
    if (x < 8 * r || x > 38 * r || y < 8 * r || y > 38 * r || z < top) continue;
    const double h = (z - (top + r)) / r;
    sum += h, sum2 += h * h, ++n;
  }
  REQUIRE(n > 100);
  const double mean = sum / double(n);
  return {mean, std::sqrt(std::max(0.0, sum2 / double(n) - mean * mean))};
}

}  // namespace surfstream::testing
