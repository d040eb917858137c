// test_vdb_points.cpp — the OpenVDB PointDataGrid reader. The only test TU with OpenVDB headers: it writes
// small PointDataGrid files with createPointDataGrid and reads them back through dispatch.
#include "formats/vdb_points_reader.h"
#include "io/input.h"
#include "tests/formats/readers2_fixtures.h"

#if defined(SURFSTREAM_HAVE_OPENVDB)
#include <openvdb/openvdb.h>
#include <openvdb/points/PointAttribute.h>
#include <openvdb/points/PointConversion.h>
#include <openvdb/points/PointDataGrid.h>
#include <openvdb/tools/PointIndexGrid.h>

#include <openvdb/tools/Interpolation.h>

#include <cmath>
#include <cstring>
#include <algorithm>
#include <map>
#include <tuple>
#include <mutex>

#include "engine/fields/field_factory.h"
#include "engine/particle_bins.h"
#include "engine/pipeline/brick_pipeline.h"
#include "engine/scenes.h"
#include "tests/cli/cli_helpers.h"

using namespace readers2;

namespace {

namespace vp = openvdb::points;

// Writes the reference particles as a PointDataGrid "points" (P voxel-relative, NullCodec) with int32 id,
// vec3s v and float density; optionally an extra FloatGrid first.
void write_vdb(const std::string& path, const Ref& r, double voxel, bool with_attrs, bool float_grid_first) {
  openvdb::initialize();
  std::vector<openvdb::Vec3f> pos;
  std::vector<int32_t> ids;
  std::vector<openvdb::Vec3f> vel;
  std::vector<float> den;
  for (size_t i = 0; i < r.size(); ++i) {
    pos.emplace_back(r.x[i], r.y[i], r.z[i]);
    ids.push_back(r.id[i]);
    vel.emplace_back(r.vx[i], r.vy[i], r.vz[i]);
    den.push_back(r.density[i]);
  }
  vp::PointAttributeVector<openvdb::Vec3f> pw(pos);
  auto xf = openvdb::math::Transform::createLinearTransform(voxel);
  auto index = openvdb::tools::createPointIndexGrid<openvdb::tools::PointIndexGrid>(pw, *xf);
  auto grid = vp::createPointDataGrid<vp::NullCodec, vp::PointDataGrid>(*index, pw, *xf);
  grid->setName("points");
  if (with_attrs) {
    using IdxTree = openvdb::tools::PointIndexTree;
    vp::appendAttribute<int32_t>(grid->tree(), "id");
    vp::populateAttribute<vp::PointDataTree, IdxTree, vp::PointAttributeVector<int32_t>>(
        grid->tree(), index->tree(), "id", vp::PointAttributeVector<int32_t>(ids));
    vp::appendAttribute<openvdb::Vec3f>(grid->tree(), "v");
    vp::populateAttribute<vp::PointDataTree, IdxTree, vp::PointAttributeVector<openvdb::Vec3f>>(
        grid->tree(), index->tree(), "v", vp::PointAttributeVector<openvdb::Vec3f>(vel));
    vp::appendAttribute<float>(grid->tree(), "density");
    vp::populateAttribute<vp::PointDataTree, IdxTree, vp::PointAttributeVector<float>>(
        grid->tree(), index->tree(), "density", vp::PointAttributeVector<float>(den));
  }
  openvdb::GridPtrVec grids;
  if (float_grid_first) {
    auto f = openvdb::FloatGrid::create(0.f);
    f->setName("sdf");
    f->tree().setValue(openvdb::Coord(1, 2, 3), 1.f);
    grids.push_back(f);
  }
  grids.push_back(grid);
  openvdb::io::File(path).write(grids);
}

}  // namespace

