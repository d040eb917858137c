// The quality recipe of issue #17 (docs/quality.md, "Default recipe": it meets the bench's
// surface targets but not the cost ones, so it is not the CLI default): `--method anisotropic
// --iso 0.4 --aniso-compensation-cap 1.15 --mesh-smoothing 24 --mesh-smoothing-method
// chebyshev`. A cap of 1 is the old output byte for byte and is not recorded; a jittered slab's
// top comes out flat (its height is a known miss, see the test); a single particle gives one
// closed sphere between r_in = 0.5 r and r_out = 2 r (checked against the particle here); a
// torus keeps genus 1 in one piece and the gap scene two pieces; bricks 8/16/17/64 ==
// monolithic and out of core == in core.
#include <catch2/catch.hpp>

#include <cmath>

#include "cache_helpers.h"
#include "cli_helpers.h"
#include "engine/mesh/mesh_topology.h"
#include "../slab_top.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

constexpr double kR = 0.01;
const std::string kRecipe = " --method anisotropic --iso 0.4 --aniso-compensation-cap 1.15 "
                            "--mesh-smoothing 24 --mesh-smoothing-method chebyshev ";

RunResult reconstruct(const std::string& args) {
  RunResult r = run_cli("reconstruct --quiet --overwrite " + args);
  INFO(r.err);
  REQUIRE(r.code == 0);
  return r;
}

void write_ply(const fs::path& path, const std::vector<std::array<double, 3>>& p) {
  std::ofstream o(path, std::ios::binary);
  o << "ply\nformat binary_little_endian 1.0\nelement vertex " << p.size()
    << "\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
  for (const auto& q : p) {
    const float f[3] = {float(q[0]), float(q[1]), float(q[2])};
    o.write(reinterpret_cast<const char*>(f), 12);
  }
}

// 24 × 24 × 4 lattice particles of spacing 2r, jitter ±0.3 r per axis (the quality bench's).
std::vector<std::array<double, 3>> jittered_slab(double& top) {
  std::vector<std::array<double, 3>> p;
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> u(-0.3 * kR, 0.3 * kR);
  top = 0;
  size_t n_top = 0;
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 24; ++j)
      for (int i = 0; i < 24; ++i) {
        p.push_back({2 * kR * i + u(rng), 2 * kR * j + u(rng), 2 * kR * k + u(rng)});
        if (k == 3) top += p.back()[2], ++n_top;
      }
  top /= double(n_top);
  return p;
}

}  // namespace

TEST_CASE("cli: --aniso-compensation-cap: 1 is the old output, others recorded, bad refused",
          "[cli][quality_recipe]") {
  fs::path d = fresh_dir("quality_recipe_cap");
  const std::string in = "scene:ball:3000:jitter=0.3 -r 0.01 --method anisotropic -o ";
  reconstruct(in + (d / "old").string());
  reconstruct(in + (d / "one").string() + " --aniso-compensation-cap 1");
  reconstruct(in + (d / "cap").string() + " --aniso-compensation-cap 1.15");
  CHECK(chunk_hashes(d / "old") == chunk_hashes(d / "one"));
  CHECK(slurp(d / "one" / "manifest.json").find("aniso_compensation_cap") == std::string::npos);
  CHECK(slurp(d / "cap" / "manifest.json").find("aniso_compensation_cap") != std::string::npos);
  CHECK(chunk_hashes(d / "cap") != chunk_hashes(d / "old"));
  for (const char* bad : {"0.5", "5"}) {
    RunResult r = run_cli("reconstruct --quiet --overwrite " + in + (d / "bad").string() +
                          " --aniso-compensation-cap " + bad);
    CHECK(r.code != 0);
    CHECK(r.err.find("--aniso-compensation-cap") != std::string::npos);
  }
  fs::remove_all(d);
}

TEST_CASE("cli: the quality recipe: a jittered slab comes out with a flat top",
          "[cli][quality_recipe]") {
  fs::path d = fresh_dir("quality_recipe_slab");
  double top = 0;
  write_ply(d / "slab.ply", jittered_slab(top));
  auto stats = [&](const std::string& args) {
    reconstruct((d / "slab.ply").string() + " -r 0.01 -o " + (d / "c").string() + args);
    const DecodedMesh m = welded(d / "c");
    CHECK(analyze_mesh(m.positions, m.triangles).closed_manifold);
    return testing::slab_top_stats(m.positions, top, kR);
  };
  const auto [mean, std] = stats(kRecipe);
  const auto [zmean, zstd] = stats(" --method zb05");
  INFO("quality recipe: mean " << mean << " r, std " << std << " r; zb05: mean " << zmean
                               << " r, std " << zstd << " r");
  CHECK(std <= 0.05);
  CHECK(std < 0.5 * zstd);
  // Known miss (docs/quality.md, "Default recipe"): a slab 4 layers (8 r) thick — no thicker
  // than the PCA radius r_i = 8 r — sinks ~0.9 r (cap 1, iso 0.5 alike: the compensation is
  // that of a half-space); the 0.15 r holds for zb05 (−0.13 r), not here. Guarded:
  CHECK(mean > -1.2);
  CHECK(mean < 0.15);
  fs::remove_all(d);
}

