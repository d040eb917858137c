// --boundary end to end: a particle block resting in a box (its first layer r from the floor
// and two walls) meets the walls without a gap (contact faces within 0.05 Δx of the wall
// planes), closed, bricked == one brick; with --sharp-features the wall crease turns ≥ 80°
// across one edge; open mode drops the wall faces; a VDB slab works as a floor; bad VDB files
// and boxes give a one-line error.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>

#include "cache_helpers.h"
#include "cli_helpers.h"
#include "engine/mesh/mesh_topology.h"

#if defined(SURFSTREAM_HAVE_OPENVDB)
#include <openvdb/openvdb.h>
#include <openvdb/tools/LevelSetSphere.h>
#endif

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

constexpr double kR = 0.01, kDx = 0.5 * kR, kWall = -kR;  // walls x, y, z = −r
const std::string kBlock = "reconstruct scene:block:1000 -r 0.01 --quiet --overwrite ";
const std::string kBox = " --boundary box:-0.01,-0.01,-0.01,1,1,1 ";

struct WallStats {
  size_t wall_triangles = 0;   // all three corners within 0.05 Δx of a wall plane
  size_t facing_off_wall = 0;  // wall-facing triangles (normal within 25° of −axis) that are not
  double gap[3] = {0, 0, 0};   // (min coordinate − wall) / Δx per axis
  std::vector<double> crease;  // normal angle (degrees) across edges wall ↔ non-wall triangle
};

WallStats wall_stats(const DecodedMesh& m) {
  WallStats s;
  const size_t nt = m.triangles.size() / 3;
  auto P = [&](uint32_t v, int a) { return double(m.positions[3 * size_t(v) + size_t(a)]); };
  for (int a = 0; a < 3; ++a) {
    double lo = 1e9;
    for (size_t v = 0; v < m.positions.size() / 3; ++v) lo = std::min(lo, P(uint32_t(v), a));
    s.gap[a] = (lo - kWall) / kDx;
  }
  std::vector<std::array<double, 3>> n(nt);
  std::vector<uint8_t> wall(nt);
  for (size_t t = 0; t < nt; ++t) {
    const uint32_t* c = &m.triangles[3 * t];
    double e1[3], e2[3];
    for (int a = 0; a < 3; ++a) {
      e1[a] = P(c[1], a) - P(c[0], a);
      e2[a] = P(c[2], a) - P(c[0], a);
    }
    double x[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                   e1[0] * e2[1] - e1[1] * e2[0]};
    const double len = std::sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    for (int a = 0; a < 3; ++a) n[t][size_t(a)] = x[a] / len;
    for (int a = 0; a < 3; ++a) {
      bool all = true;
      for (int q = 0; q < 3; ++q) all &= std::fabs(P(c[q], a) - kWall) < 0.05 * kDx;
      wall[t] |= all;
      // A face that looks at a wall and lies within a cell of it must lie on it.
      bool near = true;
      for (int q = 0; q < 3; ++q) near &= P(c[q], a) - kWall < kDx;
      if (near && -n[t][size_t(a)] > std::cos(25.0 * M_PI / 180.0) && !all) ++s.facing_off_wall;
    }
    s.wall_triangles += wall[t];
  }
  std::map<std::pair<uint32_t, uint32_t>, std::vector<size_t>> edges;
  for (size_t t = 0; t < nt; ++t)
    for (int q = 0; q < 3; ++q) {
      uint32_t a = m.triangles[3 * t + size_t(q)], b = m.triangles[3 * t + size_t((q + 1) % 3)];
      edges[{std::min(a, b), std::max(a, b)}].push_back(t);
    }
  for (const auto& [e, ts] : edges)
    if (ts.size() == 2 && wall[ts[0]] != wall[ts[1]]) {
      const auto &a = n[ts[0]], &b = n[ts[1]];
      const double d = std::clamp(a[0] * b[0] + a[1] * b[1] + a[2] * b[2], -1.0, 1.0);
      s.crease.push_back(std::acos(d) * 180.0 / M_PI);
    }
  std::sort(s.crease.begin(), s.crease.end());
  return s;
}

DecodedMesh run_block(const fs::path& d, const std::string& extra) {
  RunResult r = run_cli(kBlock + "-o " + (d / "c").string() + " " + extra);
  INFO(r.err);
  REQUIRE(r.code == 0);
  return welded(d / "c");
}

