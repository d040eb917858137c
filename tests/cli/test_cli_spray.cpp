// --spray through the CLI: the spray scene (a slab and isolated particles) meshes as exactly one
// component with every isolated particle in the point cache (keep: the blobs stay, the points
// are written too); info / verify / export cover the point chunks (PLY points, glTF POINTS);
// a damaged point chunk fails verify; out of core, resumed after a crash and with other brick
// sizes the point chunks' bytes / the classified set stay the same.
#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>

#include <fstream>
#include <set>

#include "cache_helpers.h"
#include "cli_helpers.h"
#include "spray_slab.h"
#include "engine/mesh/mesh_topology.h"
#include "engine/scenes.h"
#include "io/chunk_cache.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

const std::string kSpray = "scene:spray:2700 -r 0.01 --quiet ";

size_t components(const fs::path& dir) {
  const DecodedMesh m = welded(dir);
  return analyze_mesh(m.positions, m.triangles).components;
}

std::vector<std::string> point_hashes(const fs::path& dir) {
  ChunkCacheReader r(dir);
  std::vector<std::string> h;
  for (const FrameRecord& f : r.manifest().frames)
    for (const ChunkRecord& c : f.points) h.push_back(c.file + ":" + hex16(c.xxh64));
  return h;
}

/// Every point of a cache frame as a world position (rounded to 1e-3: positions are quantized
/// at Δx/80, and the droplets sit ≥ 4e-4 from a rounding boundary) set.
std::set<std::array<long, 3>> point_set(const fs::path& dir) {
  ChunkCacheReader r(dir);
  const PointSet p = r.load_frame_points(r.manifest().frames.at(0).index);
  std::set<std::array<long, 3>> s;
  for (size_t i = 0; i < p.size(); ++i)
    s.insert({std::lround(p.positions[3 * i] * 1e3), std::lround(p.positions[3 * i + 1] * 1e3),
              std::lround(p.positions[3 * i + 2] * 1e3)});
  return s;
}

}  // namespace

