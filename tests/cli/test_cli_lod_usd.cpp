// reconstruct --lod (levels of detail per chunk) and the USD exports: every level of a bricked
// ball welds into a closed 2-manifold at several brick sizes, alone and mixed with neighbours'
// levels; the manifest's error bound holds against level 0 recomputed here; triangles fall per
// level; verify checks the levels; export --lod; .usda time samples and .usdz layout
// (tests/usd/check_usd.py); without --lod the output is unchanged.
#include <catch2/catch.hpp>

#include <cmath>
#include <nlohmann/json.hpp>

#include "attribute_particles.h"
#include "cache_helpers.h"
#include "cli_helpers.h"
#include "engine/mesh/mesh_lod.h"
#include "engine/mesh/mesh_topology.h"
#include "formats/draco_chunk.h"
#include "io/chunk_cache.h"
#include "io/verify.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

DecodedMesh decode(const ChunkCacheReader& r, const ChunkRecord& c) {
  return decode_draco_chunk(r.read_chunk_verified(c));
}

/// Chunks of frame f at the levels level_of(chunk index), concatenated and welded by position.
template <class F>
MeshReport welded_report(const ChunkCacheReader& r, const FrameRecord& f, F level_of) {
  std::vector<float> pos;
  std::vector<uint32_t> tri;
  for (size_t i = 0; i < f.chunks.size(); ++i) {
    const DecodedMesh m = decode(r, lod_chunk(f.chunks[i], level_of(i)));
    const uint32_t base = uint32_t(pos.size() / 3);
    pos.insert(pos.end(), m.positions.begin(), m.positions.end());
    for (uint32_t t : m.triangles) tri.push_back(base + t);
  }
  const WeldResult w = weld_by_position(pos, tri);
  return analyze_mesh(w.positions, w.triangles);
}

}  // namespace

TEST_CASE("lod: every level of a bricked ball welds closed, errors hold, triangles fall",
          "[lod][cli]") {
  const fs::path d = fresh_dir("lod");
  for (int bricks : {8, 16, 32}) {
    CAPTURE(bricks);
    const fs::path out = d / ("b" + std::to_string(bricks));
    const RunResult r = run_cli("reconstruct scene:ball:30000:jitter=0.3 -r 0.01 --quiet --lod 3 "
                                "--brick-cells " + std::to_string(bricks) + " -o " + out.string());
    REQUIRE(r.code == 0);
    ChunkCacheReader reader(out);
    const Manifest& man = reader.manifest();
    CHECK(man.header.parameters.at("lod") == 3);
    const FrameRecord& f = man.frames.at(0);
    REQUIRE(f.chunks.size() > 1);
    REQUIRE(frame_lod_levels(f) == 3);
    const double dx = man.header.lattice.dx;
    const double step_dx = double(f.quantization->step) / dx;

    std::vector<uint64_t> tris(4, 0);
    for (const ChunkRecord& c : f.chunks) {
      tris[0] += c.triangles;
      const BrickMesh l0 = as_brick_mesh(decode(reader, c));
      for (int level = 1; level <= 3; ++level) {
        const LodRecord& l = c.lod.at(size_t(level) - 1);
        CHECK(l.level == level);
        CHECK(l.file == lod_file_name(f.index, c.brick, level));
        tris[size_t(level)] += l.triangles;
        // The bound in the manifest (measured on the encoder's input) holds for the decoded
        // chunks, up to their quantization (each point moves up to √3/2 step: √3 in all).
        const double e =
            sampled_hausdorff(l0, as_brick_mesh(decode(reader, lod_chunk(c, level))), dx) / dx;
        CHECK(e <= l.error_dx + 2 * step_dx + 1e-9);
        CHECK(l.error_dx <= 0.5 * (1 << (level - 1)) + 1e-12);  // LodSettings::max_error_dx
        CHECK(std::isfinite(l.error_dx));
      }
    }
    CAPTURE(tris[0], tris[1], tris[2], tris[3]);
    CHECK(tris[1] < tris[0]);
    CHECK(tris[2] < tris[1]);
    CHECK(tris[3] < tris[2]);

    for (int level = 0; level <= 3; ++level) {
      CAPTURE(level);
      const MeshReport rep = welded_report(reader, f, [&](size_t) { return level; });
      CHECK(rep.closed_manifold);
      CHECK(rep.boundary_edges == 0);
      CHECK(rep.nonmanifold_edges == 0);
      CHECK(rep.nonmanifold_vertices == 0);
      CHECK(rep.euler == 2);
      CHECK(rep.triangles == tris[size_t(level)]);
    }
    // Neighbouring bricks at different levels weld too (level by brick parity and by index).
    for (int mix = 0; mix < 2; ++mix) {
      const MeshReport rep = welded_report(reader, f, [&](size_t i) {
        const Index3& b = f.chunks[i].brick;
        return mix ? int(i % 4) : int(((b[0] + b[1] + b[2]) % 2 + 2) % 2) * 3;
      });
      CHECK(rep.closed_manifold);
      CHECK(rep.euler == 2);
    }
    const VerifyReport v = verify_cache(out);
    for (const VerifyFault& x : v.faults) UNSCOPED_INFO(x.file << ": " << x.what);
    CHECK(v.ok());
    CHECK(v.lod_chunks > 3 * f.chunks.size());  // three uniform levels, then the mixes
  }
  fs::remove_all(d);
}

