// Spill bins: gathers are identical to the in-core bins whatever was spilled, and a corrupted
// spill frame is detected, never silently used.
#include <catch2/catch.hpp>

#include <fstream>
#include <random>

#include "engine/error.h"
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
