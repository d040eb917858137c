// --mesh-smoothing end to end: decoded, welded chunks of bricked runs equal the one-brick run bit
// for bit and are closed 2-manifolds, for every method; bad settings are refused.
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

void require_closed_manifold(const DecodedMesh& m) {
  MeshReport rep = analyze_mesh(m.positions, m.triangles);
  INFO("boundary " << rep.boundary_edges << " nonmanifold edges " << rep.nonmanifold_edges
                   << " nonmanifold vertices " << rep.nonmanifold_vertices);
  REQUIRE(rep.triangles > 0);
  CHECK(rep.closed_manifold);
  CHECK(rep.volume > 0);
}

struct SmoothCase {
  std::string method;
  int iterations;
  std::vector<int> bricks;
};

// One-brick (monolithic) run per case, then each brick size; decoded welded meshes compared.
void check_bricked_equals_monolithic(const std::string& name, const std::vector<SmoothCase>& cases) {
  fs::path d = fresh_dir(name);
  const std::string common = "reconstruct scene:dambreak:8000:jitter=0.3 -r 0.01 --quiet "
                             "--anchor -0.4137,-0.2,-0.35 --overwrite ";
  auto run = [&](const std::string& extra) {
    fs::path out = d / "cache";
    RunResult r = run_cli(common + "-o " + out.string() + " --stats-json " +
                          (d / "stats.json").string() + " " + extra);
    INFO(r.err);
    REQUIRE(r.code == 0);
    return welded(out);
  };
  for (const SmoothCase& c : cases) {
    const std::string opt = "--mesh-smoothing " + std::to_string(c.iterations) +
                            " --mesh-smoothing-method " + c.method;
    INFO(opt);
    const DecodedMesh ref = run(opt + " --brick-cells 1024");
    require_closed_manifold(ref);
    for (int b : c.bricks) {
      INFO("brick " << b);
      const DecodedMesh m = run(opt + " --brick-cells " + std::to_string(b));
      CHECK(m.positions == ref.positions);
      CHECK(m.triangles == ref.triangles);
      auto stats = nlohmann::json::parse(slurp(d / "stats.json"));
      const auto& ms = stats["frames"][0]["mesh_smoothing"];
      CHECK(ms["iterations"] == c.iterations);
      CHECK(ms["raw_store_bytes"].get<uint64_t>() > 0);
    }
  }
  fs::remove_all(d);
}

}  // namespace

TEST_CASE("cli: taubin mesh smoothing, bricks 8/16/17 == monolithic bit for bit, closed",
          "[cli][meshsmooth]") {
  check_bricked_equals_monolithic("meshsmooth_taubin", {{"taubin", 3, {8, 16, 17}}});
}

TEST_CASE("cli: weighted and laplacian mesh smoothing, small bricks == monolithic",
          "[cli][meshsmooth]") {
  check_bricked_equals_monolithic("meshsmooth_small",
                                  {{"weighted", 2, {8}}, {"laplacian", 3, {17}}});
}

TEST_CASE("cli: 25 mesh smoothing iterations, 64-cell bricks == monolithic bit for bit",
          "[cli][meshsmooth]") {
  check_bricked_equals_monolithic(
      "meshsmooth_25", {{"weighted", 25, {64}}, {"laplacian", 25, {64}}, {"taubin", 25, {64}}});
}