TEST_CASE("lod: export --lod K writes level K, verify catches a damaged level, no --lod no bytes",
          "[lod][cli]") {
  const fs::path d = fresh_dir("lod_export");
  const std::string common =
      "reconstruct scene:ball:20000:jitter=0.3 -r 0.01 --quiet --brick-cells 16 --normals area ";
  REQUIRE(run_cli(common + "--lod 2 -o " + (d / "lod").string()).code == 0);
  REQUIRE(run_cli(common + "-o " + (d / "plain").string()).code == 0);
  // Level 0 of the LOD cache is the plain cache, byte for byte; the plain manifest has no "lod".
  CHECK(chunk_hashes(d / "lod") == chunk_hashes(d / "plain"));
  CHECK(slurp(d / "plain" / "manifest.json").find("\"lod\"") == std::string::npos);

  ChunkCacheReader reader(d / "lod");
  const FrameRecord& f = reader.manifest().frames.at(0);
  uint64_t t2 = 0;
  for (const ChunkRecord& c : f.chunks) t2 += c.lod.at(1).triangles;
  REQUIRE(run_cli("export " + (d / "lod").string() + " --lod 2 -o " + (d / "l2.ply").string())
              .code == 0);
  REQUIRE(run_cli("export " + (d / "lod").string() + " -o " + (d / "l0.ply").string()).code == 0);
  REQUIRE(run_cli("export " + (d / "plain").string() + " -o " + (d / "p0.ply").string()).code == 0);
  CHECK(slurp(d / "l0.ply") == slurp(d / "p0.ply"));
  ChunkCacheReader r2(d / "lod");
  r2.select_lod(2);
  const DecodedMesh m2 = r2.load_frame_welded(f.index);
  CHECK(m2.triangle_count() == t2);
  CHECK(m2.normals.size() == m2.positions.size());
  CHECK(slurp(d / "l2.ply").size() < slurp(d / "l0.ply").size());
  const RunResult bad = run_cli("export " + (d / "plain").string() + " --lod 1 -o " +
                                (d / "x.ply").string());
  CHECK(bad.code == 1);
  CHECK(bad.err.find("has no level of detail 1") != std::string::npos);

  const RunResult ok = run_cli("verify " + (d / "lod").string());
  CHECK(ok.code == 0);
  CHECK(ok.out.find("level-of-detail chunk checks") != std::string::npos);
  {  // a level file damaged: verify names it
    const fs::path level = d / "lod" / f.chunks.at(0).lod.at(0).file;
    std::string bytes = slurp(level);
    bytes[bytes.size() / 2] ^= 0x5a;
    std::ofstream(level, std::ios::binary) << bytes;
  }
  const VerifyReport v = verify_cache(d / "lod");
  REQUIRE_FALSE(v.ok());
  CHECK(v.faults.at(0).file == f.chunks.at(0).lod.at(0).file);
  fs::remove_all(d);
}

