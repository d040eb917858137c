// Spray classification: hand-built clusters straddling brick corners and faces (sizes known by
// construction) get exactly their sizes and the same cluster keys for bricks of 8, 16, 17 cells
// and one brick, in core and out of core (spilled bins, shuffled input); the filtered view
// gathers exactly the non-spray particles.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <numeric>
#include <optional>
#include <set>
#include <random>
#include <tuple>

#include "engine/particle_bins.h"
#include "engine/spray_classification.h"
#include "io/spill_bins.h"

using namespace surfstream;
namespace fs = std::filesystem;

namespace {

constexpr double kLink = 4.0;  // r = 1, support 4 r; spacing inside clusters < 4

struct Scene {
  LatticeParticles p;
  std::vector<uint32_t> truth;  // cluster size of each particle, by construction
};

/// Clusters of `size` particles around `corner`: the 8 octants first (±0.9 per axis: pairwise
/// ≤ 3.2 apart), then a chain along +x+y+z in steps of 1.7 per axis (2.94 apart).
void add_cluster(Scene& s, std::array<double, 3> corner, uint32_t size) {
  const size_t first = s.p.size();
  for (uint32_t k = 0; k < size; ++k) {
    std::array<double, 3> x = corner;
    if (k < 8) {
      for (int a = 0; a < 3; ++a) x[a] += ((k >> a) & 1) ? 0.9 : -0.9;
    } else {
      for (int a = 0; a < 3; ++a) x[a] += 0.9 + 1.7 * (k - 7);
    }
    s.p.x.push_back(float(x[0]));
    s.p.y.push_back(float(x[1]));
    s.p.z.push_back(float(x[2]));
    s.p.id.push_back(int64_t(s.p.size()) * 7 + 3);
  }
  s.truth.resize(s.p.size(), size);
  (void)first;
}

Scene make_scene() {
  Scene s;
  // Corners of 8-cell bricks (dx 0.5: every 4), of 16 (every 8) and of 17 (every 8.5).
  const uint32_t sizes[] = {1, 2, 5, 8, 10, 15, 16, 17, 40};
  int c = 0;
  for (double base : {8.0, 16.0, 8.5, 17.0, 34.0, 25.5}) {
    for (uint32_t n : sizes) {
      // 136 apart (a multiple of 4, 8 and 8.5: still brick corners), never linked.
      add_cluster(s, {base + 136.0 * (c % 3), base + 136.0 * (c / 3 % 3), base + 136.0 * (c / 9)},
                  n);
      ++c;
    }
  }
  // A slab of 30 × 30 × 2 at spacing 2 across many bricks: one cluster of 1800.
  const size_t slab0 = s.p.size();
  for (int i = 0; i < 30; ++i)
    for (int k = 0; k < 30; ++k)
      for (int j = 0; j < 2; ++j) {
        s.p.x.push_back(float(-70 + 2 * i));
        s.p.y.push_back(float(-10 + 2 * j));
        s.p.z.push_back(float(-70 + 2 * k));
        s.p.id.push_back(int64_t(s.p.size()) * 7 + 3);
      }
  s.truth.resize(s.p.size(), uint32_t(s.p.size() - slab0));
  return s;
}

BrickPlan plan_of(int cells) {
  BrickPlan pl;
  pl.lattice.dx = 0.5;
  pl.halo.particle_reach = kLink;
  if (cells > 0) {
    pl.brick_cells = cells;
  } else {  // one brick over everything
    pl.brick_cells = 4096;
    pl.brick_origin = {-2048, -2048, -2048};
  }
  return pl;
}

using PosKey = std::tuple<float, float, float>;
struct Result {
  std::map<PosKey, std::pair<ClusterKey, uint32_t>> cls;  // position -> (key, size)
  std::set<PosKey> spray;
  uint64_t spray_count = 0, clusters = 0;
};

Result collect(const BrickSource& src, const SprayClassification& c) {
  Result r;
  r.spray_count = c.spray_particles;
  r.clusters = c.clusters;
  for (size_t i = 0; i < src.bin_keys().size(); ++i) {
    BinHold hold;
    const ParticleSpan s = src.bin(i, hold);
    REQUIRE(c.cluster_key[i].size() == s.size);
    for (size_t k = 0; k < s.size; ++k)
      r.cls[{s.x[k], s.y[k], s.z[k]}] = {c.cluster_key[i][k], c.cluster_size[i][k]};
    for (uint32_t k : c.spray[i]) r.spray.insert({s.x[k], s.y[k], s.z[k]});
  }
  return r;
}

}  // namespace

