// --method apkg07 end to end through the cache: bricked == monolithic after decoding and
// welding, closed meshes; the id carry changes frame 2 deterministically (bricked ==
// monolithic for frame 2); out of core the carry is off (stats + stderr) and the output equals
// the in-core output without the carry, chunk for chunk.
#include <catch2/catch.hpp>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <set>

#include "cache_helpers.h"
#include "cli_helpers.h"
#include "engine/mesh/mesh_topology.h"
#include "io/chunk_cache.h"

using namespace surfstream;
using namespace surfstream::testing;

namespace {
// Two runs that quantize on different grid boxes (a sequence keeps its first frame's box)
// decode with Draco's float arithmetic on different origins (the Δx/80 step is not a power of
// two): the same grid points up to float rounding, except that a coordinate within float
// rounding of a half step may land on the neighbouring grid value (rarely). Compared as sets of
// grid indices, ≥ 99 % shared.
bool same_grid_points(const std::vector<float>& a, const std::vector<float>& b, double step) {
  if (a.size() != b.size()) return false;
  auto cells = [&](const std::vector<float>& p) {
    std::set<std::array<int64_t, 3>> s;
    for (size_t i = 0; i + 2 < p.size(); i += 3)
      s.insert({std::llround(p[i] / step), std::llround(p[i + 1] / step),
                std::llround(p[i + 2] / step)});
    return s;
  };
  const auto sa = cells(a), sb = cells(b);
  size_t common = 0;
  for (const auto& c : sa) common += sb.count(c);
  return common * 100 >= sa.size() * 99;
}
}  // namespace
namespace fs = std::filesystem;

namespace {

// Two frames of a jittered lattice ball with ids (binary little-endian PLY); frame 1 moved.
void write_frames(const fs::path& dir, int n_side, double spacing) {
  std::mt19937_64 rng(31);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<std::array<float, 3>> p;
  const double rad = 0.5 * n_side * spacing;
  for (int k = -n_side; k <= n_side; ++k)
    for (int j = -n_side; j <= n_side; ++j)
      for (int i = -n_side; i <= n_side; ++i) {
        const double x = i * spacing, y = j * spacing, z = k * spacing;
        if (x * x + y * y + z * z > rad * rad) continue;
        p.push_back({float(x + 0.25 * spacing * u(rng)), float(y + 0.25 * spacing * u(rng)),
                     float(z + 0.25 * spacing * u(rng))});
      }
  for (int f = 0; f < 2; ++f) {
    std::ofstream o(dir / ("f_" + std::to_string(f) + ".ply"), std::ios::binary);
    o << "ply\nformat binary_little_endian 1.0\nelement vertex " << p.size()
      << "\nproperty float x\nproperty float y\nproperty float z\nproperty int id\nend_header\n";
    for (size_t i = 0; i < p.size(); ++i) {
      std::array<float, 3> q = p[i];
      if (f == 1)
        for (float& c : q) c += float(0.12 * spacing * u(rng) + 0.05 * spacing);
      const int32_t id = int32_t(i);
      o.write(reinterpret_cast<const char*>(q.data()), 12);
      o.write(reinterpret_cast<const char*>(&id), 4);
    }
  }
}

void require_closed(const DecodedMesh& m) {
  MeshReport rep = analyze_mesh(m.positions, m.triangles);
  REQUIRE(rep.triangles > 0);
  CHECK(rep.closed_manifold);
  CHECK(rep.volume > 0);
}

}  // namespace

TEST_CASE("cli: apkg07 sequence with ids: bricked == monolithic, the carry changes frame 1",
          "[cli][apkg07]") {
  fs::path d = fresh_dir("apkg");
  write_frames(d, 7, 0.02);  // r = 0.01: spacing 2r
  const std::string common = "reconstruct " + (d / "f_{}.ply").string() +
                             " -r 0.01 --method apkg07 --quiet ";
  auto run = [&](const std::string& name, const std::string& extra) {
    RunResult r = run_cli(common + "-o " + (d / name).string() + " --stats-json " +
                          (d / (name + ".json")).string() + " " + extra);
    INFO(r.err);
    REQUIRE(r.code == 0);
    return nlohmann::json::parse(slurp(d / (name + ".json")));
  };
  auto mono = run("mono", "--frames 0:1 --brick-cells 1024 --threads 1");
  CHECK(mono["frames"][0]["apkg07_carry"] == "on: first frame");
  CHECK(mono["frames"][1]["apkg07_carry"] == "on");
  CHECK_FALSE(fs::exists(d / "mono.surfstream-work"));  // removed on success (two stores)
  const DecodedMesh m0 = welded(d / "mono", 0), m1 = welded(d / "mono", 1);
  require_closed(m0);
  require_closed(m1);
  for (int b : {8, 17}) {
    INFO("brick " << b);
    run("b", "--frames 0:1 --brick-cells " + std::to_string(b));
    CHECK(welded(d / "b", 0).positions == m0.positions);
    CHECK(welded(d / "b", 1).positions == m1.positions);
    CHECK(welded(d / "b", 1).triangles == m1.triangles);
    fs::remove_all(d / "b");
  }
  // Frame 1 alone (no carry) differs; --apkg-no-carry on the sequence gives that result.
  auto alone = run("alone", "--frames 1:1 --brick-cells 1024");
  CHECK(alone["frames"][0]["apkg07_carry"] == "on: first frame");
  const DecodedMesh a1 = welded(d / "alone", 1);
  CHECK(a1.positions != m1.positions);
  run("nc", "--frames 0:1 --brick-cells 1024 --apkg-no-carry");
  const double step = ChunkCacheReader(d / "nc").manifest().frames.at(1).quantization->step;
  CHECK(same_grid_points(welded(d / "nc", 1).positions, a1.positions, step));
  CHECK(welded(d / "nc", 0).positions == m0.positions);
  fs::remove_all(d);
}

