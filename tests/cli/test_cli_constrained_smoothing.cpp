// --constrained-smoothing end to end: bricked runs equal the one-brick run bit for bit (few
// iterations at bricks 8/16/17, the default iterations at 64) and are closed 2-manifolds; out of
// core equals in core; on the real dam break most of the vertices marching cubes puts outside
// the envelope band are brought in (checked against the particles read back from the file, not
// by the code under test); bad settings are refused.
#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>

#include "../nearest_particle.h"
#include "cache_helpers.h"
#include "cli_helpers.h"
#include "engine/mesh/mesh_topology.h"
#include "io/input.h"
#include "io/chunk_cache.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

RunResult reconstruct(const std::string& args) {
  RunResult r = run_cli("reconstruct --quiet --overwrite " + args);
  INFO(r.err);
  REQUIRE(r.code == 0);
  return r;
}

}  // namespace

TEST_CASE("cli: constrained smoothing, bricks 8/16/17 (3 steps) and 64 (25) == monolithic",
          "[cli][constrained]") {
  fs::path d = fresh_dir("constrained_bricks");
  const std::string common = "scene:dambreak:8000:jitter=0.3 -r 0.01 --anchor -0.4137,-0.2,-0.35 "
                             "-o " + (d / "c").string() + " --stats-json " +
                             (d / "s.json").string() + " ";
  for (int n : {3, 25}) {
    const std::string opt = common + "--constrained-smoothing " + std::to_string(n);
    INFO(opt);
    reconstruct(opt + " --brick-cells 1024");
    const DecodedMesh ref = welded(d / "c");
    MeshReport rep = analyze_mesh(ref.positions, ref.triangles);
    CHECK(rep.closed_manifold);
    reconstruct(common + "--brick-cells 1024 --constrained-smoothing 0");
    CHECK((welded(d / "c").positions != ref.positions));  // it smooths
    for (int b : n == 3 ? std::vector<int>{8, 16, 17} : std::vector<int>{64}) {
      INFO("brick " << b);
      reconstruct(opt + " --brick-cells " + std::to_string(b));
      const DecodedMesh m = welded(d / "c");
      CHECK((m.positions == ref.positions));
      CHECK((m.triangles == ref.triangles));
      auto stats = nlohmann::json::parse(slurp(d / "s.json"));
      CHECK(stats["frames"][0]["mesh_smoothing"]["constrained"] == true);
    }
  }
  fs::remove_all(d);
}

TEST_CASE("cli: constrained smoothing out of core equals in core", "[cli][constrained][outofcore]") {
  // The pass gathers the particles again (from spilled bins out of core): same chunks.
  fs::path d = fresh_dir("constrained_ooc");
  const std::string scene = "reconstruct scene:ball:150000:jitter=0.3 -r 0.01 --quiet "
                            "--brick-cells 32 --constrained-smoothing 10 ";
  RunResult a = run_cli(scene + "-o " + (d / "in").string());
  INFO(a.err);
  REQUIRE(a.code == 0);
  RunResult b = run_cli(scene + "-o " + (d / "ooc").string() + " --memory-limit 96M --stats-json " +
                        (d / "ooc.json").string());
  INFO(b.err);
  REQUIRE(b.code == 0);
  const auto hi = chunk_hashes(d / "in");
  REQUIRE(hi.size() > 50);
  CHECK(hi == chunk_hashes(d / "ooc"));
  auto st = nlohmann::json::parse(slurp(d / "ooc.json"));
  CHECK(st["frames"][0]["spill"]["flushes"].get<int>() > 10);
  fs::remove_all(d);
}

TEST_CASE("cli: constrained smoothing brings the real dam break into the envelope band",
          "[cli][constrained][data]") {
  const fs::path file = data_dir() / "sph" / "dambreak" / "frame_036.bgeo";
  if (!fs::exists(file)) {
    WARN("SKIP: real SPH data not found at " << file);
    return;
  }
  fs::path d = fresh_dir("constrained_dambreak");
  const double r = 0.009;
  // A sub-box (the splash against the right wall) keeps it fast.
  const double lo[3] = {1.3, 0.0, -0.8}, hi[3] = {2.0, 2.5, 0.8};
  reconstruct(file.string() + " -r 0.009 --clip-box 1.3,0,-0.8,2,2.5,0.8 "
              "--constrained-smoothing 25 -o " + (d / "c").string());
  const DecodedMesh m = welded(d / "c");
  REQUIRE(!m.triangles.empty());
  std::vector<std::array<double, 3>> p;
  auto reader = open_particle_file(file.string());
  ParticleBlock b;
  while (size_t k = reader->read(b, 50000))
    for (size_t i = 0; i < k; ++i) {
      const std::array<double, 3> x{b.x[i], b.y[i], b.z[i]};
      if (x[0] >= lo[0] && x[0] <= hi[0] && x[1] >= lo[1] && x[1] <= hi[1] && x[2] >= lo[2] &&
          x[2] <= hi[2])
        p.push_back(x);
    }
  NearestParticle np(p, 2 * r);
  // The decoded chunks are quantized (half the frame's grid step Δx/80 along an edge):
  // allow it.
  const double tol = 1e-2 * r;
  // The unsmoothed run, measured the same way.
  reconstruct(file.string() + " -r 0.009 --clip-box 1.3,0,-0.8,2,2.5,0.8 "
              "--constrained-smoothing 0 -o " + (d / "raw").string());
  const DecodedMesh raw = welded(d / "raw");
  auto band = [&](const DecodedMesh& mesh, double& dmin, double& dmax) {
    size_t out = 0;
    dmin = INFINITY, dmax = 0;
    for (size_t v = 0; v < mesh.positions.size() / 3; ++v) {
      const double dist = np.distance(
          {mesh.positions[3 * v], mesh.positions[3 * v + 1], mesh.positions[3 * v + 2]});
      dmin = std::min(dmin, dist);
      dmax = std::max(dmax, dist);
      out += dist < 0.5 * r - tol || dist > 2.0 * r + tol;
    }
    return out;
  };
  double raw_min, raw_max, dmin, dmax;
  const size_t raw_out = band(raw, raw_min, raw_max), out = band(m, dmin, dmax);
  INFO(m.positions.size() / 3 << " vertices; nearest-particle distance: raw [" << raw_min / r
                              << ", " << raw_max / r << "] r, " << raw_out
                              << " out of the band; constrained [" << dmin / r << ", "
                              << dmax / r << "] r, " << out << " out");
  // Marching cubes puts ~3 % of the vertices outside the band (zb05 reaches ~4 r from every
  // particle in thin splashes); constrained smoothing brings most of them in (a vertex in the
  // band never takes a step out of it: the engine tests' scenes all end in it). The rest need
  // more than the displacement
  // box allows, or were sent back to raw by the collapse rule (docs/methods.md).
  CHECK(raw_out > 0);
  CHECK(out * 3 < raw_out);
  CHECK(dmin >= raw_min - tol);
  CHECK(dmax <= raw_max + tol);
  fs::remove_all(d);
}