TEST_CASE("spray: clusters across brick corners, any brick size, in core and out of core",
          "[spray]") {
  const Scene scene = make_scene();
  SpraySettings st;
  st.link_distance = kLink;
  st.min_cluster = 16;
  st.keep_labels = true;
  std::map<PosKey, uint32_t> truth;
  for (size_t i = 0; i < scene.p.size(); ++i)
    truth[{scene.p.x[i], scene.p.y[i], scene.p.z[i]}] = scene.truth[i];
  REQUIRE(truth.size() == scene.p.size());

  std::optional<Result> ref;
  for (int cells : {8, 16, 17, 0}) {
    const BrickPlan pl = plan_of(cells);
    for (bool spilled : {false, true}) {
      INFO("brick cells " << cells << (spilled ? ", out of core" : ", in core"));
      std::unique_ptr<BrickSource> src;
      if (!spilled) {
        src = std::make_unique<InCoreBins>(pl, scene.p);
      } else {
        SpillSettings ss;
        ss.work_dir = fs::temp_directory_path() /
                      ("surfstream_spray_" + std::to_string(getpid()) + "_" + std::to_string(cells));
        ss.buffer_budget = 4 << 10;
        ss.cache_budget = 16 << 10;
        auto bins = std::make_unique<SpillBins>(pl, ss, true);
        // Shuffled input order.
        std::vector<size_t> order(scene.p.size());
        std::iota(order.begin(), order.end(), size_t(0));
        std::shuffle(order.begin(), order.end(), std::mt19937(uint32_t(cells + 5)));
        LatticeParticles sh;
        for (size_t i : order) append_particle(span_of(scene.p), i, sh, true, false, false);
        bins->add(sh);
        bins->finish(0);
        CHECK(bins->stats().flushes > 0);
        src = std::move(bins);
      }
      const SprayClassification c = classify_spray(*src, st);
      const Result r = collect(*src, c);
      REQUIRE(r.cls.size() == truth.size());
      size_t wrong = 0, wrong_spray = 0;
      for (const auto& [pos, ks] : r.cls) {
        wrong += ks.second != truth.at(pos);
        wrong_spray += (truth.at(pos) < st.min_cluster) != (r.spray.count(pos) == 1);
      }
      CHECK(wrong == 0);
      CHECK(wrong_spray == 0);
      if (cells == 8) CHECK(c.merged > 0);  // clusters do straddle bricks
      if (!ref) {
        ref = r;
      } else {
        CHECK(r.spray_count == ref->spray_count);
        CHECK(r.clusters == ref->clusters);
        size_t differ = 0;
        for (const auto& [pos, ks] : r.cls) differ += !(ks.first == ref->cls.at(pos).first);
        CHECK(differ == 0);  // the same canonical cluster keys
      }
      // The filtered view holds exactly the non-spray particles.
      SprayFilteredSource f(*src, c);
      size_t kept = 0, spray_seen = 0;
      for (size_t i = 0; i < f.bin_keys().size(); ++i) {
        BinHold hold;
        const ParticleSpan s = f.bin(i, hold);
        kept += s.size;
        for (size_t k = 0; k < s.size; ++k) spray_seen += r.spray.count({s.x[k], s.y[k], s.z[k]});
      }
      CHECK(spray_seen == 0);
      CHECK(kept + c.spray_particles == scene.p.size());
      if (auto* sb = dynamic_cast<SpillBins*>(src.get())) sb->cleanup();
    }
  }
  // Sizes 1..15 are spray, 16 and more are not: 6 corner families × 6 sizes.
  CHECK(ref->spray_count == 6 * (1 + 2 + 5 + 8 + 10 + 15));
}
