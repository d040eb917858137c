// Binning: the batch home-brick keys equal the definition (home_brick, i.e. floor of the cell
// over brick_cells) bit for bit, including negative coordinates, exact cell and brick faces and
// brick origins that are not multiples of the brick size.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>
#include <vector>

#include "engine/particle_bins.h"

using namespace surfstream;

TEST_CASE("home_brick_keys equals pack_index3(home_brick) for every particle", "[bins]") {
  for (int64_t cells : {4, 8, 17, 64, 100}) {
    for (int64_t origin : {0, -3, 5}) {
      BrickPlan plan;
      plan.lattice.dx = 0.005;
      plan.brick_cells = cells;
      plan.brick_origin = {origin, -origin, 2 * origin};
      std::mt19937_64 rng(uint64_t(cells * 31 + origin));
      std::uniform_real_distribution<float> u(-40.f, 40.f);
      std::vector<float> x, y, z;
      for (int i = 0; i < 20000; ++i) {
        x.push_back(u(rng));
        y.push_back(u(rng));
        z.push_back(u(rng));
      }
      // Exactly on cell and brick faces (and the float just below them), both signs.
      for (int64_t k = -3; k <= 3; ++k)
        for (int64_t c : {int64_t(0), cells, 7 * cells, origin * cells}) {
          const float f = float(double(k * c + origin) * plan.lattice.dx);
          for (float v : {f, std::nextafter(f, -1e9f), std::nextafter(f, 1e9f)}) {
            x.push_back(v);
            y.push_back(-v);
            z.push_back(v);
          }
        }
      std::vector<uint64_t> keys(x.size());
      home_brick_keys(plan, x.data(), y.data(), z.data(), x.size(), keys.data());
      size_t bad = 0;
      for (size_t i = 0; i < x.size(); ++i)
        bad += keys[i] != pack_index3(home_brick(plan, x[i], y[i], z[i]));
      INFO("brick_cells " << cells << " origin " << origin);
      CHECK(bad == 0);
    }
  }
}
