// Spill bins: gathers are identical to the in-core bins whatever was spilled, and a corrupted
// spill frame is detected, never silently used.
#include <catch2/catch.hpp>

#include <fstream>
#include <random>

#include <tbb/global_control.h>

#include "engine/error.h"
#include "engine/particle_quantities.h"
#include "engine/pipeline/particle_pass.h"
#include "io/record_spill_file.h"
#include "io/spill_bins.h"

using namespace surfstream;
namespace fs = std::filesystem;

namespace {

LatticeParticles cloud(size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  LatticeParticles p;
  for (size_t i = 0; i < n; ++i) {
    p.x.push_back(u(rng));
    p.y.push_back(u(rng) * 0.5f);
    p.z.push_back(u(rng) * 0.7f);
    p.id.push_back(int64_t(i));
  }
  return p;
}

BrickPlan plan() {
  BrickPlan p;
  p.lattice.dx = 0.02;
  p.brick_cells = 8;
  p.halo.particle_reach = 0.08;
  return p;
}

bool same(const LatticeParticles& a, const LatticeParticles& b) {
  return a.x == b.x && a.y == b.y && a.z == b.z && a.id == b.id;
}

}  // namespace

TEST_CASE("spill: gathers equal the in-core bins with heavy spilling", "[spill]") {
  const BrickPlan pl = plan();
  LatticeParticles all = cloud(60000, 3);
  InCoreBins ref(pl, all);
  SpillSettings s;
  s.work_dir = fs::temp_directory_path() / ("surfstream_spill_" + std::to_string(getpid()));
  s.buffer_budget = 64 << 10;  // forces many flushes
  s.cache_budget = 256 << 10;
  SpillBins bins(pl, s, true);
  for (size_t b = 0; b < all.size(); b += 777) {
    size_t n = std::min<size_t>(777, all.size() - b);
    bins.add(all.x.data() + b, all.y.data() + b, all.z.data() + b, all.id.data() + b, n);
  }
  bins.finish(32 << 10);  // keep only a little resident
  CHECK(bins.stats().flushes > 20);
  REQUIRE(bins.bricks() == ref.bricks());
  LatticeParticles a, b;
  for (size_t i = 0; i < ref.bricks().size(); i += 3) {
    ref.gather(i, a);
    bins.gather(i, b);
    REQUIRE(same(a, b));
  }
  bins.cleanup();
}