TEST_CASE("OpenVDB PointDataGrid reader", "[readers2][vdb]") {
  REQUIRE(vdb_points_supported());
  TempDir dir;
  const Ref& r = reference();
  std::map<int64_t, size_t> by_id;
  for (size_t i = 0; i < r.size(); ++i) by_id[r.id[i]] = i;

  // P is stored voxel-relative as float: world = (ijk + p) * voxel. With voxel 0.05 the round trip is
  // exact to about voxel * 2^-24; we require 1e-6 (positions span [-2, 2.5]).
  const double tol = 1e-6;
  std::string p = dir.file("points.vdb");
  write_vdb(p, r, 0.05, true, true);
  CHECK(detect_particle_format(p) == "vdb");
  for (size_t block : {size_t(7), size_t(1000), size_t(4096)}) {
    INFO("block " << block);
    auto rd = open_particle_file(p);
    CHECK(rd->info().format == "vdb");
    CHECK(rd->info().declared_count == 1000);
    REQUIRE(rd->info().attributes == kAll);
    ParticleBlock all = read_all(*rd, block);
    REQUIRE(all.size() == 1000);
    size_t bad = 0;
    std::vector<bool> seen(r.size());
    for (size_t k = 0; k < all.size(); ++k) {
      auto it = by_id.find(all.id[k]);
      REQUIRE(it != by_id.end());
      size_t i = it->second;
      REQUIRE(!seen[i]);
      seen[i] = true;
      bool ok = std::fabs(all.x[k] - r.x[i]) <= tol && std::fabs(all.y[k] - r.y[i]) <= tol &&
                std::fabs(all.z[k] - r.z[i]) <= tol && all.vx[k] == r.vx[i] && all.vy[k] == r.vy[i] &&
                all.vz[k] == r.vz[i] && all.density[k] == r.density[i];
      if (!ok && bad++ < 3) {
        INFO("point " << k << " id " << all.id[k] << ": " << all.x[k] << " " << all.y[k] << " " << all.z[k]
                      << " expected " << r.x[i] << " " << r.y[i] << " " << r.z[i]);
        CHECK(ok);
      }
    }
    CHECK(bad == 0);
  }

  SECTION("positions only, extension dispatch, override") {
    std::string q = dir.file("bare.vdb");
    write_vdb(q, r, 0.5, false, false);
    auto rd = open_particle_file(q, "vdb");
    CHECK(rd->info().attributes == kNone);
    ParticleBlock all = read_all(*rd, 13);
    REQUIRE(all.size() == 1000);
    double sx = 0, rx = 0;
    for (size_t k = 0; k < all.size(); ++k) sx += all.x[k];
    for (size_t i = 0; i < r.size(); ++i) rx += r.x[i];
    CHECK(std::fabs(sx - rx) < 1e-3);
  }

  SECTION("bad files") {
    std::string good = read_file(p);
    std::string t = dir.file("trunc.vdb");
    write_file(t, good.substr(0, good.size() / 2));
    require_error([&] { drain(*open_particle_file(t)); }, "trunc.vdb");
    std::string h = dir.file("header_only.vdb");
    write_file(h, good.substr(0, 40));
    require_error([&] { drain(*open_particle_file(h)); }, "header_only.vdb");
    std::string g = dir.file("garbage.vdb");
    write_file(g, "this is not a vdb file at all, just text\n");
    require_error([&] { drain(*open_particle_file(g)); }, "garbage.vdb", Stage::input, "vdb");
    std::string f = dir.file("sdf_only.vdb");
    {
      auto grid = openvdb::FloatGrid::create(0.f);
      grid->setName("sdf");
      openvdb::io::File(f).write({grid});
    }
    require_error([&] { drain(*open_particle_file(f)); }, "sdf_only.vdb", Stage::input, "no PointDataGrid");
    require_error([&] { open_vdb_points_reader(p, "nope"); }, "points.vdb", Stage::input, "no PointDataGrid named");
  }
}

