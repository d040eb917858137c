// test_readers2.cpp — legacy VTK, VTK XML (.vtu/.vtp), CSV readers and their dispatch. Every file is
// generated in a private temp directory from the same 1000 particles and compared against the PLY
// reader; the real dam-break frame_036.vtk is read in place (skipped with a message when absent).
#include <zlib.h>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <sstream>

#include "formats/csv_reader.h"
#include "formats/ply_reader.h"
#include "formats/vtk_legacy_reader.h"
#include "formats/vtk_xml_reader.h"
#include "io/input.h"
#include "tests/formats/readers2_fixtures.h"

using namespace readers2;

namespace {

const ParticleBlock& baseline() {
  static const ParticleBlock b = [] {
    TempDir d;
    std::string p = d.file("base.ply");
    write_file(p, ply_le(reference()));
    auto rd = open_ply_reader(p);
    return read_all(*rd, 7);
  }();
  return b;
}

std::string data_dir() {
  if (const char* env = std::getenv("SURFSTREAM_DATA_DIR"); env && *env) return env;
  return std::string(SURFSTREAM_SOURCE_DIR) + "/../shared/data";
}

}  // namespace

// ================================================================================================
TEST_CASE("legacy VTK, VTK XML and CSV deliver the PLY reader's particles", "[readers2]") {
  TempDir dir;
  const Ref& r = reference();
  const ParticleBlock& base = baseline();
  REQUIRE(base.size() == 1000);
  struct Case {
    std::string name, fmt, data;
    AttributeSet attrs = kAll;
    bool uint_ids = false;
  };
  std::vector<Case> cases;
  for (bool binary : {true, false}) {
    const std::string e = binary ? "bin" : "asc";
    VtkOpt o;
    o.binary = binary;
    o.version = "2.0"; o.layout = 0;
    cases.push_back({"v20_ug_" + e + ".vtk", "vtk", vtk_legacy(r, o)});
    o.version = "4.1"; o.layout = 1;
    cases.push_back({"v41_splish_" + e + ".vtk", "vtk", vtk_legacy(r, o), kAll, true});
    o.version = "4.2"; o.layout = 2; o.polydata = true; o.double_points = true;
    cases.push_back({"v42_poly_" + e + ".vtk", "vtk", vtk_legacy(r, o)});
    o.version = "5.1"; o.layout = 0; o.polydata = false; o.double_points = false;
    cases.push_back({"v51_ug_" + e + ".vtk", "vtk", vtk_legacy(r, o)});
    o.layout = 2; o.polydata = true;
    cases.push_back({"v51_poly_" + e + "_noext", "vtk", vtk_legacy(r, o)});
  }
  struct X { std::string tag; XmlOpt o; };
  std::vector<X> xs;
  auto add = [&](std::string tag, Enc enc, bool zlib, bool h64, bool be) {
    XmlOpt o;
    o.enc = enc; o.zlib = zlib; o.header64 = h64; o.big_endian = be;
    xs.push_back({tag, o});
  };
  add("ascii", Enc::ascii, false, false, false);
  add("b64", Enc::binary, false, false, false);
  add("b64_h64", Enc::binary, false, true, false);
  add("b64_zlib", Enc::binary, true, false, false);
  add("b64_zlib_h64_be", Enc::binary, true, true, true);
  add("raw", Enc::appended_raw, false, false, false);
  add("raw_h64_be", Enc::appended_raw, false, true, true);
  add("raw_zlib", Enc::appended_raw, true, false, false);
  add("raw_zlib_h64", Enc::appended_raw, true, true, false);
  add("app_b64", Enc::appended_b64, false, false, false);
  add("app_b64_zlib_be", Enc::appended_b64, true, false, true);
  add("b64_be", Enc::binary, false, false, true);
  for (auto& x : xs) {
    cases.push_back({"u_" + x.tag + ".vtu", "vtu", vtk_xml(r, x.o)});
    XmlOpt p = x.o;
    p.polydata = true; p.double_points = true; p.pieces = {1, 399, 0, 600}; p.block = 4096;
    cases.push_back({"p_" + x.tag + ".vtp", "vtp", vtk_xml(r, p)});
  }
  cases.push_back({"paraview.csv", "csv", csv(r, 0)});
  cases.push_back({"semicolon.csv", "csv", csv(r, 1)});
  cases.push_back({"tab.txt", "csv", csv(r, 2)});
  for (const Case& c : cases) {
    const std::string path = dir.file(c.name);
    write_file(path, c.data);
    CHECK(detect_particle_format(path) == c.fmt);
    for (size_t block : {size_t(7), size_t(1), size_t(1000), size_t(4096)}) {
      INFO(c.name << " block " << block);
      auto reader = open_particle_file(path);
      CHECK(reader->info().format == c.fmt);
      CHECK(reader->info().declared_count == (c.fmt == "csv" ? -1 : 1000));
      CHECK(reader->info().attributes == c.attrs);
      ParticleBlock got = read_all(*reader, block);
      if (c.uint_ids)
        for (auto& id : got.id) id = int64_t(int32_t(uint32_t(id)));  // unsigned_int ids: same bits
      check_same_block(got, base, c.attrs);
    }
  }

  SECTION("direct openers, overrides and explicit CSV columns") {
    VtkOpt o;
    std::string p = dir.file("data.bin");
    write_file(p, vtk_legacy(r, o));
    check_same_block(read_all(*open_vtk_legacy_reader(p), 7), base, kAll);
    check_same_block(read_all(*open_particle_file(p, "vtk"), 13), base, kAll);
    XmlOpt x;
    std::string q = dir.file("data.xml");
    write_file(q, vtk_xml(r, x));
    check_same_block(read_all(*open_vtk_xml_reader(q), 7), base, kAll);
    check_same_block(read_all(*open_particle_file(q, "vtu"), 7), base, kAll);
    std::string c = dir.file("positions.dat");
    write_file(c, csv(r, 3));
    require_error([&] { detect_particle_format(c); }, "positions.dat", Stage::input, "supported formats");
    auto rd = open_csv_reader(c, "1,2,3");
    check_same_block(read_all(*rd, 7), base, kNone);
    // Without columns, a header-less file gives columns 0,1,2: here index, x, y.
    ParticleBlock shifted = read_all(*open_particle_file(c, "csv"), 7);
    REQUIRE(shifted.size() == 1000);
    CHECK(shifted.x[5] == 5.0);
    CHECK(float(shifted.y[5]) == r.x[5]);
    std::string h = dir.file("named.csv");
    write_file(h, csv(r, 1));
    check_same_block(read_all(*open_csv_reader(h, "pos_x, POS_Y ,pos_z"), 7), base, kAll);
    require_error([&] { open_csv_reader(h, "0,1"); }, "named.csv", Stage::input, "3 columns");
    require_error([&] { open_csv_reader(h, "0,1,99"); }, "named.csv", Stage::input, "out of range");
    require_error([&] { open_csv_reader(h, "a,b,c"); }, "named.csv", Stage::input, "not found");
  }
}