TEST_CASE("cli: the quality recipe: a single particle is one closed sphere in [r_in, r_out]",
          "[cli][quality_recipe]") {
  fs::path d = fresh_dir("quality_recipe_single");
  const std::vector<std::array<double, 3>> p{{0.0013, -0.0021, 0.0007}};
  write_ply(d / "one.ply", p);
  reconstruct((d / "one.ply").string() + " -r 0.01 -o " + (d / "c").string() + kRecipe);
  const DecodedMesh m = welded(d / "c");
  const MeshReport rep = analyze_mesh(m.positions, m.triangles);
  CHECK(rep.closed_manifold);
  CHECK(rep.components == 1);
  CHECK(rep.euler == 2);
  double dmin = INFINITY, dmax = 0;
  for (size_t v = 0; v < m.positions.size() / 3; ++v) {
    const double dd = std::hypot(m.positions[3 * v] - p[0][0], m.positions[3 * v + 1] - p[0][1],
                                 m.positions[3 * v + 2] - p[0][2]);
    dmin = std::min(dmin, dd), dmax = std::max(dmax, dd);
  }
  INFO("vertex distances in [" << dmin / kR << ", " << dmax / kR << "] r");
  CHECK(dmin >= 0.5 * kR);
  CHECK(dmax <= 2.0 * kR);
  fs::remove_all(d);
}

TEST_CASE("cli: the quality recipe keeps a torus of genus 1 and the gap scene in two pieces",
          "[cli][quality_recipe]") {
  fs::path d = fresh_dir("quality_recipe_topology");
  reconstruct("scene:torus:20000:jitter=0.3 -r 0.01 -o " + (d / "t").string() + kRecipe);
  const DecodedMesh t = welded(d / "t");
  const MeshReport rt = analyze_mesh(t.positions, t.triangles);
  CHECK(rt.closed_manifold);
  CHECK(rt.components == 1);
  CHECK(rt.euler == 0);
  reconstruct("scene:gap -r 0.01 -o " + (d / "g").string() + kRecipe);
  const DecodedMesh g = welded(d / "g");
  const MeshReport rg = analyze_mesh(g.positions, g.triangles);
  CHECK(rg.closed_manifold);
  CHECK(rg.components == 2);
  fs::remove_all(d);
}

TEST_CASE("cli: the quality recipe, bricks 8/16/17/64 == monolithic, out of core == in core",
          "[cli][quality_recipe][outofcore]") {
  fs::path d = fresh_dir("quality_recipe_bricks");
  const std::string common = "scene:dambreak:8000:jitter=0.3 -r 0.01 --anchor -0.4137,-0.2,-0.35 "
                             "-o " + (d / "c").string() + kRecipe;
  reconstruct(common + "--brick-cells 1024");
  const DecodedMesh ref = welded(d / "c");
  CHECK(analyze_mesh(ref.positions, ref.triangles).closed_manifold);
  for (int b : {8, 16, 17, 64}) {
    INFO("brick " << b);
    reconstruct(common + "--brick-cells " + std::to_string(b));
    const DecodedMesh m = welded(d / "c");
    CHECK((m.positions == ref.positions));
    CHECK((m.triangles == ref.triangles));
  }
  const std::string ball = "scene:ball:150000:jitter=0.3 -r 0.01 --brick-cells 32 " + kRecipe;
  reconstruct(ball + "-o " + (d / "in").string());
  reconstruct(ball + "-o " + (d / "ooc").string() + " --memory-limit 96M --stats-json " +
              (d / "ooc.json").string());
  const auto hi = chunk_hashes(d / "in");
  REQUIRE(hi.size() > 50);
  CHECK(hi == chunk_hashes(d / "ooc"));
  CHECK(slurp(d / "ooc.json").find("\"flushes\"") != std::string::npos);
  fs::remove_all(d);
}