// A closed mesh of positive volume lying on the three walls (gap < 0.05 Δx); its wall stats.
WallStats closed_on_the_walls(const DecodedMesh& m) {
  const MeshReport rep = analyze_mesh(m.positions, m.triangles);
  CHECK(rep.closed_manifold);
  CHECK(rep.volume > 0);
  const WallStats s = wall_stats(m);
  for (int a = 0; a < 3; ++a) {
    CHECK(s.gap[a] >= 0.0);
    CHECK(s.gap[a] < 0.05);
  }
  return s;
}

}  // namespace

TEST_CASE("cli: --boundary box: no gap, closed, sharp crease, bricked == one brick",
          "[cli][boundary]") {
  fs::path d = fresh_dir("boundary");
  const WallStats before = wall_stats(run_block(d, "--brick-cells 16"));
  for (int a = 0; a < 3; ++a) CHECK(before.gap[a] > 0.2);  // the gap the walls close

  for (const std::string& sharp : {std::string(""), std::string("--sharp-features")}) {
    INFO("options: " << sharp);
    const DecodedMesh ref = run_block(d, kBox + sharp + " --brick-cells 1024");
    const WallStats s = closed_on_the_walls(ref);
    CHECK(s.wall_triangles > 1000);
    CHECK(s.facing_off_wall == 0);
    REQUIRE(s.crease.size() > 50);
    const double p10 = s.crease[s.crease.size() / 10], median = s.crease[s.crease.size() / 2];
    INFO("crease angle p10 " << p10 << " median " << median);
    if (sharp.empty()) {
      CHECK(median < 60.0);  // marching cubes chamfers the contact crease
    } else {
      CHECK(p10 >= 80.0);
      CHECK(median >= 85.0);
    }
    for (int b : {8, 17}) {
      INFO("brick " << b);
      const DecodedMesh m = run_block(d, kBox + sharp + " --brick-cells " + std::to_string(b));
      CHECK(m.positions == ref.positions);
      CHECK(m.triangles == ref.triangles);
    }
    RunResult v = run_cli("verify " + (d / "c").string());
    CHECK(v.code == 0);
  }
  // Open mode: the faces on the walls are gone, the rest is unchanged in count.
  const DecodedMesh open = run_block(d, kBox + "--sharp-features --boundary-mode open");
  const MeshReport rep = analyze_mesh(open.positions, open.triangles);
  CHECK_FALSE(rep.closed_manifold);
  CHECK(rep.boundary_edges > 0);
  CHECK(wall_stats(open).wall_triangles == 0);
}

TEST_CASE("cli: --boundary refuses bad boxes and bad VDB files with one line",
          "[cli][boundary]") {
  fs::path d = fresh_dir("boundary_bad");
  const fs::path bad = d / "bad.vdb";
  { std::ofstream(bad) << "not a vdb file\n"; }
  for (const std::string& opt :
       {std::string("--boundary box:1,2"), std::string("--boundary box:0,0,0,1,-1,1"),
        std::string("--boundary sphere:1"), "--boundary-vdb " + bad.string(),
        "--boundary-vdb " + (d / "missing.vdb").string(), std::string("--boundary-mode half")}) {
    INFO(opt);
    RunResult r = run_cli(kBlock + "-o " + (d / "c").string() + " " + opt);
    CHECK(r.code != 0);
    CHECK(count_lines(r.err) == 1);
  }
#if defined(SURFSTREAM_HAVE_OPENVDB)
  openvdb::initialize();
  // A fog volume is not a level set.
  auto fog = openvdb::FloatGrid::create(0.0f);
  fog->setGridClass(openvdb::GRID_FOG_VOLUME);
  fog->tree().setValue(openvdb::Coord(0, 0, 0), 1.0f);
  const fs::path fog_path = d / "fog.vdb";
  openvdb::io::File(fog_path.string()).write({fog});
  RunResult r = run_cli(kBlock + "-o " + (d / "c").string() + " --boundary-vdb " + fog_path.string());
  CHECK(r.code != 0);
  CHECK(count_lines(r.err) == 1);
  CHECK(r.err.find("not a level set") != std::string::npos);
#endif
}

