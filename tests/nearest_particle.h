// An independent nearest-particle distance for tests that check meshes against the particles
// (constrained smoothing's envelope band): a hash grid searched ring by ring, exact distances
// in double. Deliberately not the engine's code.
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <unordered_map>
#include <vector>

namespace surfstream::testing {

/// Distances to the nearest of a fixed set of points (world units); cell: the grid spacing.
class NearestParticle {
 public:
  explicit NearestParticle(const std::vector<std::array<double, 3>>& p, double cell)
      : p_(p), cell_(cell) {
    for (size_t i = 0; i < p.size(); ++i) grid_[key(cell_of(p[i]))].push_back(i);
  }
  double distance(const std::array<double, 3>& x) const {
    const auto c = cell_of(x);
    double best = INFINITY;
    for (int64_t ring = 0; ring < 64; ++ring) {
      for (int64_t k = -ring; k <= ring; ++k)
        for (int64_t j = -ring; j <= ring; ++j)
          for (int64_t i = -ring; i <= ring; ++i) {
            if (std::max({std::abs(i), std::abs(j), std::abs(k)}) != ring) continue;
            auto it = grid_.find(key({c[0] + i, c[1] + j, c[2] + k}));
            if (it == grid_.end()) continue;
            for (size_t q : it->second)
              best = std::min(best, std::hypot(x[0] - p_[q][0], x[1] - p_[q][1], x[2] - p_[q][2]));
          }
      // Everything beyond this ring is at least ring·cell away.
      if (best <= double(ring) * cell_) break;
    }
    return best;
  }

 private:
  std::array<int64_t, 3> cell_of(const std::array<double, 3>& x) const {
    return {int64_t(std::floor(x[0] / cell_)), int64_t(std::floor(x[1] / cell_)),
            int64_t(std::floor(x[2] / cell_))};
  }
  static uint64_t key(const std::array<int64_t, 3>& c) {
    return (uint64_t(c[0] & 0x1FFFFF) << 42) | (uint64_t(c[1] & 0x1FFFFF) << 21) |
           uint64_t(c[2] & 0x1FFFFF);
  }
  const std::vector<std::array<double, 3>>& p_;
  double cell_;
  std::unordered_map<uint64_t, std::vector<size_t>> grid_;
};

}  // namespace surfstream::testing