TEST_CASE("VTK XML and CSV edge cases", "[readers2]") {
  TempDir dir;
  // Whitespace-only CSV: no particles. Header-only CSV: no particles, attributes from the header.
  std::string e = dir.file("empty.csv");
  write_file(e, "# nothing here\n\n");
  CHECK(read_all(*open_particle_file(e), 7).size() == 0);
  std::string h = dir.file("header.csv");
  write_file(h, "x,y,z,density\n");
  auto rd = open_particle_file(h);
  CHECK(rd->info().attributes == AttributeSet{false, false, true});
  CHECK(read_all(*rd, 7).size() == 0);
  // NaN passes through.
  std::string n = dir.file("nan.csv");
  write_file(n, "x y z\nnan 1 2\n+inf -inf 3\n");
  ParticleBlock nb = read_all(*open_particle_file(n), 7);
  REQUIRE(nb.size() == 2);
  CHECK(std::isnan(nb.x[0]));
  CHECK(std::isinf(nb.y[1]));
  // An empty VTK XML piece.
  std::string v = dir.file("empty.vtu");
  write_file(v, "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\">"
                "<UnstructuredGrid><Piece NumberOfPoints=\"0\" NumberOfCells=\"0\"><Points>"
                "<DataArray type=\"Float32\" NumberOfComponents=\"3\" format=\"ascii\"/></Points>"
                "</Piece></UnstructuredGrid></VTKFile>\n");
  CHECK(read_all(*open_particle_file(v), 7).size() == 0);
}

