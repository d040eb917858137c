// --sharp-features end to end: welded chunks of bricked runs equal the one-brick run bit for
// bit and are closed 2-manifolds (alone and with mesh smoothing), verify passes, the manifest
// records the angle; a bad angle is refused with one line.
#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>

#include "cache_helpers.h"
#include "cli_helpers.h"
#include "engine/mesh/mesh_topology.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

TEST_CASE("cli: --sharp-features bricked == one brick, closed, verified", "[cli][sharp]") {
  fs::path d = fresh_dir("sharp");
  const std::string common = "reconstruct scene:dambreak:8000:jitter=0.3 -r 0.01 --quiet "
                             "--anchor -0.4137,-0.2,-0.35 --overwrite ";
  auto run = [&](const std::string& extra, const std::string& name) {
    fs::path out = d / name;
    RunResult r = run_cli(common + "-o " + out.string() + " " + extra);
    INFO(r.err);
    REQUIRE(r.code == 0);
    CHECK(run_cli("verify " + out.string()).code == 0);  // chunk counts and seams
    return welded(out);
  };
  for (const std::string opt : {std::string("--sharp-features"),
                                std::string("--sharp-features 40 --mesh-smoothing 10 "
                                            "--mesh-smoothing-method taubin --normals area"),
                                std::string("--sharp-features --sharp-gradients field")}) {
    INFO(opt);
    const DecodedMesh ref = run(opt + " --brick-cells 1024", "ref");
    const MeshReport rep = analyze_mesh(ref.positions, ref.triangles);
    INFO("boundary " << rep.boundary_edges << " nonmanifold " << rep.nonmanifold_edges << " "
                     << rep.nonmanifold_vertices);
    CHECK(rep.closed_manifold);
    CHECK(rep.volume > 0);
    auto manifest = nlohmann::json::parse(slurp(d / "ref" / "manifest.json"));
    CHECK(manifest["parameters"]["sharp_features"].get<double>() ==
          (opt.find("40") == std::string::npos ? 30.0 : 40.0));
    CHECK(manifest["parameters"].contains("sharp_gradients") ==
          (opt.find("field") != std::string::npos));
    for (int b : {8, 17}) {
      INFO("brick " << b);
      const DecodedMesh m = run(opt + " --brick-cells " + std::to_string(b), "b");
      CHECK(m.positions == ref.positions);
      CHECK(m.triangles == ref.triangles);
    }
  }
  // Without the option nothing records it (caches made before keep their hash).
  run("--brick-cells 16", "plain");
  auto manifest = nlohmann::json::parse(slurp(d / "plain" / "manifest.json"));
  CHECK_FALSE(manifest["parameters"].contains("sharp_features"));
}

TEST_CASE("cli: --sharp-features refuses a bad angle", "[cli][sharp]") {
  fs::path d = fresh_dir("sharp_bad");
  RunResult r = run_cli("reconstruct scene:ball:500 -r 0.01 --quiet -o " + (d / "c").string() +
                        " --sharp-features 200");
  CHECK(r.code != 0);
  CHECK(count_lines(r.err) == 1);
  CHECK(r.err.find("--sharp-features") != std::string::npos);
  // Analytic Hermite normals need a method that has them (zb05 does, ssp07 does not).
  for (const std::string& bad : {std::string("--method ssp07 --sharp-gradients field"),
                                 std::string("--sharp-gradients exact")}) {
    INFO(bad);
    r = run_cli("reconstruct scene:ball:500 -r 0.01 --quiet -o " + (d / "c").string() +
                " --sharp-features " + bad);
    CHECK(r.code == 1);
    CHECK(count_lines(r.err) == 1);
    CHECK(r.err.find("--sharp-gradients") != std::string::npos);
  }
}
