// test_readers.cpp — particle file readers (PLY, XYZ, BGEO), input dispatch and frame sequences.
// Every file used here is generated in a private temp directory; real SPH data is read in place
// (tag [data]) and skipped with a visible message when absent.
#include <zlib.h>

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "engine/error.h"
#include "formats/bgeo_reader.h"
#include "formats/ply_reader.h"
#include "formats/xyz_reader.h"
#include "io/input.h"
#include "io/sequence.h"
#include "tests/formats/readers2_fixtures.h"

using namespace readers2;

namespace {

void check_same(const ParticleBlock& got, const Ref& r, AttributeSet expect) {
  REQUIRE(got.size() == r.size());
  REQUIRE(got.attributes() == expect);
  size_t bad = 0;
  for (size_t i = 0; i < r.size(); ++i) {
    bool ok = float(got.x[i]) == r.x[i] && float(got.y[i]) == r.y[i] && float(got.z[i]) == r.z[i];
    if (expect.id) ok = ok && got.id[i] == int64_t(r.id[i]);
    if (expect.velocity) ok = ok && got.vx[i] == r.vx[i] && got.vy[i] == r.vy[i] && got.vz[i] == r.vz[i];
    if (expect.density) ok = ok && got.density[i] == r.density[i];
    if (!ok && bad++ < 3) {
      INFO("particle " << i << ": got " << got.x[i] << " " << got.y[i] << " " << got.z[i] << " expected "
                       << r.x[i] << " " << r.y[i] << " " << r.z[i]);
      CHECK(ok);
    }
  }
  CHECK(bad == 0);
}

// Opens with dispatch and reads everything (errors may come at open or during read).
void open_and_drain(const std::string& path, const std::string& fmt = "") {
  auto reader = open_particle_file(path, fmt);
  ParticleBlock b;
  while (reader->read(b, 100) > 0) {
  }
}

}  // namespace

// ================================================================================================
TEST_CASE("all readers deliver the same particles", "[readers]") {
  TempDir dir;
  const Ref& r = reference();
  struct Case {
    std::string name, fmt;
    AttributeSet attrs;
    std::function<void(const std::string&)> write;
  };
  std::vector<Case> cases = {
      {"a.ply", "ply", kAll, [&](const std::string& p) { write_file(p, ply_ascii(r)); }},
      {"le.ply", "ply", kAll, [&](const std::string& p) { write_file(p, ply_binary_le(r)); }},
      {"be.ply", "ply", kAll, [&](const std::string& p) { write_file(p, ply_binary_be(r)); }},
      {"p.xyz", "xyz", kNone, [&](const std::string& p) { write_file(p, xyz(r, false)); }},
      {"plain.bgeo", "bgeo", kAll, [&](const std::string& p) { write_file(p, bgeo(r)); }},
      {"frame_001.bgeo", "bgeo", kAll, [&](const std::string& p) { write_gz(p, bgeo(r)); }},
      {"extra.bgeo", "bgeo", kAll, [&](const std::string& p) {
         BgeoOptions o; o.extra_attrs = true; write_gz(p, bgeo(r, o)); }},
      {"noext_ply", "ply", kAll, [&](const std::string& p) { write_file(p, ply_binary_le(r)); }},
      {"noext_bgeo", "bgeo", kAll, [&](const std::string& p) { write_gz(p, bgeo(r)); }},
  };
  for (const Case& c : cases) {
    const std::string path = dir.file(c.name);
    c.write(path);
    for (size_t block : {size_t(7), size_t(1), size_t(1000), size_t(4096)}) {
      INFO(c.name << " block " << block);
      auto reader = open_particle_file(path);
      CHECK(reader->info().format == c.fmt);
      CHECK(reader->info().declared_count == 1000);
      CHECK(reader->info().attributes == c.attrs);
      check_same(read_all(*reader, block), r, c.attrs);
    }
  }

  SECTION("direct openers and overrides") {
    std::string p = dir.file("d.xyz64");
    write_file(p, xyz(r, true));
    auto rd = open_xyz_reader(p, true);
    CHECK(rd->info().format == "xyz64");
    check_same(read_all(*rd, 7), r, kNone);
    auto ro = open_particle_file(p, "xyz64");
    check_same(read_all(*ro, 13), r, kNone);
    std::string q = dir.file("raw.bin");
    write_file(q, xyz(r, false));
    check_same(read_all(*open_particle_file(q, "xyz"), 7), r, kNone);
    check_same(read_all(*open_ply_reader(dir.file("be.ply")), 7), r, kAll);
    check_same(read_all(*open_bgeo_reader(dir.file("plain.bgeo")), 7), r, kAll);
  }
}