TEST_CASE("cli: --spray on the spray scene: one mesh component, every droplet a point",
          "[cli][spray]") {
  fs::path d = fresh_dir("spray");
  // The isolated particles of the scene: those 5 spacings above the slab.
  std::set<std::array<long, 3>> droplets;
  {
    SceneSpec spec = parse_scene("scene:spray:2700");
    spec.radius = 0.01;
    SceneGenerator g(spec);
    ParticleBlock b;
    while (g.next(b, 4096))
      for (size_t i = 0; i < b.size(); ++i)
        if (b.y[i] > 0.1)
          droplets.insert({std::lround(b.x[i] * 1e3), std::lround(b.y[i] * 1e3),
                           std::lround(b.z[i] * 1e3)});
  }
  REQUIRE(droplets.size() == 25);

  RunResult plain = run_cli("reconstruct " + kSpray + "-o " + (d / "plain").string());
  REQUIRE(plain.code == 0);
  CHECK(components(d / "plain") == 26);  // without it: a blob per droplet

  RunResult a = run_cli("reconstruct " + kSpray + "-o " + (d / "a").string() +
                        " --spray --stats-json " + (d / "a.json").string());
  INFO(a.err);
  REQUIRE(a.code == 0);
  CHECK(components(d / "a") == 1);
  CHECK(point_set(d / "a") == droplets);
  const auto st = nlohmann::json::parse(slurp(d / "a.json"));
  CHECK(st["frames"][0]["spray"]["spray_particles"] == 25);
  CHECK(st["frames"][0]["spray"]["points_written"] == 25);
  CHECK(st["spray"]["spray_particles"] == 25);

  RunResult keep = run_cli("reconstruct " + kSpray + "-o " + (d / "keep").string() +
                           " --spray keep");
  REQUIRE(keep.code == 0);
  CHECK(components(d / "keep") == 26);
  CHECK(point_set(d / "keep") == droplets);
  CHECK(chunk_hashes(d / "keep") == chunk_hashes(d / "plain"));  // the surface is untouched

  // Other brick sizes: the same points (chunks per owner brick differ).
  RunResult b = run_cli("reconstruct " + kSpray + "-o " + (d / "b").string() +
                        " --spray --brick-cells 17");
  REQUIRE(b.code == 0);
  CHECK(point_set(d / "b") == droplets);
  CHECK(components(d / "b") == 1);

  // info, verify, export.
  RunResult info = run_cli("info " + (d / "a").string());
  CHECK(info.out.find("v2") != std::string::npos);
  CHECK(info.out.find("spray: 25 points") != std::string::npos);
  RunResult ver = run_cli("verify " + (d / "a").string());
  INFO(ver.out);
  CHECK(ver.code == 0);
  CHECK(ver.out.find("25 points") != std::string::npos);
  CHECK(run_cli("export " + (d / "a").string() + " -o " + (d / "m.ply").string()).code == 0);
  REQUIRE(fs::exists(d / "m.points.ply"));
  CHECK(slurp(d / "m.points.ply").find("element vertex 25\n") != std::string::npos);
  CHECK(run_cli("export " + (d / "a").string() + " -o " + (d / "m.glb").string()).code == 0);
  CHECK(slurp(d / "m.glb").find("\"mode\":0") != std::string::npos);
  CHECK(run_cli("info " + (d / "plain").string()).out.find("v1") != std::string::npos);

  // A damaged point chunk fails verify.
  {
    ChunkCacheReader r(d / "a");
    const ChunkRecord& c = r.manifest().frames.at(0).points.at(0);
    std::fstream f(d / "a" / c.file, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(std::streamoff(c.bytes / 2));
    f.put('\x5a');
    f.close();
    RunResult bad = run_cli("verify " + (d / "a").string());
    CHECK(bad.code == 1);
    CHECK(bad.out.find(c.file + ": checksum") != std::string::npos);
  }
  fs::remove_all(d);
}

TEST_CASE("cli: --spray out of core and resumed equals in core", "[cli][spray][outofcore]") {
  fs::path d = fresh_dir("spray_ooc");
  const std::string scene = "scene:dambreak:200000:jitter=0.3 -r 0.01 --spray --quiet ";
  RunResult a = run_cli("reconstruct " + scene + "-o " + (d / "in").string());
  INFO(a.err);
  REQUIRE(a.code == 0);
  const auto mesh = chunk_hashes(d / "in"), pts = point_hashes(d / "in");
  REQUIRE(pts.size() > 3);
  RunResult b = run_cli("reconstruct " + scene + "-o " + (d / "ooc").string() +
                        " --memory-limit 80M --stats-json " + (d / "ooc.json").string());
  INFO(b.err);
  REQUIRE(b.code == 0);
  CHECK(nlohmann::json::parse(slurp(d / "ooc.json"))["frames"][0]["spill"]["flushes"] > 0);
  CHECK(chunk_hashes(d / "ooc") == mesh);
  CHECK(point_hashes(d / "ooc") == pts);
  // Crash after a few chunks, then resume.
  CHECK(run_cli_env("SURFSTREAM_CRASH_AFTER=chunks:5",
                    "reconstruct " + scene + "-o " + (d / "r").string()).code == 128 + 9);
  RunResult r = run_cli("reconstruct " + scene + "-o " + (d / "r").string() + " --resume");
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(chunk_hashes(d / "r") == mesh);
  CHECK(point_hashes(d / "r") == pts);
  CHECK(run_cli("verify " + (d / "r").string()).code == 0);
  fs::remove_all(d);
}

TEST_CASE("cli: --spray-hysteresis by id over a sequence, resumed after crashes",
          "[cli][spray][resume]") {
  fs::path d = fresh_dir("spray_hyst");
  // Frames 0-5: the switching slab (cli_helpers.h: attached, spray, or in the band).
  write_spray_slab(d, "f_");
  const std::string seq = "'" + (d / "f_{}.ply").string() + "' --frames 0:5 -r 0.01 --quiet --spray ";
  RunResult a = run_cli("reconstruct " + seq + "-o " + (d / "a").string());
  INFO(a.err);
  REQUIRE(a.code == 0);
  // Expected classes (K = 2): the first frame's raw class, then a change after 2 frames of the
  // other class: spray for fluid, attached for spray (the band keeps either).
  ChunkCacheReader r(d / "a");
  for (int p = 0; p < 6; ++p) {
    int cls = spray_slab_class(p, 0) == 1, run = 0;
    for (int f = 0; f < 6; ++f) {
      if (f > 0) {
        if (spray_slab_class(p, f) == (cls ? 0 : 1)) {
          if (++run >= 2) cls = !cls, run = 0;
        } else {
          run = 0;
        }
      }
      const PointSet pts = r.load_frame_points(f);
      const bool spray = std::find(pts.id.begin(), pts.id.end(), p) != pts.id.end();
      INFO("particle " << p << " frame " << f);
      CHECK(spray == bool(cls));
    }
  }
  // A rejoin link beyond the link is refused before anything runs.
  RunResult bad = run_cli("reconstruct " + seq + "-o " + (d / "bad").string() +
                          " --spray-link 3 --spray-rejoin-link 3.5");
  CHECK(bad.code == 1);
  CHECK(bad.err.find("--spray-rejoin-link must be in (0, --spray-link]") != std::string::npos);
  // Another brick size and thread count: the same spray ids in every frame.
  RunResult b = run_cli("reconstruct " + seq + "-o " + (d / "b").string() +
                        " --brick-cells 8 --threads 1");
  INFO(b.err);
  REQUIRE(b.code == 0);
  ChunkCacheReader rb(d / "b");
  for (int f = 0; f < 6; ++f) {
    std::vector<int64_t> ia = r.load_frame_points(f).id, ib = rb.load_frame_points(f).id;
    std::sort(ia.begin(), ia.end());
    std::sort(ib.begin(), ib.end());
    CHECK(ia == ib);
  }
  const auto pts = point_hashes(d / "a"), mesh = chunk_hashes(d / "a");
  for (std::string point : {"state:3", "chunks:3"}) {
    INFO("crash point " << point);
    const fs::path out = d / ("c_" + point.substr(0, point.find(':')));
    CHECK(run_cli_env("SURFSTREAM_CRASH_AFTER=" + point, "reconstruct " + seq + "-o " +
                      out.string()).code == 128 + 9);
    RunResult res = run_cli("reconstruct " + seq + "-o " + out.string() + " --resume");
    INFO(res.err);
    REQUIRE(res.code == 0);
    CHECK(point_hashes(out) == pts);
    CHECK(chunk_hashes(out) == mesh);
  }
  fs::remove_all(d);
}
