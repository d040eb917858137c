// NeighborGrid (engine/neighbor_grid.h): queries equal brute force, in ascending order, for dense
// and sparse sets; weighted_neighbor_count matches its formula.
#include <catch2/catch.hpp>

#include <random>

#include "engine/neighbor_grid.h"

using namespace surfstream;

TEST_CASE("neighbor grid: queries equal brute force in ascending order", "[fields][neighbors]") {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<float> u(-3.0f, 3.0f);
  for (int sparse = 0; sparse < 2; ++sparse) {
    LatticeParticles p;
    for (int i = 0; i < 2000; ++i) {
      const float s = sparse ? 40.0f : 1.0f;
      p.x.push_back(s * u(rng));
      p.y.push_back(s * u(rng));
      p.z.push_back(u(rng));
    }
    for (int i = 0; i < 50; ++i) {  // duplicates and exact-radius pairs
      p.x.push_back(p.x[size_t(i)]);
      p.y.push_back(p.y[size_t(i)]);
      p.z.push_back(p.z[size_t(i)] + (i % 2 ? 0.5f : 0.0f));
    }
    const double R = 0.5;
    NeighborGrid g;
    g.build(p, R);
    std::vector<uint32_t> got, want;
    double wsum_err = 0;
    for (size_t i = 0; i < p.size(); i += 7) {
      for (double rad : {R, 0.3}) {
        g.neighbors(i, rad, got);
        want.clear();
        for (size_t j = 0; j < p.size(); ++j) {
          const double dx = double(p.x[j]) - p.x[i], dy = double(p.y[j]) - p.y[i],
                       dz = double(p.z[j]) - p.z[i];
          if (dx * dx + dy * dy + dz * dz < rad * rad) want.push_back(uint32_t(j));
        }
        REQUIRE(got == want);
      }
      double w = 0;
      for (uint32_t j : want)
        if (j != i) {
          const double dx = double(p.x[j]) - p.x[i], dy = double(p.y[j]) - p.y[i],
                       dz = double(p.z[j]) - p.z[i];
          w += std::max(0.0, 1.0 - (dx * dx + dy * dy + dz * dz) / 0.09);
        }
      wsum_err = std::max(wsum_err, std::abs(weighted_neighbor_count(g, i, 0.3, got) - w));
    }
    CHECK(wsum_err < 1e-12);
  }
  NeighborGrid empty;
  LatticeParticles none;
  empty.build(none, 1.0);
  std::vector<uint32_t> out{1, 2};
  empty.query(0, 0, 0, 1.0, out);
  CHECK(out.empty());
}