TEST_CASE("cli: sph normals with taubin smoothing, bricks 16 == monolithic, normals too",
          "[cli][meshsmooth][normals]") {
  fs::path d = fresh_dir("meshsmooth_sph_normals");
  const std::string common = "reconstruct scene:dambreak:8000:jitter=0.3 -r 0.01 --quiet "
                             "--anchor -0.4137,-0.2,-0.35 --overwrite --normals sph "
                             "--mesh-smoothing 3 --mesh-smoothing-method taubin ";
  auto run = [&](int b) {
    fs::path out = d / ("b" + std::to_string(b));
    RunResult r = run_cli(common + "-o " + out.string() + " --brick-cells " + std::to_string(b));
    INFO(r.err);
    REQUIRE(r.code == 0);
    return welded(out);
  };
  const DecodedMesh ref = run(1024);
  require_closed_manifold(ref);
  REQUIRE(ref.normals.size() == ref.positions.size());
  const DecodedMesh m = run(16);
  CHECK(m.positions == ref.positions);
  CHECK(m.triangles == ref.triangles);
  CHECK(m.normals == ref.normals);
  // Unit, outward on average (the normals point away from the fluid's centroid mostly).
  double out = 0;
  std::array<double, 3> c{0, 0, 0};
  const size_t nv = ref.positions.size() / 3;
  for (size_t v = 0; v < nv; ++v)
    for (int a = 0; a < 3; ++a) c[a] += ref.positions[3 * v + a] / double(nv);
  for (size_t v = 0; v < nv; ++v) {
    double dot = 0;
    for (int a = 0; a < 3; ++a) dot += (ref.positions[3 * v + a] - c[a]) * ref.normals[3 * v + a];
    out += dot > 0 ? 1 : 0;
  }
  CHECK(out > 0.7 * double(nv));
  fs::remove_all(d);
}

TEST_CASE("cli: bad mesh smoothing settings are refused", "[cli][meshsmooth]") {
  fs::path d = fresh_dir("meshsmooth_bad");
  const std::string common = "reconstruct scene:dambreak:1000 -r 0.01 --quiet -o " +
                             (d / "x").string();
  RunResult a = run_cli(common + " --mesh-smoothing 3 --mesh-smoothing-method cotan");
  CHECK(a.code == 1);
  CHECK(a.err.find("--mesh-smoothing-method") != std::string::npos);
  RunResult b = run_cli(common + " --mesh-smoothing -1");
  CHECK(b.code == 1);
  CHECK(b.err.find("--mesh-smoothing") != std::string::npos);
  fs::remove_all(d);
}

TEST_CASE("cli: area normals and normal smoothing, bricks 16 == monolithic, verify passes",
          "[cli][meshsmooth][normals]") {
  fs::path d = fresh_dir("meshsmooth_area_normals");
  const std::string common = "reconstruct scene:dambreak:8000:jitter=0.3 -r 0.01 --quiet "
                             "--anchor -0.4137,-0.2,-0.35 --overwrite --normals area ";
  for (const std::string opt : {"", "--normal-smoothing 2",
                                "--mesh-smoothing 3 --mesh-smoothing-method weighted "
                                "--normal-smoothing 1"}) {
    INFO(opt);
    auto run = [&](int b) {
      fs::path out = d / ("b" + std::to_string(b));
      RunResult r = run_cli(common + opt + " -o " + out.string() + " --brick-cells " +
                            std::to_string(b) + " --stats-json " + (d / "s.json").string());
      INFO(r.err);
      REQUIRE(r.code == 0);
      RunResult v = run_cli("verify " + out.string());
      INFO(v.out << v.err);
      CHECK(v.code == 0);
      return welded(out);
    };
    const DecodedMesh ref = run(1024);
    require_closed_manifold(ref);
    REQUIRE(ref.normals.size() == ref.positions.size());
    const DecodedMesh m = run(16);
    auto stats = nlohmann::json::parse(slurp(d / "s.json"));
    CHECK(stats["frames"][0]["mesh_smoothing"]["area_normals"] == true);
    CHECK(m.positions == ref.positions);
    CHECK(m.triangles == ref.triangles);
    CHECK(m.normals == ref.normals);
  }
  // Normal smoothing needs a normal source; ranges are checked.
  RunResult a = run_cli("reconstruct scene:dambreak:1000 -r 0.01 --quiet -o " +
                        (d / "x").string() + " --normal-smoothing 2");
  CHECK(a.code == 1);
  CHECK(a.err.find("--normal-smoothing needs --normals") != std::string::npos);
  RunResult b = run_cli("reconstruct scene:dambreak:1000 -r 0.01 --quiet -o " +
                        (d / "y").string() + " --normals grid --normal-smoothing -1");
  CHECK(b.code == 1);
  CHECK(b.err.find("--normal-smoothing") != std::string::npos);
  fs::remove_all(d);
}