TEST_CASE("bad VTK, VTK XML and CSV files throw one-line errors naming the file", "[readers2]") {
  TempDir dir;
  const Ref& r = reference();
  auto bad = [&](const std::string& name, const std::string& data, const std::string& contains = "",
                 const std::string& fmt = "") {
    INFO("case " << name);
    std::string p = dir.file(name);
    write_file(p, data);
    require_error([&] { drain(*open_particle_file(p, fmt)); }, name, Stage::input, contains);
  };

  SECTION("legacy vtk") {
    VtkOpt o;
    std::string bin = vtk_legacy(r, o);
    o.binary = false;
    std::string asc = vtk_legacy(r, o);
    bad("trunc_bin.vtk", bin.substr(0, 5000), "POINTS needs 12000 bytes");
    bad("trunc_bin2.vtk", bin.substr(0, bin.size() - 100), "truncated file?");
    bad("trunc_asc.vtk", asc.substr(0, asc.size() / 2), "truncated");
    bad("trunc_header.vtk", bin.substr(0, 40), "");
    bad("version.vtk", "# vtk DataFile Version 7.0\nx\nASCII\nDATASET POLYDATA\n", "unsupported legacy VTK version");
    bad("format.vtk", "# vtk DataFile Version 3.0\nx\nHEX\nDATASET POLYDATA\n", "expected ASCII or BINARY");
    bad("dataset.vtk", "# vtk DataFile Version 3.0\nx\nASCII\nDATASET STRUCTURED_POINTS\n", "unsupported DATASET");
    bad("nopoints.vtk", "# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\n", "no POINTS");
    bad("keyword.vtk", "# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\nPOINTS 1 float\n1 2 3\nBOGUS 3\n",
        "unknown keyword 'BOGUS' at line 7");
    bad("nonnum.vtk", "# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\nPOINTS 2 float\n1 2 3\n4 x 6\n",
        "non-numeric value 'x' in POINTS at line 7");
    bad("type.vtk", "# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\nPOINTS 2 float128\n", "unsupported data type");
    bad("pdcount.vtk", "# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\nPOINTS 1 float\n1 2 3\nPOINT_DATA 2\n",
        "does not match");
    std::string garbage = bin;
    size_t at = garbage.find("CELL_TYPES");
    garbage.replace(at, 10, "CELL_TYPOS");
    bad("garbage_kw.vtk", garbage, "unknown keyword 'CELL_TYPOS'");
  }

  SECTION("vtk xml") {
    XmlOpt o;
    o.enc = Enc::binary;
    std::string b64s = vtk_xml(r, o);
    bad("trunc_b64.vtu", b64s.substr(0, b64s.size() / 2), "XML error");
    o.enc = Enc::appended_raw;
    std::string raw = vtk_xml(r, o);
    bad("trunc_raw.vtu", raw.substr(0, raw.size() - 25000), "truncated data");
    o.zlib = true;
    std::string rawz = vtk_xml(r, o);
    bad("trunc_rawz.vtu", rawz.substr(0, rawz.size() - 6000), "truncated");
    {
      std::string s = rawz;  // flip bytes inside the first compressed block of the 'id' array
      size_t at = s.find("Name=\"id\"");
      at = s.find("offset=\"", at) + 8;
      size_t off = std::stoul(s.substr(at));
      size_t pos = s.find('_', s.find("<AppendedData")) + 1 + off + 4 * (3 + 4) + 5;  // 4 blocks of 1000 bytes
      for (size_t k = 0; k < 20; ++k) s[pos + k] = char(s[pos + k] ^ 0x5a);
      bad("corrupt_zlib.vtu", s, "zlib: data error");
    }
    o.zlib = false;
    o.enc = Enc::binary;
    {
      std::string s = b64s;
      size_t at = s.find("format=\"binary\">", s.find("Name=\"id\""));
      at = s.find('\n', at) + 10;
      s[at] = '*';
      bad("bad_b64.vtu", s, "invalid base64 character '*'");
    }
    {
      std::string s = b64s;
      size_t at = s.find("Name=\"Points\" NumberOfComponents=\"3\"");
      s.replace(at, 36, "Name=\"Points\" NumberOfComponents=\"2\"");
      bad("ncomp.vtu", s, "2 components, expected 3");
    }
    {
      std::string s = b64s;
      size_t at = s.find("header_type=\"UInt32\"");
      s.replace(at, 20, "compressor=\"vtkBloscDataCompressor\"");
      bad("blosc.vtu", s, "unsupported compressor");
    }
    {
      std::string s = b64s;
      size_t at = s.find("NumberOfPoints=\"1000\"");
      s.replace(at, 21, "NumberOfPoints=\"1200\"");
      bad("more_points.vtu", s, "array holds 12000 bytes, expected 14400");
    }
    o.enc = Enc::ascii;
    {
      std::string s = vtk_xml(r, o);
      size_t at = s.find("Name=\"density\"");
      at = s.find('\n', at) + 5;
      s[at] = 'q';
      bad("nonnum.vtu", s, "in DataArray 'density'");
    }
    bad("not_vtk.vtu", "<?xml version=\"1.0\"?>\n<html><body/></html>\n", "");
    bad("image.vtu", "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\"></VTKFile>\n", "unsupported");
    bad("nopoints.vtu",
        "<VTKFile type=\"PolyData\"><PolyData><Piece NumberOfPoints=\"3\"></Piece></PolyData></VTKFile>",
        "no Points DataArray");
    bad("noappended.vtu",
        "<VTKFile type=\"PolyData\"><PolyData><Piece NumberOfPoints=\"3\"><Points><DataArray type=\"Float32\" "
        "NumberOfComponents=\"3\" format=\"appended\" offset=\"0\"/></Points></Piece></PolyData></VTKFile>",
        "no <AppendedData>");
  }

  SECTION("csv") {
    std::string good = csv(r, 0);
    bad("nonnum.csv", good.substr(0, 200) + "abc" + good.substr(203), "non-");
    bad("fields.csv", "x,y,z\n1,2,3\n4,5\n", "line 3 has 2 fields, expected at least 3");
    {
      size_t cut = good.find('\n', good.size() / 2);
      std::string t = good.substr(0, cut + 1) + good.substr(cut + 1, 20);  // last line cut mid-row
      bad("trunc.csv", t, "truncated file?");
    }
    bad("nox.csv", "a,b,c\n1,2,3\n", "no 'x' column");
    bad("binary.csv", std::string("x,y,z\n1,2,3\n\x01\x02\0\x03 garbage\n", 26), "");
    bad("long.txt", std::string(2 << 20, '7'), "longer than 1 MiB");
  }
}