TEST_CASE("OpenVDB points reader: container pre-validation names the byte", "[readers2][vdb]") {
  // check_vdb_points_file runs before OpenVDB sees the file: each damaged copy of a valid file gives one
  // line naming the file, the format and the byte offset (or the sizes that do not fit).
  TempDir dir;
  const std::string p = dir.file("ok.vdb");
  write_vdb(p, reference(), 0.05, true, true);
  check_vdb_points_file(p);  // a valid file passes
  const std::string good = read_file(p);
  auto damaged = [&](const std::string& name, std::string bytes, const std::string& expect) {
    INFO(name);
    const std::string q = dir.file(name);
    write_file(q, bytes);
    require_error([&] { check_vdb_points_file(q); }, name + ": vdb: ", Stage::input, expect);
    require_error([&] { drain(*open_vdb_points_reader(q)); }, name, Stage::input, expect);
  };
  damaged("garbage.vdb", "this is not a vdb file at all, just text\n", "not a VDB file (magic at byte 0 is 74 68");
  damaged("empty.vdb", "", "not a VDB file (0 bytes");
  damaged("uuid_cut.vdb", good.substr(0, 40), "truncated UUID at byte 21");
  std::string v = good;
  v[8] = char(0x2c), v[9] = char(0x01);  // version 300
  damaged("version.vdb", v, "unsupported VDB format version 300 at byte 8");
  damaged("half.vdb", good.substr(0, good.size() / 2), "ends at byte " + std::to_string(good.size()));
  damaged("tail.vdb", good.substr(0, good.size() - 1), "but the file has " + std::to_string(good.size() - 1) + " bytes");
  // The first "vec3i" metadata entry (file_bbox_max) must hold 12 bytes.
  const size_t at = good.find("vec3i");
  REQUIRE(at != std::string::npos);
  std::string m = good;
  m[at + 5] = char(13);
  damaged("meta_size.vdb", m, "size 13 at byte " + std::to_string(at + 5) + ", expected 12");
  // Header (57 bytes), file metadata count 0 (4), grid count (4), then the first grid's name length.
  std::string s = good;
  REQUIRE(s.compare(57, 8, std::string("\0\0\0\0\2\0\0\0", 8)) == 0);
  s[66] = s[67] = s[68] = char(0xff);
  damaged("name_len.vdb", s, "grid name of 4294967043 bytes at byte 65 (at most 65536)");
}

TEST_CASE("OpenVDB points reader: files larger than one page-release interval", "[readers2][vdb]") {
  // 300k points > the 2^18 after which the reader drops the file mapping's pages (madvise):
  // every point must still come back, with its attributes, after the drops.
  TempDir dir;
  Ref r;
  for (int i = 0; i < 300000; ++i) {
    r.x.push_back(float(i % 100) / 64.0f);
    r.y.push_back(float((i / 100) % 60) / 64.0f);
    r.z.push_back(float(i / 6000) / 64.0f);
    r.id.push_back(i);
    r.vx.push_back(float(i % 7));
    r.vy.push_back(0.0f);
    r.vz.push_back(-1.0f);
    r.density.push_back(float(i % 1000));
  }
  const std::string p = dir.file("big.vdb");
  write_vdb(p, r, 0.125, true, false);
  auto rd = open_particle_file(p);
  ParticleBlock all = read_all(*rd, 65536);
  REQUIRE(all.size() == r.size());
  std::vector<bool> seen(r.size());
  size_t bad = 0;
  for (size_t k = 0; k < all.size(); ++k) {
    const int64_t i = all.id[k];
    if (i < 0 || i >= int64_t(r.size()) || seen[size_t(i)]) { ++bad; continue; }
    seen[size_t(i)] = true;
    bad += !(all.x[k] == r.x[size_t(i)] && all.y[k] == r.y[size_t(i)] && all.z[k] == r.z[size_t(i)] &&
             all.vx[k] == r.vx[size_t(i)] && all.density[k] == r.density[size_t(i)]);
  }
  CHECK(bad == 0);  // voxel 1/8 and positions on a 1/64 grid: voxel-relative P is exact
}

