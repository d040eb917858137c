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

#include <cmath>
#include <map>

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

#else

TEST_CASE("OpenVDB PointDataGrid reader", "[readers2][vdb]") {
  CHECK_FALSE(surfstream::vdb_points_supported());
  WARN("SKIP: built without OpenVDB");
}

#endif