TEST_CASE("cli: apkg07 out of core equals in core, with the carry off there and reported",
          "[cli][apkg07][outofcore]") {
  fs::path d = fresh_dir("apkg_ooc");
  write_frames(d, 52, 0.02);  // ~74k particles: bins ~2 MB, above the limit's rounding slack
  const std::string common = "reconstruct " + (d / "f_{}.ply").string() +
                             " -r 0.01 --method apkg07 --apkg-sweeps 1 --apkg-d-cap 2 "
                             "--kernel-radius 3 --cell-size 1 --frames 0:1 ";
  // The smallest workable limit leaves (almost) nothing for resident bins: they spill.
  std::string limit = "49M";
  RunResult r;
  for (int i = 0; i < 6; ++i) {
    r = run_cli(common + "--quiet -o " + (d / "probe").string() + " --memory-limit " + limit);
    const size_t at = r.err.find("smallest workable limit is ");
    if (r.code == 0 || at == std::string::npos) break;
    limit = r.err.substr(at + 27, r.err.find(' ', at + 27) - at - 27);
    fs::remove_all(d / "probe");
  }
  INFO(r.err);
  REQUIRE(r.code == 0);
  RunResult in = run_cli(common + "--quiet --apkg-no-carry -o " + (d / "in").string() +
                         " --stats-json " + (d / "in.json").string());
  REQUIRE(in.code == 0);
  RunResult ooc = run_cli(common + "-o " + (d / "ooc").string() + " --memory-limit " + limit +
                          " --stats-json " + (d / "ooc.json").string());
  INFO(ooc.err);
  REQUIRE(ooc.code == 0);
  auto js = nlohmann::json::parse(slurp(d / "ooc.json"));
  CHECK(js["frames"][0]["spill"]["flushes"].get<int>() > 0);
  CHECK(js["frames"][0]["apkg07_carry"] == "off: out of core");
  CHECK(js["frames"][1]["apkg07_carry"] == "off: out of core");
  CHECK(ooc.err.find("apkg07 distance carry is off") != std::string::npos);
  for (int f : {0, 1}) {
    auto h = chunk_hashes(d / "in", f);
    REQUIRE(h.size() > 4);
    CHECK(h == chunk_hashes(d / "ooc", f));
  }
  fs::remove_all(d);
}

// Issue #18 part 3: on the shared dam break (frames 32–36, coarse cells to stay quick) the
// area jerk mean |A(t+1) − 2A(t) + A(t−1)| / A(t) with the carry must not exceed the no-carry
// run's. (Before the fix the carry initialised the sweeps and drifted: 5.2 % against 0.86 %
// here, 2.9 % against 0.63 % on 32–39 at cell 0.5 r; now 0.69 % here.)
TEST_CASE("cli: apkg07 with the carry on the shared dam break: area jerk <= no carry",
          "[cli][apkg07][data]") {
  const fs::path frames = data_dir() / "sph" / "dambreak";
  for (int f = 32; f <= 36; ++f)
    if (!fs::exists(frames / ("frame_0" + std::to_string(f) + ".bgeo"))) {
      WARN("SKIP: shared dam break frames 32-36 not found under " << frames.string());
      return;
    }
  fs::path d = fresh_dir("apkg_jerk");
  auto jerk = [&](const std::string& name, const std::string& extra) {
    RunResult r = run_cli("reconstruct " + (frames / "frame_{:03}.bgeo").string() +
                          " --frames 32:36 -r 0.009 --cell-size 1 --method apkg07 --quiet -o " +
                          (d / name).string() + " " + extra);
    INFO(r.err);
    REQUIRE(r.code == 0);
    std::vector<double> area;
    for (int64_t f = 32; f <= 36; ++f) {
      const DecodedMesh m = welded(d / name, f);
      double a = 0.0;
      for (size_t t = 0; t < m.triangle_count(); ++t) {
        const float* p[3];
        for (int k = 0; k < 3; ++k) p[k] = &m.positions[3 * size_t(m.triangles[3 * t + k])];
        const double u[3] = {p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]};
        const double v[3] = {p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]};
        const double c[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                             u[0] * v[1] - u[1] * v[0]};
        a += 0.5 * std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
      }
      REQUIRE(a > 0.0);
      area.push_back(a);
    }
    double j = 0.0;
    for (size_t t = 1; t + 1 < area.size(); ++t)
      j += std::abs(area[t + 1] - 2.0 * area[t] + area[t - 1]) / area[t];
    return j / double(area.size() - 2);
  };
  const double carried = jerk("carry", ""), cold = jerk("cold", "--apkg-no-carry");
  INFO("area jerk with the carry " << 100 * carried << " %, without " << 100 * cold << " %");
  CHECK(carried <= cold);
  fs::remove_all(d);
}