namespace {

// Every node of the narrow band as the engine computes it (zb05: d = φ), through the brick
// pipeline's own node hook, independent of formats/vdb_field_writer.cpp.
std::map<std::array<int64_t, 3>, float> engine_band(const std::string& scene, double r,
                                                    double dx, double band) {
  BrickPlan plan;
  plan.lattice.dx = dx;
  plan.brick_cells = 16;
  FieldOptions fo;
  fo.method = "zb05";
  fo.particle_radius = r;
  auto field = make_field(fo);
  BrickStages stages;
  stages.field = field.get();
  plan.halo = derive_halo(stages);
  SceneSpec spec = parse_scene(scene);
  spec.radius = r;
  SceneGenerator gen(spec);
  ParticleBlock b;
  LatticeParticles lp;
  while (gen.next(b, 4096) > 0)
    for (size_t i = 0; i < b.size(); ++i) {
      lp.x.push_back(plan.lattice.to_rel(0, b.x[i]));
      lp.y.push_back(plan.lattice.to_rel(1, b.y[i]));
      lp.z.push_back(plan.lattice.to_rel(2, b.z[i]));
    }
  InCoreBins bins(plan, std::move(lp));
  std::map<std::array<int64_t, 3>, float> out;
  std::mutex m;
  PipelineHooks hooks;
  hooks.nodes = [&](const Index3&, const BrickNodes& n) {
    std::lock_guard<std::mutex> lock(m);
    const int64_t nx = n.box.size(0), ny = n.box.size(1);
    for (int64_t k = n.owned.lo[2]; k <= n.owned.hi[2]; ++k)
      for (int64_t j = n.owned.lo[1]; j <= n.owned.hi[1]; ++j)
        for (int64_t i = n.owned.lo[0]; i <= n.owned.hi[0]; ++i) {
          const float v = n.phi[size_t(((k - n.box.lo[2]) * ny + (j - n.box.lo[1])) * nx +
                                       (i - n.box.lo[0]))];
          if (std::fabs(v) < band) REQUIRE(out.emplace(std::array<int64_t, 3>{i, j, k}, v).second);
        }
  };
  run_bricks(plan, stages, bins, 2, hooks);
  return out;
}

openvdb::FloatGrid::Ptr read_surface(const std::string& path) {
  openvdb::initialize();  // this test may run alone (ctest runs one test case per process)
  openvdb::io::File f(path);
  f.open();
  auto g = openvdb::gridPtrCast<openvdb::FloatGrid>(f.readGrid("surface"));
  f.close();
  REQUIRE(g);
  return g;
}

// Same active voxels, bit-identical values.
void require_same_grid(const openvdb::FloatGrid& a, const openvdb::FloatGrid& b) {
  REQUIRE(a.activeVoxelCount() == b.activeVoxelCount());
  auto acc = b.getConstAccessor();
  size_t bad = 0;
  for (auto it = a.cbeginValueOn(); it; ++it) {
    float v = 0;
    const bool on = acc.probeValue(it.getCoord(), v);
    if (!on || std::memcmp(&v, &*it, sizeof v) != 0) ++bad;
  }
  CHECK(bad == 0);
}

}  // namespace

