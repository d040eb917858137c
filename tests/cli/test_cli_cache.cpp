// End to end through the CLI and the real files: decoded, welded chunks form closed 2-manifold
// meshes identical to the one-brick result; chunk bytes do not depend on thread count;
// sequences, export and info work.
#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>

#include "cache_helpers.h"
#include "cli_helpers.h"
#include "engine/mesh/mesh_topology.h"
#include "io/chunk_cache.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

void require_closed(const DecodedMesh& m) {
  MeshReport rep = analyze_mesh(m.positions, m.triangles);
  INFO("boundary " << rep.boundary_edges << " nonmanifold edges " << rep.nonmanifold_edges
                   << " nonmanifold vertices " << rep.nonmanifold_vertices << " components "
                   << rep.components);
  REQUIRE(rep.triangles > 0);
  CHECK(rep.closed_manifold);
  for (size_t c = 0; c < rep.component_closed.size(); ++c) CHECK(rep.component_closed[c]);
  CHECK(rep.volume > 0);
}

void write_ply(const fs::path& p, const std::vector<std::array<double, 3>>& pts) {
  std::ofstream f(p);
  f << "ply\nformat ascii 1.0\nelement vertex " << pts.size()
    << "\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
  for (auto& q : pts) f << q[0] << " " << q[1] << " " << q[2] << "\n";
}

}  // namespace

TEST_CASE("cli: bricked chunks decode and weld to the monolithic mesh, bit for bit",
          "[cli][cache][bricks]") {
  fs::path d = fresh_dir("bricks");
  const std::string scene = "scene:dambreak:20000:jitter=0.3";
  auto run = [&](const std::string& name, const std::string& extra) {
    fs::path out = d / name;
    RunResult r = run_cli("reconstruct " + scene + " -o " + out.string() +
                          " -r 0.01 --quiet " + extra);
    INFO(r.err);
    REQUIRE(r.code == 0);
    return out;
  };
  for (std::string anchor : {"0,0,0", "-0.4137,-0.2,-0.35"}) {
    INFO("anchor " << anchor);
    const std::string a = " --anchor " + anchor;
    fs::path mono = run("mono", a + " --brick-cells 1024 --threads 1");
    ChunkCacheReader mr(mono);
    // With the anchor at the origin the scene's corner sits on brick faces; one 1024-cell
    // brick still covers the shifted-anchor case entirely.
    DecodedMesh ref = welded(mono);
    require_closed(ref);
    for (int b : {8, 16, 17}) {
      INFO("brick " << b);
      fs::path br = run("b" + std::to_string(b), a + " --brick-cells " + std::to_string(b));
      ChunkCacheReader rr(br);
      CHECK(rr.manifest().frames.at(0).chunks.size() > 8);
      DecodedMesh m = welded(br);
      CHECK(m.positions == ref.positions);
      CHECK(m.triangles == ref.triangles);
      fs::remove_all(br);
    }
    // Chunk bytes do not depend on the thread count.
    fs::path t1 = run("t1", a + " --threads 1");
    fs::path t2 = run("t2", a + " --threads 2");
    CHECK(chunk_hashes(t1) == chunk_hashes(t2));
    CHECK(welded(t1).triangles == ref.triangles);
    for (auto p : {mono, t1, t2}) fs::remove_all(p);
  }
  fs::remove_all(d);
}