TEST_CASE("cli: bad constrained smoothing settings are refused", "[cli][constrained]") {
  fs::path d = fresh_dir("constrained_bad");
  const std::string base = "reconstruct scene:single -r 0.01 --quiet -o " + (d / "c").string() + " ";
  for (const std::string bad :
       {"--constrained-smoothing -1", "--constrained-smoothing 1001",
        "--constrained-smoothing 5 --mesh-smoothing 5",
        "--constrained-smoothing 5 --envelope-inner 2 --envelope-outer 1",
        "--constrained-smoothing 5 --envelope-outer 9",
        "--constrained-smoothing 5 --envelope-inner -0.1"}) {
    INFO(bad);
    RunResult r = run_cli(base + bad);
    CHECK(r.code != 0);
    CHECK(count_lines(r.err) == 1);
  }
  fs::remove_all(d);
}

TEST_CASE("cli: constrained smoothing resumes to byte-identical chunks, refuses other envelopes",
          "[cli][constrained][resume]") {
  fs::path d = fresh_dir("constrained_resume");
  const std::string scene = "reconstruct scene:dambreak:60000:jitter=0.3 -r 0.01 --quiet "
                            "--brick-cells 24 --constrained-smoothing 5 ";
  RunResult a = run_cli(scene + "-o " + (d / "ref").string());
  INFO(a.err);
  REQUIRE(a.code == 0);
  const auto ref = chunk_hashes(d / "ref");
  REQUIRE(ref.size() > 20);
  const fs::path out = d / "crash";
  CHECK(run_cli_env("SURFSTREAM_CRASH_AFTER=chunks:10", scene + "-o " + out.string()).code ==
        128 + 9);
  // Another envelope is another cache: refused.
  RunResult other = run_cli(scene + "--envelope-outer 2.5 -o " + out.string() + " --resume");
  CHECK(other.code != 0);
  RunResult r = run_cli(scene + "-o " + out.string() + " --resume");
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(chunk_hashes(out) == ref);
  fs::remove_all(d);
}

TEST_CASE("cli: constrained chebyshev, bricks 8/16/17 (4 steps) and 64 (48) == monolithic, "
          "out of core == in core",
          "[cli][constrained][chebyshev]") {
  fs::path d = fresh_dir("constrained_cheb");
  const std::string common = "scene:dambreak:8000:jitter=0.3 -r 0.01 --anchor -0.4137,-0.2,-0.35 "
                             "--mesh-smoothing-method chebyshev -o " + (d / "c").string() + " ";
  for (int n : {4, 48}) {
    const std::string opt = common + "--constrained-smoothing " + std::to_string(n);
    INFO(opt);
    reconstruct(opt + " --brick-cells 1024");
    const DecodedMesh ref = welded(d / "c");
    CHECK(analyze_mesh(ref.positions, ref.triangles).closed_manifold);
    for (int b : n == 4 ? std::vector<int>{8, 16, 17} : std::vector<int>{64}) {
      INFO("brick " << b);
      reconstruct(opt + " --brick-cells " + std::to_string(b));
      const DecodedMesh m = welded(d / "c");
      CHECK((m.positions == ref.positions));
      CHECK((m.triangles == ref.triangles));
    }
  }
  const std::string scene = "scene:ball:150000:jitter=0.3 -r 0.01 --brick-cells 32 "
                            "--mesh-smoothing-method chebyshev --constrained-smoothing 10 ";
  reconstruct(scene + "-o " + (d / "in").string());
  reconstruct(scene + "-o " + (d / "ooc").string() + " --memory-limit 96M");
  const auto hi = chunk_hashes(d / "in");
  REQUIRE(hi.size() > 50);
  CHECK(hi == chunk_hashes(d / "ooc"));
  fs::remove_all(d);
}