TEST_CASE("reconstruct --field-vdb writes the field's narrow band as an OpenVDB level set", "[vdb][field_vdb]") {
  using surfstream::testing::run_cli;
  using surfstream::testing::RunResult;
  TempDir dir;
  const double r = 0.05, dx = 0.5 * r, band = 3 * dx;
  const std::string scene = "scene:ball:3000";
  auto run = [&](const std::string& name, const std::string& extra) {
    const std::string out = dir.file(name);
    RunResult res = run_cli("reconstruct " + scene + " -o " + out + " -r 0.05 --quiet --field-vdb " +
                            dir.file(name + ".vdb") + " " + extra);
    INFO("stderr: " << res.err);
    REQUIRE(res.code == 0);
    return read_surface(dir.file(name + ".vdb"));
  };
  auto g8 = run("b8", "--brick-cells 8 --merged " + dir.file("b8.ply"));
  auto g64 = run("b64", "--brick-cells 64");

  CHECK(g8->getGridClass() == openvdb::GRID_LEVEL_SET);
  CHECK(g8->getName() == "surface");
  CHECK(g8->voxelSize()[0] == Approx(dx).epsilon(1e-12));
  CHECK(g8->background() == float(band));
  CHECK(g8->metaValue<std::string>("surfstream_method") == "zb05");
  CHECK(g8->metaValue<double>("cell_size") == Approx(dx));
  // Voxel (i,j,k) is lattice node (i,j,k) at anchor (0) + (i,j,k)·Δx.
  const openvdb::Vec3d w = g8->indexToWorld(openvdb::Coord(3, -2, 5));
  CHECK(w.x() == Approx(3 * dx));
  CHECK(w.y() == Approx(-2 * dx));
  CHECK(w.z() == Approx(5 * dx));
  REQUIRE(g8->activeVoxelCount() > 1000);
  size_t outside_band = 0, inside = 0;
  for (auto it = g8->cbeginValueOn(); it; ++it) {
    outside_band += !(std::fabs(*it) < band);
    inside += *it < 0;
  }
  CHECK(outside_band == 0);
  CHECK(inside > 0);
  require_same_grid(*g8, *g64);  // brick size 8 and 64 give identical grids

  {  // active voxels are exactly the engine's narrow-band nodes, with its values
    const auto ref = engine_band(scene, r, dx, band);
    REQUIRE(ref.size() == g8->activeVoxelCount());
    auto acc = g8->getConstAccessor();
    size_t bad = 0;
    for (const auto& [n, v] : ref) {
      float got = 0;
      const bool on = acc.probeValue(openvdb::Coord(int(n[0]), int(n[1]), int(n[2])), got);
      if (!on || got != v) ++bad;
    }
    CHECK(bad == 0);
  }

  {  // the zero crossing lies on the mesh
    auto mesh = open_particle_file(dir.file("b8.ply"));  // the welded mesh's vertices
    ParticleBlock verts = read_all(*mesh, 4096);
    REQUIRE(verts.size() > 100);
    openvdb::tools::GridSampler<openvdb::FloatGrid, openvdb::tools::BoxSampler> s(*g8);
    double worst = 0;
    for (size_t i = 0; i < verts.size(); ++i)
      worst = std::max(worst, std::fabs(double(s.wsSample(openvdb::Vec3d(verts.x[i], verts.y[i], verts.z[i])))));
    // A vertex is the linear crossing on a lattice edge (parameter clamped to [1/64, 63/64],
    // positions quantized at ≤ Δx/256), where trilinear sampling is linear along the edge: the
    // clamp moves a vertex by ≤ |Δφ|/64 ≈ Δx/64 for |∇φ| ≈ 1; 0.1 Δx leaves room for |∇φ| < 6.
    CHECK(worst < 0.1 * dx);
  }

  {  // colour method (sph): brick-size independent, all values inside the band
    auto s8 = run("s8", "--method sph --brick-cells 8");
    auto s64 = run("s64", "--method sph --brick-cells 64");
    REQUIRE(s8->activeVoxelCount() > 1000);
    require_same_grid(*s8, *s64);
    size_t outside = 0;
    for (auto it = s8->cbeginValueOn(); it; ++it) outside += !(std::fabs(*it) < band);
    CHECK(outside == 0);
  }

  {  // the grid counts against --memory-limit
    // 64M leaves ~6 MB for the grid (a quarter of what the fixed cost leaves); this ball's
    // interior is active (zb05's φ ≈ −r = −2Δx there), ~1.3M voxels ≈ 6.5 MB of leaves.
    const std::string out = dir.file("tight");
    RunResult res = run_cli("reconstruct scene:ball:20000 -o " + out + " -r 0.05 --quiet --brick-cells 16 "
                            "--memory-limit 64M --field-vdb " + dir.file("tight.vdb"));
    INFO(res.err);
    CHECK(res.code == 1);
    CHECK(res.err.rfind("surfstream: output: --field-vdb: the narrow-band grid needs more than", 0) == 0);
    CHECK(surfstream::testing::count_lines(res.err) == 1);
    CHECK_FALSE(fs::exists(dir.file("tight.vdb")));
  }

  {  // bad FILE: one-line error, no complete frame; sequences need a pattern
    const std::string out = dir.file("bad");
    fs::create_directories(dir.file("adir"));
    RunResult res = run_cli("reconstruct " + scene + " -o " + out +
                            " -r 0.05 --quiet --field-vdb " + dir.file("adir"));
    CHECK(res.code == 1);
    CHECK(res.err.rfind("surfstream: output: ", 0) == 0);
    CHECK(surfstream::testing::count_lines(res.err) == 1);
    const std::string manifest = read_file(out + "/manifest.json");
    CHECK(manifest.find("\"complete\": true") == std::string::npos);
    CHECK(manifest.find("\"complete\":true") == std::string::npos);
    res = run_cli("reconstruct " + scene + " -o " + dir.file("bad2") + " -r 0.05 --quiet --field-vdb " +
                  dir.file("nodir/x.vdb"));
    CHECK(res.code == 1);
    CHECK(res.err.find("directory does not exist") != std::string::npos);
    res = run_cli("reconstruct " + dir.file("f_{}.ply") + " --frames 1:2 -o " + dir.file("bad3") +
                  " -r 0.05 --quiet --field-vdb " + dir.file("one.vdb"));
    CHECK(res.code == 1);
    CHECK(res.err.find("--field-vdb needs a {} frame pattern") != std::string::npos);
  }
}