TEST_CASE("cli: the real dam-break frame gives a closed mesh identical to one brick",
          "[cli][cache][data]") {
  fs::path frame = data_dir() / "sph" / "dambreak" / "frame_036.bgeo";
  if (!fs::exists(frame)) {
    WARN("SKIP: real SPH data not found at " << frame.string());
    return;
  }
  fs::path d = fresh_dir("dambreak");
  const std::string common = "reconstruct " + frame.string() +
                             " -r 0.009 --quiet --anchor -2.1,-0.1,-0.8 ";
  RunResult a = run_cli(common + "-o " + (d / "bricked").string() + " --merged " +
                        (d / "bricked.ply").string() + " --stats-json " +
                        (d / "stats.json").string());
  INFO(a.err);
  REQUIRE(a.code == 0);
  RunResult b = run_cli(common + "-o " + (d / "one").string() + " --brick-cells 1024 --merged " +
                        (d / "one.ply").string());
  REQUIRE(b.code == 0);
  CHECK(slurp(d / "bricked.ply") == slurp(d / "one.ply"));
  DecodedMesh m = welded(d / "bricked");
  require_closed(m);
  CHECK(m.triangle_count() > 2000000);
  auto stats = nlohmann::json::parse(slurp(d / "stats.json"));
  CHECK(stats["particles"] == 166375);
  CHECK(stats["frames"][0]["triangles"] == m.triangle_count());
  CHECK(stats["peak_rss_bytes"].get<uint64_t>() > 0);
  fs::remove_all(d);
}

TEST_CASE("cli: sequences skip missing frames unless --strict, export and info work",
          "[cli][cache][sequence]") {
  fs::path d = fresh_dir("sequence");
  for (int f : {1, 2, 4}) {
    std::vector<std::array<double, 3>> pts;
    for (int k = 0; k < 5; ++k)
      for (int j = 0; j < 5; ++j)
        for (int i = 0; i < 5; ++i) pts.push_back({0.02 * i + 0.01 * f, 0.02 * j, 0.02 * k});
    write_ply(d / ("f_" + std::to_string(f) + ".ply"), pts);
  }
  const std::string in = (d / "f_{}.ply").string();
  fs::path out = d / "cache";
  RunResult r = run_cli("reconstruct " + in + " --frames 1:4 -o " + out.string() + " -r 0.01");
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(r.err.find("skipping frame 3") != std::string::npos);
  ChunkCacheReader cache(out);
  REQUIRE(cache.manifest().frames.size() == 3);
  for (const FrameRecord& f : cache.manifest().frames) {
    CHECK(f.complete);
    require_closed(cache.load_frame_welded(f.index));
  }
  // All frames share the sequence's quantization.
  CHECK(cache.manifest().shared_quantization().has_value());

  RunResult strict = run_cli("reconstruct " + in + " --frames 1:4 -o " + (d / "c2").string() +
                             " -r 0.01 --quiet --strict");
  CHECK(strict.code != 0);
  CHECK(strict.err.find("f_3.ply") != std::string::npos);

  RunResult ex = run_cli("export " + out.string() + " --frame 2 -o " + (d / "f2.obj").string());
  CHECK(ex.code == 0);
  CHECK(slurp(d / "f2.obj").find("\nf ") != std::string::npos);
  RunResult info = run_cli("info " + out.string());
  CHECK(info.code == 0);
  CHECK(info.out.find("3 frame(s)") != std::string::npos);
  CHECK(run_cli("export " + out.string() + " --frame 3 -o " + (d / "x.ply").string()).code != 0);
  fs::remove_all(d);
}

TEST_CASE("cli: smoothing and normals keep bricked == monolithic through the cache",
          "[cli][cache][smoothing]") {
  fs::path d = fresh_dir("smooth");
  const std::string common = "reconstruct scene:dambreak:8000:jitter=0.3 -r 0.01 --quiet "
                             "--anchor -0.31,-0.2,-0.1 --grid-smoothing 2 --pde-smoothing 2 "
                             "--normals field ";
  REQUIRE(run_cli(common + "-o " + (d / "mono").string() + " --brick-cells 1024").code == 0);
  DecodedMesh ref = welded(d / "mono");
  require_closed(ref);
  REQUIRE(ref.normals.size() == ref.positions.size());
  for (int b : {8, 17}) {
    INFO("brick " << b);
    fs::path out = d / ("b" + std::to_string(b));
    REQUIRE(run_cli(common + "-o " + out.string() + " --brick-cells " + std::to_string(b)).code ==
            0);
    DecodedMesh m = welded(out);
    CHECK(m.positions == ref.positions);
    CHECK(m.triangles == ref.triangles);
    CHECK(m.normals == ref.normals);
  }
  fs::remove_all(d);
}