#if defined(SURFSTREAM_HAVE_OPENVDB)
TEST_CASE("cli: --boundary-vdb: a level-set sphere obstacle cuts the block", "[cli][boundary]") {
  fs::path d = fresh_dir("boundary_vdb");
  openvdb::initialize();
  // A solid ball of radius 5 r centred on the block's corner: the block loses that corner.
  auto ball = openvdb::tools::createLevelSetSphere<openvdb::FloatGrid>(
      float(5 * kR), openvdb::Vec3f(0.f, 0.f, 0.f), float(kDx / 2), 3.0f);
  const fs::path path = d / "ball.vdb";
  openvdb::io::File(path.string()).write({ball});
  const DecodedMesh ref = run_block(d, "--boundary-vdb " + path.string() + " --brick-cells 1024");
  const MeshReport rep = analyze_mesh(ref.positions, ref.triangles);
  CHECK(rep.closed_manifold);
  // No vertex inside the ball (beyond the sampling error of a half-voxel level set).
  double inside = 0;
  for (size_t v = 0; v < ref.positions.size() / 3; ++v) {
    const double x = ref.positions[3 * v], y = ref.positions[3 * v + 1], z = ref.positions[3 * v + 2];
    inside = std::max(inside, 5 * kR - std::sqrt(x * x + y * y + z * z));
  }
  CHECK(inside < 0.1 * kDx);
  const DecodedMesh b8 = run_block(d, "--boundary-vdb " + path.string() + " --brick-cells 8");
  CHECK(b8.positions == ref.positions);
  CHECK(b8.triangles == ref.triangles);
}
#endif

// Every normal mode on a wall: the surface there is the wall, so the stored normal is the wall's
// (out of the fluid: −axis for the walls at −r), not the gradient of the field extended into it.
TEST_CASE("cli: --boundary: wall vertices carry the wall's normal in every normal mode",
          "[cli][boundary]") {
  fs::path d = fresh_dir("boundary_normals");
  for (const std::string mode : {"grid", "sph"}) {
    INFO("--normals " << mode);
    const DecodedMesh m = run_block(d, kBox + "--normals " + mode);
    REQUIRE(m.normals.size() == m.positions.size());
    size_t wall = 0, off = 0;
    double worst = 1.0;
    for (size_t v = 0; v < m.vertex_count(); ++v)
      for (int a = 0; a < 3; ++a) {
        // On one wall only and a cell away from the others (crease vertices excepted).
        if (std::fabs(m.positions[3 * v + size_t(a)] - kWall) > 0.05 * kDx) continue;
        bool crease = false;
        for (int b = 0; b < 3; ++b)
          crease |= b != a && m.positions[3 * v + size_t(b)] - kWall < kDx;
        if (crease) continue;
        ++wall;
        const double dot = -m.normals[3 * v + size_t(a)];
        worst = std::min(worst, dot);
        off += dot < 0.9999;
      }
    INFO("wall vertices " << wall << ", worst cos " << worst);
    CHECK(wall > 500);
    CHECK(off == 0);
  }
  // (Before the fix: grid normals of the extended field reached cos −1 on the walls, sph 0.81.)
}

#if defined(SURFSTREAM_HAVE_OPENVDB)
// --field-vdb writes the field as meshed: inside the solid it is outside the liquid, where the
// extension stage left the fluid's (negative) values for the cut to remove.
TEST_CASE("cli: --boundary with --field-vdb writes the cut field", "[cli][boundary][field_vdb]") {
  fs::path d = fresh_dir("boundary_fieldvdb");
  const fs::path vdb = d / "f.vdb";
  const DecodedMesh m = run_block(d, kBox + "--field-vdb " + vdb.string());
  openvdb::initialize();
  openvdb::io::File f(vdb.string());
  f.open();
  auto g = openvdb::gridPtrCast<openvdb::FloatGrid>(f.readGrid("surface"));
  f.close();
  REQUIRE(g);
  // Every active voxel in the solid (more than half a cell beyond a wall) reads outside.
  size_t solid = 0, wrong = 0, liquid = 0;
  for (auto it = g->cbeginValueOn(); it; ++it) {
    const openvdb::Vec3d w = g->indexToWorld(it.getCoord());
    const bool in_solid = w.x() < kWall - 0.5 * kDx || w.y() < kWall - 0.5 * kDx ||
                          w.z() < kWall - 0.5 * kDx;
    if (in_solid) {
      ++solid;
      wrong += *it <= 0.0f;
    } else {
      liquid += *it < 0.0f;
    }
  }
  INFO("solid voxels " << solid << ", inside-valued " << wrong);
  CHECK(solid > 100);
  CHECK(liquid > 100);
  CHECK(wrong == 0);
  CHECK(m.vertex_count() > 0);
}
#endif

