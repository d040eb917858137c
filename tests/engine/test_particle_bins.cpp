// Binning: the batch home-brick keys equal the definition (home_brick, i.e. floor of the cell
// over brick_cells) bit for bit, including negative coordinates, exact cell and brick faces and
// brick origins that are not multiples of the brick size.
#include <catch2/catch.hpp>

#include <bit>
#include <cmath>
#include <tuple>
#include <algorithm>
#include <random>
#include <vector>

#include "engine/lattice.h"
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

TEST_CASE("global_order_permutation sorts by (cell, z, y, x, id, attribute bits)", "[bins]") {
  // Sets in a compact box of cells (the radix path), a small one (std::sort) and a sparse one
  // (cells far apart: std::sort), with shared cells, equal positions told apart by id or by
  // attributes only, negative coordinates and ±0; against a plain sort on the definition.
  Lattice lat;
  lat.dx = 0.005;
  for (int variant = 0; variant < 4; ++variant) {
    std::mt19937_64 rng(uint64_t(77 + variant));
    const float span = variant == 3 ? 5000.f : 0.4f;
    std::uniform_real_distribution<float> u(-span, span);
    LatticeParticles p;
    const int n = variant == 2 ? 100 : 30000;
    const bool ids = variant != 1, attrs = variant != 0;
    for (int i = 0; i < n; ++i) {
      float x = u(rng), y = u(rng), z = u(rng);
      if (i % 7 == 3 && i > 0) x = p.x[size_t(i - 1)], y = p.y[size_t(i - 1)], z = p.z[size_t(i - 1)];
      if (i % 11 == 5) x = (i % 2) ? 0.0f : -0.0f;
      p.x.push_back(x), p.y.push_back(y), p.z.push_back(z);
      if (ids) p.id.push_back(int64_t(rng() % 50));  // repeated ids too
      if (attrs) {
        p.vx.push_back(float(rng() % 3)), p.vy.push_back(0.f), p.vz.push_back(-1.f);
        p.density.push_back(float(rng() % 2));
      }
    }
    auto key = [&](size_t i) {
      const Index3 c{lat.cell_of(p.x[i]), lat.cell_of(p.y[i]), lat.cell_of(p.z[i])};
      return std::make_tuple(pack_index3(c), p.z[i], p.y[i], p.x[i],
                             ids ? p.id[i] : int64_t(0),
                             attrs ? std::bit_cast<uint32_t>(p.vx[i]) : 0u,
                             attrs ? std::bit_cast<uint32_t>(p.vy[i]) : 0u,
                             attrs ? std::bit_cast<uint32_t>(p.vz[i]) : 0u,
                             attrs ? std::bit_cast<uint32_t>(p.density[i]) : 0u);
    };
    std::vector<uint32_t> ref(p.size());
    for (size_t i = 0; i < ref.size(); ++i) ref[i] = uint32_t(i);
    std::stable_sort(ref.begin(), ref.end(), [&](uint32_t a, uint32_t b) { return key(a) < key(b); });
    const std::vector<uint32_t> perm = global_order_permutation(lat, p);
    REQUIRE(perm.size() == ref.size());
    size_t bad = 0;
    for (size_t k = 0; k < ref.size(); ++k) {
      // Elements equal in the whole key are interchangeable: compare what they hold.
      bad += key(perm[k]) != key(ref[k]);
    }
    INFO("variant " << variant);
    CHECK(bad == 0);
    std::vector<uint32_t> seen(perm.begin(), perm.end());
    std::sort(seen.begin(), seen.end());
    for (size_t k = 0; k < seen.size(); ++k) bad += seen[k] != k;
    CHECK(bad == 0);
  }
}