TEST_CASE("corrupted VTK, VTK XML and CSV files only ever throw surfstream::Error", "[readers2]") {
  TempDir dir;
  Ref small;
  const Ref& r = reference();
  for (size_t i = 0; i < 30; ++i) {
    small.x.push_back(r.x[i]); small.y.push_back(r.y[i]); small.z.push_back(r.z[i]); small.id.push_back(r.id[i]);
    small.vx.push_back(r.vx[i]); small.vy.push_back(r.vy[i]); small.vz.push_back(r.vz[i]);
    small.density.push_back(r.density[i]);
  }
  VtkOpt vb, va;
  va.binary = false;
  VtkOpt v5;
  v5.version = "5.1";
  XmlOpt xa, xb, xr, xz, x64;
  xa.enc = Enc::ascii;
  xr.enc = Enc::appended_raw;
  xz.enc = Enc::appended_raw; xz.zlib = true; xz.block = 100;
  x64.enc = Enc::appended_b64; x64.zlib = true; x64.big_endian = true;
  struct Src { std::string name, data; };
  std::vector<Src> srcs = {{"f.vtk", vtk_legacy(small, vb)}, {"f.vtk", vtk_legacy(small, va)},
                           {"f.vtk", vtk_legacy(small, v5)}, {"f.vtu", vtk_xml(small, xa)},
                           {"f.vtu", vtk_xml(small, xb)},    {"f.vtu", vtk_xml(small, xr)},
                           {"f.vtu", vtk_xml(small, xz)},    {"f.vtp", vtk_xml(small, x64)},
                           {"f.csv", csv(small, 0)},         {"f.txt", csv(small, 2)}};
  uint64_t seed = 777;
  auto rnd = [&] { seed = seed * 6364136223846793005ull + 1442695040888963407ull; return size_t(seed >> 33); };
  int errors = 0, ok = 0;
  for (const Src& src : srcs) {
    for (int trial = 0; trial < 120; ++trial) {
      std::string d = src.data;
      int flips = 1 + int(rnd() % 4);
      for (int k = 0; k < flips; ++k) {
        size_t at = (rnd() % 2) ? rnd() % std::min<size_t>(300, d.size()) : rnd() % d.size();
        d[at] = char(rnd());
      }
      if (rnd() % 3 == 0) d.resize(rnd() % d.size());
      std::string p = dir.file(std::to_string(trial) + src.name);
      write_file(p, d);
      try {
        drain(*open_particle_file(p));
        ++ok;
      } catch (const Error& e) {
        ++errors;
        std::string msg = e.what();
        INFO(msg);
        REQUIRE(msg.find('\n') == std::string::npos);
        REQUIRE(msg.find(src.name) != std::string::npos);
      }
      fs::remove(p);
    }
  }
  CHECK(errors > 0);
  CHECK(ok + errors == 1200);
}