TEST_CASE("every particle format gives the same mesh", "[vdb][crossformat]") {
  using surfstream::testing::run_cli;
  TempDir dir;
  const Ref r = ball_on_256_grid();
  REQUIRE(r.size() > 2000);
  const std::string radius = " -r 0.03125 ";  // r = 1/32: spacing 2r
  struct File {
    std::string name, data;
    bool gz = false;
  };
  std::vector<File> files = {{"a.ply", ply_ascii(r)}, {"le.ply", ply_binary_le(r)}, {"be.ply", ply_binary_be(r)}};
  for (bool bin : {false, true}) {
    VtkOpt o;
    o.binary = bin;
    files.push_back({bin ? "bin.vtk" : "ascii.vtk", vtk_legacy(r, o)});
  }
  for (auto [tag, enc, zlib] : {std::tuple{"ascii", Enc::ascii, false}, {"binary", Enc::binary, false},
                                {"zlib", Enc::binary, true}, {"raw", Enc::appended_raw, false},
                                {"b64", Enc::appended_b64, false}}) {
    XmlOpt o;
    o.enc = enc;
    o.zlib = zlib;
    o.pieces = {r.size() / 2, r.size() - r.size() / 2};
    files.push_back({std::string("u_") + tag + ".vtu", vtk_xml(r, o)});
  }
  files.push_back({"plain.bgeo", bgeo(r)});
  files.push_back({"gz.bgeo", bgeo(r), true});
  files.push_back({"p.csv", csv(r, 0)});
  files.push_back({"p.xyz", xyz(r, false)});
  REQUIRE(files.size() == 14);

  auto mesh_of = [&](const std::string& input, const std::string& tag) {
    const std::string ply = dir.file(tag + "_mesh.ply");
    auto res = run_cli("reconstruct " + input + " -o " + dir.file(tag + "_out") + radius +
                       "--quiet --brick-cells 16 --merged " + ply);
    INFO(input << ": " << res.err);
    REQUIRE(res.code == 0);
    return read_file(ply);
  };
  std::string reference_mesh;
  for (const File& f : files) {
    const std::string path = dir.file(f.name);
    if (f.gz) write_gz(path, f.data); else write_file(path, f.data);
    const std::string mesh = mesh_of(path, f.name);
    if (reference_mesh.empty()) {
      reference_mesh = mesh;
      REQUIRE(mesh.size() > 10000);
    }
    INFO(f.name << ": mesh hash " << std::hash<std::string>{}(mesh) << " vs "
                << std::hash<std::string>{}(reference_mesh));
    CHECK(mesh == reference_mesh);
  }

  // OpenVDB points store P relative to the voxel (world = (ijk + p)·voxel, p float), so with a
  // voxel of 0.1 a position comes back within ~voxel·2^-24 ≈ 6e-9, not exactly. The node values
  // move by about as much, so a vertex can land one quantization step (Δx/256 here: ≤ 2^-13)
  // away; we require the same vertex count and every vertex within 2 steps (Δx/128) of one of
  // the reference mesh's vertices.
  write_vdb(dir.file("p.vdb"), r, 0.1, true, false);
  auto ref_rd = open_particle_file(dir.file("a.ply_mesh.ply"));
  const ParticleBlock ref = read_all(*ref_rd, 4096);
  mesh_of(dir.file("p.vdb"), "vdb");
  auto vdb_rd = open_particle_file(dir.file("vdb_mesh.ply"));
  const ParticleBlock got = read_all(*vdb_rd, 4096);
  REQUIRE(got.size() == ref.size());
  const double tol = (0.5 / 32) / 128;
  std::vector<std::array<double, 3>> sorted;
  for (size_t i = 0; i < ref.size(); ++i) sorted.push_back({ref.x[i], ref.y[i], ref.z[i]});
  std::sort(sorted.begin(), sorted.end());
  size_t unmatched = 0;
  for (size_t i = 0; i < got.size(); ++i) {
    auto it = std::lower_bound(sorted.begin(), sorted.end(), std::array<double, 3>{got.x[i] - tol, -1e9, -1e9});
    bool found = false;
    for (; it != sorted.end() && (*it)[0] <= got.x[i] + tol && !found; ++it)
      found = std::fabs((*it)[1] - got.y[i]) <= tol && std::fabs((*it)[2] - got.z[i]) <= tol;
    unmatched += !found;
  }
  CHECK(unmatched == 0);
}

#else

TEST_CASE("OpenVDB PointDataGrid reader", "[readers2][vdb]") {
  CHECK_FALSE(surfstream::vdb_points_supported());
  WARN("SKIP: built without OpenVDB");
}

#endif