// The options with every field method, with mesh smoothing and through a crash and --resume.
TEST_CASE("cli: --boundary --sharp-features with every method, smoothing and resume",
          "[cli][boundary][sharp]") {
  fs::path d = fresh_dir("boundary_methods");
  const std::string both = kBox + "--sharp-features ";
  for (const std::string& opt :
       {std::string("--method ssp07"), std::string("--sharp-gradients field"),
        std::string("--method sph"),
        std::string("--method anisotropic"), std::string("--method apkg07"),
        std::string("--mesh-smoothing 10 --mesh-smoothing-method taubin"),
        std::string("--method sph --mesh-smoothing 10 --mesh-smoothing-method weighted")}) {
    INFO(opt);
    const DecodedMesh ref = run_block(d, both + opt + " --brick-cells 1024");
    const WallStats s = closed_on_the_walls(ref);
    CHECK(s.wall_triangles > 500);
    REQUIRE(s.crease.size() > 50);
    const double p10 = s.crease[s.crease.size() / 10], median = s.crease[s.crease.size() / 2];
    INFO("crease p10 " << p10 << " median " << median);
    CHECK(median >= 85.0);
    // anisotropic and apkg07 round the block's rim within the 2 r the extension reads from (p10
    // 63 / 61 degrees, median 88 / 90): the crease is sharp, the field's own surface bends.
    const bool rounds_rim = opt.find("anisotropic") != std::string::npos ||
                            opt.find("apkg07") != std::string::npos;
    CHECK(p10 >= (rounds_rim ? 55.0 : 80.0));
    const DecodedMesh b8 = run_block(d, both + opt + " --brick-cells 8");
    CHECK(b8.positions == ref.positions);
    CHECK(b8.triangles == ref.triangles);
  }
  // A crash after 5 chunks, then --resume: the same chunks as the uninterrupted run.
  const std::string job = kBlock + both + "--method sph --brick-cells 8 -o ";
  REQUIRE(run_cli(job + (d / "ref").string()).code == 0);
  const auto ref = chunk_hashes(d / "ref");
  REQUIRE(ref.size() > 10);
  CHECK(run_cli_env("SURFSTREAM_CRASH_AFTER=chunks:5", job + (d / "crash").string()).code ==
        128 + 9);
  RunResult r = run_cli(job + (d / "crash").string() + " --resume");
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(chunk_hashes(d / "crash") == ref);
  CHECK(run_cli("verify " + (d / "crash").string()).code == 0);
}

// Out of core: the smallest workable memory limit spills the bins; the chunks are
// the in-core run's, byte for byte (the boundary's node stage and the cut mesher read only the
// gathered particles and the solid, which do not depend on spilling).
TEST_CASE("cli: --boundary --sharp-features out of core equals in core",
          "[cli][boundary][outofcore]") {
  fs::path d = fresh_dir("boundary_ooc");
  const std::string job = "reconstruct scene:block:64000 -r 0.01 --quiet --overwrite " + kBox +
                          "--sharp-features --brick-cells 16 ";
  RunResult a = run_cli(job + "-o " + (d / "in").string() + " --stats-json " +
                        (d / "in.json").string());
  INFO(a.err);
  REQUIRE(a.code == 0);
  const auto in = nlohmann::json::parse(slurp(d / "in.json"));
  // The smallest workable limit leaves (almost) nothing for resident bins: they spill.
  RunResult b = run_at_smallest_limit(job + "-o " + (d / "ooc").string(),
                                      " --stats-json " + (d / "ooc.json").string());
  INFO(b.err);
  REQUIRE(b.code == 0);
  const auto h = chunk_hashes(d / "in");
  REQUIRE(h.size() > 10);
  CHECK(h == chunk_hashes(d / "ooc"));
  CHECK(run_cli("verify " + (d / "ooc").string()).code == 0);
  // The limited run spilled, the other did not.
  const auto ooc = nlohmann::json::parse(slurp(d / "ooc.json"));
  CHECK(ooc["frames"][0]["spill"]["flushes"].get<int>() > 0);
  CHECK(in["frames"][0]["spill"]["flushes"] == 0);
  fs::remove_all(d);
}
