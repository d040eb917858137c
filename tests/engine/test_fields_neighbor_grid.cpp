// NeighborGrid (engine/neighbor_grid.h): queries equal brute force, in ascending order, for dense
// and sparse sets; weighted_neighbor_count matches its formula.
#include <catch2/catch.hpp>

#include <algorithm>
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
    // Finer cells (subdivision 2, 3) return the same lists: the same set, ascending.
    NeighborGrid g2, g3;
    g2.build(p, R, 2);
    g3.build(p, R, 3);
    std::vector<uint32_t> got, want, got2;
    double wsum_err = 0;
    for (size_t i = 0; i < p.size(); i += 7) {
      for (double rad : {R, 0.3}) {
        g2.neighbors(i, rad, got2);
        g3.neighbors(i, rad, got);
        REQUIRE(got == got2);
        g.neighbors(i, rad, got);
        REQUIRE(got == got2);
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
    // Long lists (hundreds of neighbours: the std::sort branch) at every subdivision.
    size_t long_lists = 0;
    for (int s = 1; s <= 2; ++s) {
      NeighborGrid big;
      big.build(p, 2.0, s);
      for (size_t i = 0; i < p.size(); i += 97) {
        big.neighbors(i, 2.0, got);
        want.clear();
        for (size_t j = 0; j < p.size(); ++j) {
          const double dx = double(p.x[j]) - p.x[i], dy = double(p.y[j]) - p.y[i],
                       dz = double(p.z[j]) - p.z[i];
          if (dx * dx + dy * dy + dz * dz < 4.0) want.push_back(uint32_t(j));
        }
        REQUIRE(got == want);
        long_lists += want.size() > 96;
      }
    }
    if (!sparse) CHECK(long_lists > 0);
  }
  NeighborGrid empty;
  LatticeParticles none;
  empty.build(none, 1.0);
  std::vector<uint32_t> out{1, 2};
  empty.query(0, 0, 0, 1.0, out);
  CHECK(out.empty());
  NeighborGrid bad;
  CHECK_THROWS(bad.build(none, 1.0, 0));
}

TEST_CASE("neighbor grid: fine cells (cells_per_radius > 1) return the same sorted lists",
          "[fields][neighbors]") {
  // Row-clipped queries over cells radius/m wide, sorted by std::sort or the bitmap: the same
  // neighbours in ascending order as brute force, for points of the set and points anywhere
  // (beyond the grid too), dense and sparse (widened cells), in shuffled index order. The
  // unsorted gather holds the same set, count_within counts it, and visit_cells reaches the
  // cells of every point within a radius beyond the build radius (apkg07's uses).
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<float> u(-3.0f, 3.0f);
  for (int sparse = 0; sparse < 2; ++sparse) {
    LatticeParticles p;
    for (int i = 0; i < 3000; ++i) {
      const float s = sparse ? 30.0f : 1.0f;
      p.x.push_back(s * u(rng));
      p.y.push_back(u(rng));
      p.z.push_back(s * u(rng));
    }
    for (int i = 0; i < 40; ++i) {  // exact-radius pairs along each axis
      p.x.push_back(p.x[size_t(i)] + (i % 3 == 0 ? 0.75f : 0.0f));
      p.y.push_back(p.y[size_t(i)] + (i % 3 == 1 ? 0.75f : 0.0f));
      p.z.push_back(p.z[size_t(i)] + (i % 3 == 2 ? 0.75f : 0.0f));
    }
    const double R = 0.75;
    for (int m : {1, 2, 3, 4}) {
      INFO("sparse " << sparse << " cells per radius " << m);
      NeighborGrid g;
      g.build(p, R, m);
      std::vector<uint32_t> a, b, want, gathered, cell_of(p.size());
      for (size_t c = 0; c < g.cells(); ++c)
        for (uint32_t t = g.cell_begin(c); t < g.cell_begin(c + 1); ++t)
          cell_of[g.order()[t]] = uint32_t(c);
      std::vector<uint8_t> seen(g.cells());
      std::vector<uint64_t> bits;
      for (size_t i = 0; i < p.size() + 200; i += 5) {
        double q[3];
        if (i < p.size()) {
          q[0] = p.x[i], q[1] = p.y[i], q[2] = p.z[i];
        } else {
          for (double& c : q) c = 1.5 * u(rng);
        }
        for (double rad : {R, 0.4}) {
          g.query(q[0], q[1], q[2], rad, a);
          g.query(q[0], q[1], q[2], rad, b, bits);
          want.clear();
          for (size_t j = 0; j < p.size(); ++j) {
            const double dx = double(p.x[j]) - q[0], dy = double(p.y[j]) - q[1],
                         dz = double(p.z[j]) - q[2];
            if (dx * dx + dy * dy + dz * dz < rad * rad) want.push_back(uint32_t(j));
          }
          REQUIRE(a == want);
          REQUIRE(b == want);
          const size_t k = g.gather(q[0], q[1], q[2], rad, gathered);
          NeighborGrid::sort_ascending(gathered.data(), k);
          REQUIRE(std::vector<uint32_t>(gathered.begin(), gathered.begin() + ptrdiff_t(k)) == want);
          REQUIRE(g.count_within(q[0], q[1], q[2], rad, 3) == std::min<size_t>(3, want.size()));
        }
        const double big = 1.6 * R;
        std::fill(seen.begin(), seen.end(), 0);
        g.visit_cells(q[0], q[1], q[2], big, [&](size_t c0, size_t c1) {
          for (size_t c = c0; c < c1; ++c) seen[c] = 1;
          return true;
        });
        for (size_t j = 0; j < p.size(); ++j) {
          const double dx = double(p.x[j]) - q[0], dy = double(p.y[j]) - q[1],
                       dz = double(p.z[j]) - q[2];
          if (dx * dx + dy * dy + dz * dz < big * big) REQUIRE(seen[cell_of[j]]);
        }
      }
      for (uint64_t w : bits) REQUIRE(w == 0);  // the bitmap is left clear
    }
  }
}
