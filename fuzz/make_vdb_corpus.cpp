// make_vdb_corpus.cpp — writes the committed seed corpus of fuzz_vdb_points (fuzz/corpus/vdb_points/):
// a few small OpenVDB PointDataGrid files written with OpenVDB itself (createPointDataGrid, as
// tests/formats/test_vdb_points.cpp does), plus truncated copies. Deterministic: the points are
// fixed, and the header's random UUID is overwritten with a constant one.
// Built by fuzz/build.sh (build/fuzz/make_vdb_corpus); usage: make_vdb_corpus <dir>.
#include <openvdb/openvdb.h>
#include <openvdb/points/PointAttribute.h>
#include <openvdb/points/PointConversion.h>
#include <openvdb/points/PointDataGrid.h>
#include <openvdb/tools/PointIndexGrid.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace vp = openvdb::points;

namespace {

struct Pts {
  std::vector<openvdb::Vec3f> pos, vel;
  std::vector<int32_t> id;
  std::vector<float> den;
};

Pts make_points(int n) {
  Pts p;
  for (int i = 0; i < n; ++i) {
    // A small curved sheet: spans a few leaves at voxel 0.1, several points per voxel.
    const float u = float(i % 8) * 0.07f, v = float(i / 8) * 0.09f;
    p.pos.emplace_back(u + 0.05f, v + 0.05f, 0.05f * float(i % 5) + u * v);  // one root child
    p.vel.emplace_back(0.5f * u, -v, 1.0f);
    p.id.push_back(i * 3 + 1);
    p.den.push_back(1000.0f + float(i));
  }
  return p;
}

template <class Codec>
vp::PointDataGrid::Ptr make_grid(const Pts& p, double voxel, bool attrs, const char* name) {
  vp::PointAttributeVector<openvdb::Vec3f> pw(p.pos);
  auto xf = openvdb::math::Transform::createLinearTransform(voxel);
  auto index = openvdb::tools::createPointIndexGrid<openvdb::tools::PointIndexGrid>(pw, *xf);
  auto grid = vp::createPointDataGrid<Codec, vp::PointDataGrid>(*index, pw, *xf);
  grid->setName(name);
  if (attrs) {
    using IdxTree = openvdb::tools::PointIndexTree;
    vp::appendAttribute<int32_t>(grid->tree(), "id");
    vp::populateAttribute<vp::PointDataTree, IdxTree, vp::PointAttributeVector<int32_t>>(
        grid->tree(), index->tree(), "id", vp::PointAttributeVector<int32_t>(p.id));
    vp::appendAttribute<openvdb::Vec3f>(grid->tree(), "v");
    vp::populateAttribute<vp::PointDataTree, IdxTree, vp::PointAttributeVector<openvdb::Vec3f>>(
        grid->tree(), index->tree(), "v", vp::PointAttributeVector<openvdb::Vec3f>(p.vel));
    vp::appendAttribute<float>(grid->tree(), "density");
    vp::populateAttribute<vp::PointDataTree, IdxTree, vp::PointAttributeVector<float>>(
        grid->tree(), index->tree(), "density", vp::PointAttributeVector<float>(p.den));
  }
  return grid;
}

std::string serialise(const openvdb::GridPtrVec& grids, uint32_t compression, const openvdb::MetaMap& meta) {
  // io::File writes to a path only; write a temp file and read it back.
  const std::string tmp = "make_vdb_corpus.tmp.vdb";
  openvdb::io::File f(tmp);
  f.setCompression(compression);
  f.write(grids, meta);
  std::ifstream in(tmp, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  std::remove(tmp.c_str());
  std::string s = ss.str();
  // Header: magic (8) version (4) library version (8) has-grid-offsets (1), then the UUID as 36
  // ASCII characters (random at each write): make it constant.
  const char* uuid = "5eed5eed-0000-4000-8000-00000000f022";
  if (s.size() < 57) std::abort();
  s.replace(21, 36, uuid);
  return s;
}

void put(const std::string& dir, const std::string& name, const std::string& bytes) {
  std::ofstream out(dir + "/" + name, std::ios::binary);
  out.write(bytes.data(), std::streamsize(bytes.size()));
  if (!out) std::abort();
  std::printf("%s/%s: %zu bytes\n", dir.c_str(), name.c_str(), bytes.size());
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: make_vdb_corpus <dir>\n");
    return 2;
  }
  const std::string dir = argv[1];
  openvdb::initialize();
  const Pts p = make_points(48);
  openvdb::MetaMap none;

  // 1) P (NullCodec) + id, v, density; default compression (Blosc + active mask).
  const std::string full = serialise({make_grid<vp::NullCodec>(p, 0.1, true, "points")},
                                     openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ACTIVE_MASK, none);
  put(dir, "points_blosc.vdb", full);
  // 2) The same with raw leaf data (active-mask compression of the topology only): the byte layout
  //    the fuzzer can mutate most directly. (COMPRESS_NONE stores every inactive tile: 150 KB.)
  const std::string raw = serialise({make_grid<vp::NullCodec>(p, 0.1, true, "points")},
                                    openvdb::io::COMPRESS_ACTIVE_MASK, none);
  put(dir, "points_raw.vdb", raw);
  // 3) A FloatGrid first, then positions only (fixed-point codec), zlib, with file metadata.
  {
    auto sdf = openvdb::FloatGrid::create(0.f);
    sdf->setName("sdf");
    sdf->tree().setValue(openvdb::Coord(1, 2, 3), 1.f);
    openvdb::MetaMap meta;
    meta.insertMeta("creator", openvdb::StringMetadata("surfstream make_vdb_corpus"));
    meta.insertMeta("frame", openvdb::Int32Metadata(7));
    const Pts q = make_points(12);
    put(dir, "two_grids_zip.vdb",
        serialise({sdf, make_grid<vp::FixedPointCodec<false>>(q, 0.25, false, "pts")},
                  openvdb::io::COMPRESS_ZIP | openvdb::io::COMPRESS_ACTIVE_MASK, meta));
  }
  // 4) Truncated copies: inside the header, after the grid descriptors, inside the leaf buffers.
  put(dir, "trunc_header.vdb", raw.substr(0, 40));
  put(dir, "trunc_half.vdb", raw.substr(0, raw.size() / 2));
  put(dir, "trunc_tail.vdb", raw.substr(0, raw.size() - 9));
  return 0;
}