TEST_CASE("PLY type coverage and NaN passthrough", "[readers]") {
  TempDir dir;
  // Every scalar type name and alias as a coordinate/id; NaN and Inf are delivered, not rejected.
  const char* types[] = {"char", "uchar", "short", "ushort", "int", "uint", "float", "double",
                         "int8", "uint8", "int16", "uint16", "int32", "uint32", "float32", "float64"};
  for (const char* t : types) {
    for (const char* fmt : {"ascii", "binary_little_endian", "binary_big_endian"}) {
      INFO(t << " " << fmt);
      std::string head = std::string("ply\nformat ") + fmt + " 1.0\nelement vertex 2\nproperty " + t + " x\nproperty " + t +
                         " y\nproperty " + t + " z\nproperty " + t + " id\nend_header\n";
      std::string s(t);
      bool is_float = s == "float" || s == "double" || s == "float32" || s == "float64";
      bool is_double = s == "double" || s == "float64";
      size_t sz = is_double ? 8 : (s == "float" || s == "float32" || s.find("int32") != std::string::npos ||
                                   s == "int" || s == "uint") ? 4
                              : (s.find("short") != std::string::npos || s.find("16") != std::string::npos) ? 2
                                                                                                          : 1;
      Bytes b;
      b.be = std::string(fmt) == "binary_big_endian";
      b.str(head);
      auto put = [&](double v) {
        if (std::string(fmt) == "ascii") {
          std::ostringstream o;
          o << v;
          b.str(o.str() + " ");
          return;
        }
        if (is_double) b.put(v);
        else if (is_float) b.put(float(v));
        else if (sz == 4) b.put(int32_t(v));
        else if (sz == 2) b.put(int16_t(v));
        else b.put(int8_t(v));
      };
      for (int i = 0; i < 2; ++i) {
        put(1 + i); put(2 + i); put(3 + i); put(100 + i);
        if (std::string(fmt) == "ascii") b.str("\n");
      }
      std::string p = dir.file("t.ply");
      write_file(p, b.s);
      auto rd = open_particle_file(p);
      ParticleBlock all = read_all(*rd, 1);
      REQUIRE(all.size() == 2);
      CHECK(all.x[1] == 2.0);
      CHECK(all.z[0] == 3.0);
      CHECK(rd->info().attributes.id == !is_float);  // float "id" is ignored
      if (!is_float) CHECK(all.id[1] == 101);
    }
  }

  std::string p = dir.file("nan.ply");
  write_file(p, "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                "end_header\nnan 1 2\n+inf -inf 1e3\n\n  -0.5\t+2   3  \n");
  ParticleBlock all = read_all(*open_particle_file(p), 2);
  REQUIRE(all.size() == 3);
  CHECK(std::isnan(all.x[0]));
  CHECK(std::isinf(all.x[1]));
  CHECK(all.y[1] < 0);
  CHECK(all.x[2] == -0.5);
  CHECK(all.y[2] == 2.0);

  // Binary NaN passthrough (xyz).
  std::string q = dir.file("nan.xyz");
  Bytes b;
  b.put(std::numeric_limits<float>::quiet_NaN()); b.put(std::numeric_limits<float>::infinity()); b.put(1.0f);
  write_file(q, b.s);
  ParticleBlock xb = read_all(*open_particle_file(q), 7);
  REQUIRE(xb.size() == 1);
  CHECK(std::isnan(xb.x[0]));
  CHECK(std::isinf(xb.y[0]));

  // An empty vertex element is valid and delivers nothing.
  std::string e = dir.file("empty_vertex.ply");
  write_file(e, "ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
                "property float z\nend_header\n");
  CHECK(read_all(*open_particle_file(e), 7).size() == 0);
}

TEST_CASE("bad input throws one-line errors naming the file", "[readers]") {
  TempDir dir;
  const Ref& r = reference();
  auto bad = [&](const std::string& name, const std::string& data, const std::string& contains = "",
                 const std::string& fmt = "") {
    INFO("case " << name);
    std::string p = dir.file(name);
    write_file(p, data);
    require_error([&] { open_and_drain(p, fmt); }, name, Stage::input, contains);
  };
  auto bad_gz = [&](const std::string& name, const std::string& data, const std::string& contains = "") {
    INFO("case " << name);
    std::string p = dir.file(name);
    write_gz(p, data);
    require_error([&] { open_and_drain(p); }, name, Stage::input, contains);
  };

  SECTION("files that are not there or empty") {
    require_error([&] { open_and_drain(dir.file("missing.ply")); }, "missing.ply", Stage::input, "no such file");
    require_error([&] { open_and_drain(dir.file("missing.ply"), "ply"); }, "missing.ply");
    require_error([&] { open_ply_reader(dir.file("missing2.ply")); }, "missing2.ply");
    require_error([&] { open_bgeo_reader(dir.file("missing3.bgeo")); }, "missing3.bgeo");
    require_error([&] { open_xyz_reader(dir.file("missing4.xyz")); }, "missing4.xyz");
    fs::create_directories(dir.path / "adir.ply");
    require_error([&] { open_and_drain(dir.file("adir.ply")); }, "adir.ply", Stage::input, "directory");
    bad("empty.ply", "", "empty");
    bad("empty.bgeo", "", "empty");
    bad("empty.xyz", "", "empty");
    bad("empty_override", "", "empty", "bgeo");
  }

  SECTION("unknown formats and overrides") {
    bad("garbage.dat", "\x01\x02\x03\x04 this is not particles", "supported formats");
    bad("garbage.ply", "\x01\x02\x03\x04 this is not particles", "not a PLY file");
    bad("garbage.bgeo", "GARBAGEGARBAGE", "unsupported BGEO variant");
    bad("x.bgeo.sc", std::string("\x00\x01\x02\x03xxxx", 8), "unsupported BGEO variant");
    bad_gz("gzip_text.dat", "hello world", "unknown");
    std::string p = dir.file("ok.xyz");
    write_file(p, xyz(r, false));
    require_error([&] { open_particle_file(p, "obj"); }, "obj", Stage::settings, "ply, xyz, xyz64, bgeo");
  }

  SECTION("ply") {
    std::string ascii = ply_ascii(r), le = ply_binary_le(r), be = ply_binary_be(r);
    bad("trunc_ascii.ply", ascii.substr(0, ascii.size() / 2), "truncated vertex data at line");
    {
      size_t cut = ascii.rfind('\n', ascii.size() / 2);
      bad("trunc_ascii_line.ply", ascii.substr(0, cut + 1), "truncated vertex data at line");
    }
    bad("trunc_le.ply", le.substr(0, le.size() - 30), "header declares 1000 vertices");
    bad("trunc_be.ply", be.substr(0, be.size() - 10), "truncated vertex data at byte");
    bad("trunc_header.ply", le.substr(0, 60), "end_header");
    bad("more_ascii.ply", ply_ascii(r, 1500), "");
    {
      std::string big = le;
      size_t at = big.find("element vertex 1000");
      big.replace(at, 19, "element vertex 1000000");
      bad("more_le.ply", big, "header declares 1000000 vertices");
      std::string huge = le;
      huge.replace(at, 19, "element vertex 9000000000000000000");
      bad("absurd_le.ply", huge, "header declares");
      std::string neg = le;
      neg.replace(at, 19, "element vertex -5");
      bad("neg_le.ply", neg, "invalid count '-5'");
    }
    bad("garbage_header.ply", "ply\nformat binary_little_endian 1.0\n\x01\x02\x03 garbage\n", "unknown keyword");
    bad("garbage_binary.ply", "ply\n" + std::string(200000, '\x07'), "64 KiB");
    bad("bad_format.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n", "unknown format");
    bad("no_format.ply", "ply\nelement vertex 1\nproperty float x\nend_header\n", "");
    bad("bad_type.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n", "type");
    bad("no_vertex.ply", "ply\nformat ascii 1.0\nelement face 0\nproperty float x\nend_header\n", "no 'vertex'");
    bad("no_z.ply",
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
        "no 'z' property");
    const std::string h3 =
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
    bad("nonnumeric.ply", h3 + "1 2 3\n1 abc 3\n", "non-numeric value 'abc' for property 'y' at line 9");
    bad("missing_value.ply", h3 + "1 2 3\n10 20\n", "missing value for property 'z'");
    bad("extra_value.ply", h3 + "1 2 3 4\n1 2 3\n", "extra value");
    bad("list_x.ply",
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty list uchar float x\nproperty float y\nproperty float z\n"
        "end_header\n1 1 2 3\n",
        "list");
    // Wrong magic-like start: "ply" with a garbage first line.
    bad("plyx.ply", "plyx\nformat ascii 1.0\n", "not a PLY file");
  }

  SECTION("xyz") {
    std::string d = xyz(r, false);
    bad("odd.xyz", d.substr(0, d.size() - 5), "11995");
    bad("odd64.xyz", xyz(r, true).substr(0, 24 * 10 + 12), "multiple of 24", "xyz64");
  }

  SECTION("bgeo") {
    std::string good = bgeo(r);
    bad("trunc_plain.bgeo", good.substr(0, good.size() - 100), "header declares 1000 points");
    bad_gz("trunc.bgeo", good.substr(0, good.size() - 100), "truncated point data at decompressed byte");
    {
      // A gzip file cut short: zlib reports the missing stream end as end of data.
      std::string p = dir.file("cut_gz.bgeo");
      write_gz(p, good);
      std::string full;
      {
        std::ifstream f(p, std::ios::binary);
        full.assign(std::istreambuf_iterator<char>(f), {});
      }
      write_file(p, full.substr(0, full.size() / 2));
      require_error([&] { open_and_drain(p); }, "cut_gz.bgeo");
    }
    bad("trunc_header.bgeo", good.substr(0, 30), "truncated header");
    BgeoOptions more; more.declared = 5000;
    bad_gz("more.bgeo", bgeo(r, more), "truncated point data");
    bad("more_plain.bgeo", bgeo(r, more), "header declares 5000 points");
    BgeoOptions absurd; absurd.declared = 2000000000;
    bad_gz("absurd.bgeo", bgeo(r, absurd), "impossible for a gzip file");
    {
      std::string s = bgeo(r);
      // nPoints lives at bytes 9..12.
      s[9] = '\xff'; s[10] = '\xff'; s[11] = '\xff'; s[12] = '\xfd';
      bad("neg.bgeo", s, "negative nPoints -3");
    }
    BgeoOptions v4; v4.version = 4;
    bad_gz("v4.bgeo", bgeo(r, v4), "unsupported BGEO version 4");
    bad("v4_plain.bgeo", bgeo(r, v4), "unsupported BGEO version 4");
    BgeoOptions idx; idx.index_attr = true;
    bad_gz("index.bgeo", bgeo(r, idx), "type 4 (index/string)");
    bad("nsj.bgeo", std::string("\x7fNSJb\x00\x00\x00garbage", 15), "unsupported BGEO variant (binary JSON");
    bad_gz("nsj_gz.bgeo", std::string("\x7fNSJb\x00\x00\x00garbage", 15), "binary JSON");
    bad("nsj_noext", std::string("\x7fNSJb\x00\x00\x00garbage", 15), "binary JSON");
    bad("bad_v.bgeo", std::string("BgeoX") + good.substr(5), "version marker");
    {
      // Header layout: "Bgeo"(4) 'V'(1) version(4) 8 counts(32) = 41; then int16 len(2) "id"(2) uint16 size(2)
      // → type int32 at bytes 47..50.
      std::string s = good;
      s[47] = 0; s[48] = 0; s[49] = 0; s[50] = 9;
      bad("bad_type.bgeo", s, "unknown type 9 for point attribute 'id'");
    }
  }
}

TEST_CASE("corrupted files only ever throw surfstream::Error", "[readers]") {
  TempDir dir;
  Ref small;
  const Ref& r = reference();
  for (size_t i = 0; i < 40; ++i) {
    small.x.push_back(r.x[i]); small.y.push_back(r.y[i]); small.z.push_back(r.z[i]); small.id.push_back(r.id[i]);
    small.vx.push_back(r.vx[i]); small.vy.push_back(r.vy[i]); small.vz.push_back(r.vz[i]);
    small.density.push_back(r.density[i]);
  }
  struct Src { std::string name, data; bool gz; };
  std::vector<Src> srcs = {{"f.ply", ply_ascii(small), false}, {"f.ply", ply_binary_le(small), false},
                           {"f.ply", ply_binary_be(small), false}, {"f.bgeo", bgeo(small), false},
                           {"f.bgeo", bgeo(small), true}, {"f.xyz", xyz(small, false), false}};
  uint64_t seed = 12345;
  auto rnd = [&] { seed = seed * 6364136223846793005ull + 1442695040888963407ull; return size_t(seed >> 33); };
  int errors = 0, ok = 0;
  for (const Src& src : srcs) {
    for (int trial = 0; trial < 150; ++trial) {
      std::string d = src.data;
      int flips = 1 + int(rnd() % 4);
      // Header bytes are where structure lives: aim half the mutations at the first 200 bytes.
      for (int k = 0; k < flips; ++k) {
        size_t at = (rnd() % 2) ? rnd() % std::min<size_t>(200, d.size()) : rnd() % d.size();
        d[at] = char(rnd());
      }
      if (rnd() % 3 == 0) d.resize(rnd() % d.size());
      std::string p = dir.file(std::to_string(trial) + src.name);
      if (src.gz) write_gz(p, d); else write_file(p, d);
      try {
        open_and_drain(p);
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
  CHECK(ok + errors == 900);
}

TEST_CASE("frame ranges and frame patterns", "[readers]") {
  CHECK(parse_frame_range("1:10") == FrameRange{1, 10, 1});
  CHECK(parse_frame_range("32:39:2") == FrameRange{32, 39, 2});
  CHECK(parse_frame_range("5:5") == FrameRange{5, 5, 1});
  CHECK(parse_frame_range("-3:3") == FrameRange{-3, 3, 1});
  CHECK(parse_frame_range("32:39:2").count() == 4);
  CHECK(parse_frame_range("1:10:3").count() == 4);
  for (const char* s : {"", "5", "a:b", "1:", ":5", "10:1", "1:10:0", "1:10:-2", "1:10:2:3", "1.5:3", "1:x:2",
                        " 1:3", "1:3 "}) {
    INFO("range '" << s << "'");
    require_error([&] { parse_frame_range(s); }, "invalid frame range", Stage::settings);
  }

  CHECK(is_frame_pattern("frame_{}.bgeo"));
  CHECK(is_frame_pattern("frame_{:03}.bgeo"));
  CHECK(is_frame_pattern("/a/{b}/frame_{:04}.ply"));
  CHECK_FALSE(is_frame_pattern("frame_036.bgeo"));
  CHECK_FALSE(is_frame_pattern("frame_{x}.bgeo"));
  CHECK_FALSE(is_frame_pattern("frame_{:4}.bgeo"));
  CHECK_FALSE(is_frame_pattern("frame_{.bgeo"));

  CHECK(expand_frame_pattern("frame_{}.bgeo", 36) == "frame_36.bgeo");
  CHECK(expand_frame_pattern("frame_{:03}.bgeo", 36) == "frame_036.bgeo");
  CHECK(expand_frame_pattern("frame_{:03}.bgeo", 1) == "frame_001.bgeo");
  CHECK(expand_frame_pattern("frame_{:02}.bgeo", 1234) == "frame_1234.bgeo");
  CHECK(expand_frame_pattern("f{:04}", -3) == "f-003");
  CHECK(expand_frame_pattern("f{}", -3) == "f-3");
  CHECK(expand_frame_pattern("f{}", std::numeric_limits<int64_t>::min()) == "f-9223372036854775808");
  CHECK(expand_frame_pattern("{}/{:05}.ply", 7) == "7/00007.ply");
  CHECK(expand_frame_pattern("plain.ply", 7) == "plain.ply");
  for (const char* s : {"frame_{.bgeo", "frame_}.bgeo", "frame_{x}.bgeo", "frame_{:4}.bgeo", "frame_{:0}.bgeo",
                        "frame_{:00}.bgeo", "frame_{:0x}.bgeo", "f{:099}", "f{}}", "f{{}"}) {
    INFO("pattern '" << s << "'");
    require_error([&] { expand_frame_pattern(s, 1); }, "invalid frame pattern", Stage::settings);
  }
}

// ================================================================================================
TEST_CASE("real SPH frames match frames.txt", "[readers][data]") {
  std::string dir;
  if (const char* env = std::getenv("SURFSTREAM_DATA_DIR"); env && *env) dir = env;
  else dir = std::string(SURFSTREAM_SOURCE_DIR) + "/../shared/data";
  const std::string list = dir + "/frames.txt";
  if (!fs::exists(list)) {
    WARN("SKIP: real SPH data not found at " << dir);
    return;
  }
  std::ifstream f(list);
  std::string line;
  int frames = 0;
  while (std::getline(f, line)) {
    if (line.empty()) continue;
    char scene[64] = {};
    int frame = 0;
    long long n = 0;
    double mn[3], mx[3], vmax = 0;
    int got = std::sscanf(line.c_str(), "%63s frame %d N=%lld bbox=[%lf,%lf] [%lf,%lf] [%lf,%lf] |v|max=%lf", scene,
                          &frame, &n, &mn[0], &mx[0], &mn[1], &mx[1], &mn[2], &mx[2], &vmax);
    INFO("frames.txt line: " << line);
    REQUIRE(got == 10);
    char name[128];
    std::snprintf(name, sizeof name, "/sph/%s/frame_%03d.bgeo", scene, frame);
    const std::string path = dir + name;
    if (!fs::exists(path)) {
      WARN("SKIP: " << path << " listed in frames.txt but absent");
      continue;
    }
    auto reader = open_particle_file(path);
    CHECK(reader->info().format == "bgeo");
    CHECK(reader->info().declared_count == n);
    CHECK(reader->info().attributes == kAll);
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    double v2max = 0;
    int64_t total = 0, min_id = INT64_MAX, max_id = INT64_MIN;
    ParticleBlock b;
    while (size_t k = reader->read(b, 65536)) {
      for (size_t i = 0; i < k; ++i) {
        const double p[3] = {b.x[i], b.y[i], b.z[i]};
        for (int a = 0; a < 3; ++a) { lo[a] = std::min(lo[a], p[a]); hi[a] = std::max(hi[a], p[a]); }
        double v2 = double(b.vx[i]) * b.vx[i] + double(b.vy[i]) * b.vy[i] + double(b.vz[i]) * b.vz[i];
        v2max = std::max(v2max, v2);
        min_id = std::min(min_id, b.id[i]);
        max_id = std::max(max_id, b.id[i]);
      }
      total += int64_t(k);
    }
    CHECK(total == n);
    const double tol = 0.6e-4;  // frames.txt prints 4 decimals
    for (int a = 0; a < 3; ++a) {
      CHECK(std::fabs(lo[a] - mn[a]) <= tol);
      CHECK(std::fabs(hi[a] - mx[a]) <= tol);
    }
    CHECK(std::fabs(std::sqrt(v2max) - vmax) <= 0.006);
    CHECK(min_id >= 0);
    CHECK(max_id < n);  // SPlisHSPlasH ids are 0..N-1
    ++frames;
  }
  CHECK(frames > 0);
}