TEST_CASE("usd: a stage with one time sample per frame, and a one-frame usdz", "[usd][cli]") {
  const fs::path d = fresh_dir("usd");
  for (int k = 0; k < 3; ++k)
    write_attribute_ball(d / ("f_" + std::to_string(k) + ".ply"), 0.05 + 0.01 * k, 0.01,
                         [](float x, float, float) { return std::array<float, 3>{x, 1, 0}; },
                         false, {0.02 * k, 0, 0});
  const fs::path cache = d / "cache";
  REQUIRE(run_cli("reconstruct " + (d / "f_{}.ply").string() + " --frames 0:2 -r 0.01 --quiet "
                  "--attributes velocity --normals area --fps 30 --up-axis z --units cm "
                  "--brick-cells 16 -o " + cache.string())
              .code == 0);
  ChunkCacheReader reader(cache);
  REQUIRE(reader.manifest().frames.size() == 3);

  const fs::path usda = d / "fluid.usda";
  RunResult r = run_cli("export " + cache.string() + " --all-frames -o " + usda.string());
  REQUIRE(r.code == 0);
  const std::string checker = std::string(SURFSTREAM_SOURCE_DIR) + "/tests/usd/check_usd.py";
  const std::string cmd = "/usr/bin/python3 " + checker + " ";
  auto check = [&](const fs::path& file) {
    const fs::path outp = d / (file.filename().string() + ".check");
    const int rc = std::system((cmd + file.string() + " > " + outp.string() + " 2>&1").c_str());
    const std::string text = slurp(outp);
    INFO(text);
    CHECK(rc == 0);
    std::vector<nlohmann::json> lines;
    std::istringstream is(text);
    for (std::string line; std::getline(is, line);)
      if (!line.empty() && line[0] == '{') lines.push_back(nlohmann::json::parse(line));
    return lines;
  };
  std::vector<nlohmann::json> lines = check(usda);
  REQUIRE(lines.size() == 4);
  for (int k = 0; k < 3; ++k) {
    const DecodedMesh m = reader.load_frame_welded(k);
    CHECK(lines[size_t(k)]["time"] == double(k));
    CHECK(lines[size_t(k)]["points"] == m.vertex_count());
    CHECK(lines[size_t(k)]["triangles"] == m.triangle_count());
    CHECK(lines[size_t(k)]["normals"] == m.vertex_count());
    CHECK(lines[size_t(k)]["velocities"] == m.vertex_count());
  }
  CHECK(lines[3]["upAxis"] == "\"Z\"");
  CHECK(lines[3]["timeCodesPerSecond"] == "30");
  CHECK(lines[3]["metersPerUnit"] == "0.01");

  const fs::path usdz = d / "frame.usdz";
  REQUIRE(run_cli("export " + cache.string() + " --frame 1 -o " + usdz.string()).code == 0);
  lines = check(usdz);
  REQUIRE(lines.size() == 2);
  const DecodedMesh m1 = reader.load_frame_welded(1);
  CHECK(lines[0]["time"].is_null());
  CHECK(lines[0]["points"] == m1.vertex_count());
  CHECK(lines[0]["triangles"] == m1.triangle_count());
  // three.js's USDLoader (node, tests/usd/package-lock.json) reads the .usdz, and the .usda's
  // first time sample, with the frames' triangle counts (it de-indexes: 3 vertices each).
  const fs::path usd_dir = fs::path(SURFSTREAM_SOURCE_DIR) / "tests" / "usd";
  if (std::system("node --version >/dev/null 2>&1") != 0) {
    WARN("SKIP three.js USDLoader: node is not installed (apt-get install nodejs npm)");
  } else if (!fs::exists(usd_dir / "node_modules" / "three" / "package.json")) {
    WARN("SKIP three.js USDLoader: not installed (npm ci --prefix tests/usd)");
  } else {
    auto three = [&](const fs::path& file) {
      const fs::path outp = d / (file.filename().string() + ".three");
      const int rc = std::system(("node " + (usd_dir / "load_usd.mjs").string() + " " +
                                  file.string() + " > " + outp.string() + " 2>&1").c_str());
      const std::string text = slurp(outp);
      INFO(text);
      CHECK(rc == 0);
      return text;
    };
    const DecodedMesh m0 = reader.load_frame_welded(0);
    const auto expect = [](const DecodedMesh& m) {
      return "total vertices " + std::to_string(3 * m.triangle_count()) + " triangles " +
             std::to_string(m.triangle_count()) + "\n";
    };
    CHECK(three(usdz).find(expect(m1)) != std::string::npos);
    CHECK(three(usda).find(expect(m0)) != std::string::npos);
  }
  // Several frames do not fit a .usdz.
  r = run_cli("export " + cache.string() + " --all-frames -o " + (d / "all.usdz").string());
  CHECK(r.code == 1);
  CHECK(r.err.find("a .usdz holds one frame") != std::string::npos);
  fs::remove_all(d);
}