TEST_CASE("real dam-break frame_036.vtk matches frames.txt", "[readers2][data]") {
  const std::string dir = data_dir();
  const std::string path = dir + "/sph/dambreak/frame_036.vtk";
  const std::string list = dir + "/frames.txt";
  if (!fs::exists(path) || !fs::exists(list)) {
    WARN("SKIP: real SPH data not found at " << dir);
    return;
  }
  double mn[3] = {}, mx[3] = {}, vmax = 0;
  long long n = -1;
  {
    std::ifstream f(list);
    std::string line;
    while (std::getline(f, line)) {
      char scene[64] = {};
      int frame = 0;
      long long cnt = 0;
      double a[3], b[3], v = 0;
      if (std::sscanf(line.c_str(), "%63s frame %d N=%lld bbox=[%lf,%lf] [%lf,%lf] [%lf,%lf] |v|max=%lf", scene, &frame,
                      &cnt, &a[0], &b[0], &a[1], &b[1], &a[2], &b[2], &v) == 10 &&
          std::string(scene) == "dambreak" && frame == 36) {
        n = cnt; vmax = v;
        for (int k = 0; k < 3; ++k) { mn[k] = a[k]; mx[k] = b[k]; }
      }
    }
  }
  REQUIRE(n == 166375);
  CHECK(detect_particle_format(path) == "vtk");
  auto reader = open_particle_file(path);
  CHECK(reader->info().format == "vtk");
  CHECK(reader->info().declared_count == n);
  REQUIRE(reader->info().attributes == kAll);
  double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
  double v2max = 0, dmin = 1e300, dmax = -1e300;
  int64_t total = 0, min_id = INT64_MAX, max_id = INT64_MIN;
  ParticleBlock b;
  while (size_t k = reader->read(b, 50000)) {
    for (size_t i = 0; i < k; ++i) {
      const double p[3] = {b.x[i], b.y[i], b.z[i]};
      for (int a = 0; a < 3; ++a) { lo[a] = std::min(lo[a], p[a]); hi[a] = std::max(hi[a], p[a]); }
      v2max = std::max(v2max, double(b.vx[i]) * b.vx[i] + double(b.vy[i]) * b.vy[i] + double(b.vz[i]) * b.vz[i]);
      min_id = std::min(min_id, b.id[i]);
      max_id = std::max(max_id, b.id[i]);
      dmin = std::min(dmin, double(b.density[i]));
      dmax = std::max(dmax, double(b.density[i]));
    }
    total += int64_t(k);
  }
  CHECK(total == n);
  const double tol = 0.6e-4;  // frames.txt prints 4 decimals
  for (int a = 0; a < 3; ++a) {
    INFO("axis " << a << ": " << lo[a] << " .. " << hi[a]);
    CHECK(std::fabs(lo[a] - mn[a]) <= tol);
    CHECK(std::fabs(hi[a] - mx[a]) <= tol);
  }
  CHECK(std::fabs(std::sqrt(v2max) - vmax) <= 0.006);
  CHECK(min_id >= 0);
  CHECK(max_id < n);
  CHECK(dmin > 100.0);   // rest density 1000
  CHECK(dmax < 5000.0);
}
