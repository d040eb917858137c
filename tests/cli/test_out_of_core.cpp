// Out of core through the CLI: a tight memory limit forces spills and must give chunk files
// byte-identical to the in-core run; peak RSS stays under the limit; bricks in flight stay
// within what the budget allows; a too-small limit names the smallest workable one.
#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>

#include "cache_helpers.h"
#include "cli_helpers.h"
#include "io/chunk_cache.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {
/// Reconstructs `scene` (CLI arguments) in core and under --memory-limit `limit` into d/in and
/// d/ooc, requires both to succeed with identical chunks (more than `min_chunks`), and returns
/// their stats: {in, ooc}.
std::pair<nlohmann::json, nlohmann::json> in_core_vs_out_of_core(const fs::path& d,
                                                                 const std::string& scene,
                                                                 const std::string& limit,
                                                                 size_t min_chunks) {
  RunResult a = run_cli("reconstruct " + scene + "-o " + (d / "in").string() + " --stats-json " +
                        (d / "in.json").string());
  INFO(a.err);
  REQUIRE(a.code == 0);
  RunResult b = run_cli("reconstruct " + scene + "-o " + (d / "ooc").string() +
                        " --memory-limit " + limit + " --stats-json " + (d / "ooc.json").string());
  INFO(b.err);
  REQUIRE(b.code == 0);
  auto hi = chunk_hashes(d / "in");
  REQUIRE(hi.size() > min_chunks);
  CHECK(hi == chunk_hashes(d / "ooc"));
  return {nlohmann::json::parse(slurp(d / "in.json")),
          nlohmann::json::parse(slurp(d / "ooc.json"))};
}
}  // namespace

TEST_CASE("cli: out-of-core output equals in-core output under a 128M limit",
          "[cli][outofcore]") {
  fs::path d = fresh_dir("ooc");
  const std::string scene = "scene:ball:1500000:jitter=0.4 -r 0.01 --quiet ";
  auto [in, ooc] = in_core_vs_out_of_core(d, scene, "128M", 100);
  const auto& f = ooc["frames"][0];
  CHECK(in["frames"][0]["spill"]["flushes"] == 0);
  CHECK(f["spill"]["flushes"].get<int>() > 10);
  CHECK(f["max_bricks_in_flight"].get<size_t>() <=
        f["memory"]["bricks_in_flight_allowed"].get<size_t>());
  CHECK(f["memory"]["budget_high_water_bytes"].get<uint64_t>() <= (128ull << 20));
  CHECK(ooc["peak_rss_bytes"].get<uint64_t>() < (128ull << 20));
  CHECK_FALSE(fs::exists(d / "ooc.surfstream-work"));  // removed on success
  fs::remove_all(d);
}

TEST_CASE("cli: sph out of core equals in core, its per-particle densities spilled too",
          "[cli][outofcore][perparticle]") {
  fs::path d = fresh_dir("ooc_sph");
  const std::string scene = "scene:ball:600000:jitter=0.4 -r 0.01 --method sph --quiet ";
  auto [in, ooc] = in_core_vs_out_of_core(d, scene, "80M", 50);
  const auto& pi = in["frames"][0]["particle_pass"];
  const auto& po = ooc["frames"][0]["particle_pass"];
  CHECK(pi["passes"] == 1);
  CHECK(pi["spilled_bytes"] == 0);
  CHECK(pi["resident_bytes"].get<uint64_t>() == in["particles"].get<uint64_t>() * 4);
  CHECK(ooc["frames"][0]["spill"]["flushes"].get<int>() > 10);
  CHECK(po["spilled_bytes"].get<uint64_t>() > 0);
  CHECK(ooc["frames"][0]["memory"]["budget_high_water_bytes"].get<uint64_t>() <= (80ull << 20));
  CHECK(ooc["peak_rss_bytes"].get<uint64_t>() < (80ull << 20));
  CHECK_FALSE(fs::exists(d / "ooc.surfstream-work"));
  fs::remove_all(d);
}

TEST_CASE("cli: anisotropic out of core equals in core, with the per-frame halo",
          "[cli][outofcore][perparticle][anisotropic]") {
  // Its kernel records spill too, and the bricks gather with the frame's own reach (the
  // largest kernel footprint, derived after the pass): the same in both runs, below the bound.
  fs::path d = fresh_dir("ooc_aniso");
  const std::string scene =
      "scene:ball:150000:jitter=0.4 -r 0.01 --method anisotropic --brick-cells 32 --quiet ";
  auto [in, ooc] = in_core_vs_out_of_core(d, scene, "96M", 50);
  const auto& fi = in["frames"][0];
  const auto& fo = ooc["frames"][0];
  CHECK(fo["spill"]["flushes"].get<int>() > 10);
  CHECK(fo["particle_pass"]["spilled_bytes"].get<uint64_t>() > 0);
  const double reach = fi["brick_particle_reach"].get<double>();
  CHECK(reach == fo["brick_particle_reach"].get<double>());
  CHECK(reach == fi["particle_pass"]["node_reach"].get<double>());
  CHECK(reach > 0.02);  // > 2 r: at least an interior kernel's support
  CHECK(reach < 0.5 * fi["bound_particle_reach"].get<double>());
  CHECK(fo["memory"]["budget_high_water_bytes"].get<uint64_t>() <= (96ull << 20));
  CHECK_FALSE(fs::exists(d / "ooc.surfstream-work"));
  fs::remove_all(d);
}

TEST_CASE("cli: a memory limit too small for one brick names the smallest workable limit",
          "[cli][outofcore]") {
  fs::path d = fresh_dir("ooc_small");
  RunResult r = run_cli("reconstruct scene:ball:50000 -r 0.01 --quiet -o " +
                        (d / "c").string() + " --memory-limit 60M --brick-cells 128");
  INFO(r.err);
  CHECK(r.code == 1);
  CHECK(r.err.find("smallest workable limit is") != std::string::npos);
  CHECK(count_lines(r.err) == 1);
  CHECK_FALSE(fs::exists(d / "c" / "manifest.json"));
  fs::remove_all(d);
}

TEST_CASE("cli: a full disk gives a clear error and no complete frame", "[cli][outofcore][disk]") {
  fs::path mnt = fresh_dir("tinydisk");
  // 512 KiB: the 200k dam break's cache (~0.8 MB since the Δx/32 quantization) must not fit.
  if (std::system(("mount -t tmpfs -o size=512k tmpfs " + mnt.string() + " 2>/dev/null").c_str()) !=
      0) {
    WARN("SKIP: cannot mount a small tmpfs here (needs root)");
    return;
  }
  // Refused up front (estimate), and a real ENOSPC in the middle of writing chunks.
  for (std::string scene : {"scene:ball:2000000", "scene:dambreak:200000"}) {
    fs::path out = mnt / "cache";
    RunResult r = run_cli("reconstruct " + scene + " -r 0.01 --quiet -o " + out.string() +
                          " --work-dir " + mnt.string());
    INFO(scene << ": " << r.err);
    CHECK(r.code == 1);
    CHECK(count_lines(r.err) == 1);
    CHECK((r.err.find("No space left") != std::string::npos ||
           r.err.find("not enough free disk space") != std::string::npos));
    if (fs::exists(out / "manifest.json")) {
      ChunkCacheReader c(out);
      for (const FrameRecord& f : c.manifest().frames) CHECK_FALSE(f.complete);
    }
    fs::remove_all(out);
  }
  std::system(("umount " + mnt.string()).c_str());
  fs::remove_all(mnt);
}