TEST_CASE("lod: a crashed --lod run resumes to the same files and manifest, other --lod refused",
          "[lod][cli][resume]") {
  const fs::path d = fresh_dir("lod_resume");
  // Per-brick levels, and levels merged per 2³ bricks (--lod-region: also any thread count).
  for (const std::string regions : {"", "--lod-region 2 "}) {
    CAPTURE(regions);
    const fs::path base = d / (regions.empty() ? "bricks" : "regions");
    const std::string job = "reconstruct scene:ball:20000:jitter=0.3 -r 0.01 --quiet --brick-cells 8 "
                            "--threads 2 --lod 2 " + regions + "-o ";
    REQUIRE(run_cli(job + (base / "ref").string()).code == 0);
    const fs::path out = base / "crash";
    CHECK(run_cli_env("SURFSTREAM_CRASH_AFTER=journal:9", job + out.string()).code == 128 + 9);
    const RunResult r = run_cli(job + out.string() + " --resume");
    INFO(r.err);
    REQUIRE(r.code == 0);
    CHECK(slurp(out / "manifest.json") == slurp(base / "ref" / "manifest.json"));
    ChunkCacheReader ref(base / "ref");
    const FrameRecord& f = ref.manifest().frames.at(0);
    std::vector<std::string> files;
    for (const ChunkRecord& c : f.chunks)
      for (const LodRecord& l : c.lod) files.push_back(l.file);
    for (const RegionRecord& g : f.regions)
      for (const LodRecord& l : g.lod) files.push_back(l.file);
    CHECK(files.size() >= 2 * (regions.empty() ? f.chunks.size() : f.regions.size()));
    CHECK(regions.empty() == f.regions.empty());
    if (!regions.empty()) {
      std::string one = job;
      one.replace(one.find("--threads 2"), 11, "--threads 1");
      REQUIRE(run_cli(one + (base / "t1").string()).code == 0);
      CHECK(slurp(base / "t1" / "manifest.json") == slurp(base / "ref" / "manifest.json"));
      for (const std::string& file : files) CHECK(slurp(base / "t1" / file) == slurp(base / "ref" / file));
    }
    for (const std::string& file : files) CHECK(slurp(out / file) == slurp(base / "ref" / file));
  }
  const fs::path out = d / "bricks" / "crash";
  const RunResult other = run_cli("reconstruct scene:ball:20000:jitter=0.3 -r 0.01 --quiet "
                                  "--brick-cells 8 --threads 2 --lod 1 --resume -o " + out.string());
  CHECK(other.code == 1);
  CHECK(other.err.find("refusing to resume") != std::string::npos);
  fs::remove_all(d);
}