TEST_CASE("spill: a corrupted spill frame is detected", "[spill]") {
  const BrickPlan pl = plan();
  LatticeParticles all = cloud(20000, 5);
  SpillSettings s;
  s.work_dir = fs::temp_directory_path() / ("surfstream_spill_c_" + std::to_string(getpid()));
  s.buffer_budget = 16 << 10;
  s.keep_work = false;
  SpillBins bins(pl, s, true);
  bins.add(all.x.data(), all.y.data(), all.z.data(), all.id.data(), all.size());
  bins.finish(0);
  REQUIRE(bins.stats().flushes > 0);
  // Flip one byte in the middle of the first segment.
  fs::path seg = s.work_dir / "segment_0.ssp";
  REQUIRE(fs::exists(seg));
  {
    std::fstream f(seg, std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(0, std::ios::end);
    const auto size = f.tellg();
    f.seekp(size / 2);
    char c = 0;
    f.seekg(size / 2);
    f.read(&c, 1);
    c = char(c ^ 0x5a);
    f.seekp(size / 2);
    f.write(&c, 1);
  }
  LatticeParticles out;
  bool detected = false;
  for (size_t i = 0; i < bins.bricks().size() && !detected; ++i) {
    try {
      bins.gather(i, out);
    } catch (const Error& e) {
      detected = true;
      CHECK(std::string(e.what()).find("segment_0.ssp") != std::string::npos);
      CHECK(std::string(e.what()).find("corrupt spill frame") != std::string::npos);
    }
  }
  CHECK(detected);
}

TEST_CASE("spill: carried attributes travel with their particles through spilled frames",
          "[spill][attributes]") {
  const BrickPlan pl = plan();
  LatticeParticles all = cloud(30000, 5);
  all.id.clear();  // no ids: duplicates are ordered by their attributes
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<float> u(-3.0f, 3.0f);
  for (size_t i = 0; i < all.size(); ++i) {
    all.vx.push_back(u(rng));
    all.vy.push_back(u(rng));
    all.vz.push_back(u(rng));
    all.density.push_back(1000.f + u(rng));
  }
  // Exact duplicates in position with different attributes: the order must not depend on
  // where the bin came from.
  for (size_t i = 0; i < 200; ++i) {
    all.x.push_back(all.x[i]);
    all.y.push_back(all.y[i]);
    all.z.push_back(all.z[i]);
    all.vx.push_back(-all.vx[i]);
    all.vy.push_back(all.vy[i]);
    all.vz.push_back(all.vz[i]);
    all.density.push_back(all.density[i] + 1.f);
  }
  InCoreBins ref(pl, all);
  SpillSettings s;
  s.work_dir = fs::temp_directory_path() / ("surfstream_spill_attr_" + std::to_string(getpid()));
  s.buffer_budget = 64 << 10;
  s.cache_budget = 256 << 10;
  SpillBins bins(pl, s, AttributeSet{false, true, true});
  CHECK(bins.bytes_per_particle() == 28);
  // Feed in reverse order, in blocks: input order must not matter.
  LatticeParticles block;
  for (size_t e = all.size(); e > 0;) {
    const size_t b = e > 999 ? e - 999 : 0;
    block.clear();
    for (size_t i = e; i-- > b;) {
      ParticleSpan sp = span_of(all);
      append_particle(sp, i, block, false, true, true);
    }
    bins.add(block);
    e = b;
  }
  bins.finish(16 << 10);
  CHECK(bins.stats().flushes > 10);
  REQUIRE(bins.bricks() == ref.bricks());
  LatticeParticles a, b;
  size_t nonempty = 0;
  for (size_t i = 0; i < ref.bricks().size(); i += 2) {
    ref.gather(i, a);
    bins.gather(i, b);
    INFO("brick " << i);
    REQUIRE(a.size() == b.size());
    if (a.size() == 0) continue;
    ++nonempty;
    CHECK(same(a, b));
    CHECK(a.vx == b.vx);
    CHECK(a.vy == b.vy);
    CHECK(a.vz == b.vz);
    CHECK(a.density == b.density);
    CHECK(a.vx.size() == a.size());
    CHECK(a.density.size() == a.size());
  }
  CHECK(nonempty > 10);
  bins.cleanup();
}

TEST_CASE("spill: per-particle quantities computed over spilled bins, spilled themselves, "
          "equal the in-core pass", "[spill][perparticle]") {
  BrickPlan pl = plan();
  LatticeParticles all = cloud(40000, 7);
  const WeightedNeighborCountQuantity q(0.06);
  InCoreBins ref(pl, all);
  run_particle_pass(pl, ref, q, 2);
  SpillSettings s;
  s.work_dir = fs::temp_directory_path() / ("surfstream_spill_q_" + std::to_string(getpid()));
  s.buffer_budget = 32 << 10;
  s.cache_budget = 128 << 10;
  SpillBins bins(pl, s, true);
  bins.add(all.x.data(), all.y.data(), all.z.data(), all.id.data(), all.size());
  bins.finish(16 << 10);
  REQUIRE(bins.stats().flushes > 10);
  // A quarter of the quantities resident, the rest through a compressed spill file read back
  // through a small LRU.
  bins.set_quantity_storage({all.size(),
                             [&] {
                               return std::make_unique<RecordSpillFile>(
                                   s.work_dir, bins.bin_keys().size(), 1, false, "q.spq");
                             },
                             24 << 10});
  const ParticlePassStats st = run_particle_pass(pl, bins, q, 2);
  CHECK(st.spilled_bytes > 0);
  CHECK(st.resident_bytes <= all.size());
  REQUIRE(bins.bricks() == ref.bricks());
  LatticeParticles a, b;
  size_t nonzero = 0;
  for (size_t i = 0; i < ref.bricks().size(); ++i) {
    ref.gather(i, a);
    bins.gather(i, b);
    REQUIRE(same(a, b));
    REQUIRE(a.quantities.size() == a.size());
    REQUIRE(a.quantities == b.quantities);
    for (float v : a.quantities) nonzero += v > 0.0f;
  }
  CHECK(nonzero > all.size());
  // A corrupted quantity record is detected.
  {
    std::fstream f(s.work_dir / "q.spq", std::ios::in | std::ios::out | std::ios::binary);
    REQUIRE(f);
    f.seekp(40);
    char c = 0;
    f.read(&c, 1);
    c = char(c ^ 0x5a);
    f.seekp(40);
    f.write(&c, 1);
  }
  bool detected = false;
  for (size_t i = 0; i < bins.bricks().size() && !detected; ++i) {
    try {
      bins.gather(i, b);
    } catch (const Error& e) {
      detected = std::string(e.what()).find("q.spq") != std::string::npos;
    }
  }
  CHECK(detected);
  bins.cleanup();
}

TEST_CASE("spill: flushing off the binning thread gives the same frames for 1 and 2 threads",
          "[spill]") {
  // add() alone decides which particles go into which frame; the flush tasks only compress
  // and write. So the spill is the same (frames, raw and compressed bytes, gathers) whatever
  // the thread count, and every gather equals the in-core bins.
  const BrickPlan pl = plan();
  LatticeParticles all = cloud(80000, 11);
  InCoreBins ref(pl, all);
  auto run = [&](int threads, SpillStats& st, std::vector<LatticeParticles>& gathers) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    SpillSettings s;
    s.work_dir = fs::temp_directory_path() /
                 ("surfstream_spill_t" + std::to_string(threads) + "_" + std::to_string(getpid()));
    s.buffer_budget = 96 << 10;  // many flushes, several tasks each
    s.cache_budget = 256 << 10;
    SpillBins bins(pl, s, true);
    for (size_t b = 0; b < all.size(); b += 4096) {
      const size_t n = std::min<size_t>(4096, all.size() - b);
      bins.add(all.x.data() + b, all.y.data() + b, all.z.data() + b, all.id.data() + b, n);
    }
    bins.finish(0);
    st = bins.stats();
    REQUIRE(bins.bricks() == ref.bricks());
    gathers.resize(bins.bricks().size());
    for (size_t i = 0; i < bins.bricks().size(); ++i) bins.gather(i, gathers[i]);
    bins.cleanup();
  };
  SpillStats s1, s2;
  std::vector<LatticeParticles> g1, g2;
  run(1, s1, g1);
  run(2, s2, g2);
  CHECK(s1.flushes > 100);
  CHECK(s1.flushes == s2.flushes);
  CHECK(s1.frames == s2.frames);
  CHECK(s1.raw_bytes == s2.raw_bytes);
  CHECK(s1.spilled_bytes == s2.spilled_bytes);
  CHECK(s1.max_gather == s2.max_gather);
  CHECK(s1.table_bytes > 0);
  REQUIRE(g1.size() == g2.size());
  LatticeParticles a;
  for (size_t i = 0; i < g1.size(); ++i) {
    ref.gather(i, a);
    REQUIRE(same(g1[i], a));
    REQUIRE(same(g2[i], a));
  }
}
