// readers2_fixtures.h — fixtures shared by the reader tests (test_readers.cpp, test_readers2.cpp,
// test_vdb_points.cpp): the deterministic 1000-particle reference, temp dirs, block helpers and one
// writer per particle format (PLY ascii / binary LE / BE, raw xyz, BGEO, legacy VTK, VTK XML, CSV),
// each taking any Ref, so the cross-format mesh test can write the same particles everywhere.
#pragma once
#include <catch2/catch.hpp>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <sstream>
#include <type_traits>
#include <string>
#include <vector>

#include <unistd.h>
#include <zlib.h>

#include "engine/error.h"
#include "engine/particles.h"
#include "formats/particle_reader.h"

namespace readers2 {

namespace fs = std::filesystem;
using namespace surfstream;

struct TempDir {
  fs::path path;
  TempDir() {
    static int counter = 0;
    std::random_device rd;
    path = fs::temp_directory_path() / ("surfstream_readers2_" + std::to_string(::getpid()) + "_" +
                                        std::to_string(counter++) + "_" + std::to_string(rd()));
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  std::string file(const std::string& name) const { return (path / name).string(); }
};

struct Ref {
  std::vector<float> x, y, z, vx, vy, vz, density;
  std::vector<int32_t> id;
  size_t size() const { return x.size(); }
};

inline const Ref& reference() {
  static const Ref r = [] {
    Ref r;
    uint64_t s = 0x9E3779B97F4A7C15ull;
    auto next = [&] {
      s = s * 6364136223846793005ull + 1442695040888963407ull;
      return uint32_t(s >> 33);
    };
    auto uni = [&](float lo, float hi) { return lo + (hi - lo) * float(next() % 1000003) / 1000003.0f; };
    for (int i = 0; i < 1000; ++i) {
      r.x.push_back(uni(-2.f, 2.f));
      r.y.push_back(uni(0.f, 2.5f));
      r.z.push_back(uni(-0.75f, 0.75f) * 1.0000001f);
      r.id.push_back(int32_t((i * 7919) % 100003) - 500);  // includes negative ids
      r.vx.push_back(uni(-5.f, 5.f));
      r.vy.push_back(uni(-5.f, 5.f));
      r.vz.push_back(uni(-5.f, 5.f));
      r.density.push_back(uni(900.f, 1100.f));
    }
    return r;
  }();
  return r;
}

struct Bytes {
  std::string s;
  bool be = false;
  template <class T>
  void put(T v) {
    unsigned char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    if (be) std::reverse(b, b + sizeof(T));
    s.append(reinterpret_cast<const char*>(b), sizeof(T));
  }
  void str(const std::string& t) { s += t; }
};

inline void write_file(const std::string& path, const std::string& data) {
  std::ofstream f(path, std::ios::binary);
  f.write(data.data(), std::streamsize(data.size()));
  REQUIRE(f.good());
}

inline std::string read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

inline ParticleBlock read_all(ParticleReader& reader, size_t max_count) {
  ParticleBlock all, block;
  const AttributeSet a = reader.info().attributes;
  block.x.push_back(42.0);  // read() must clear the block
  for (;;) {
    size_t n = reader.read(block, max_count);
    REQUIRE(n == block.size());
    REQUIRE(n <= max_count);
    if (n == 0) break;
    REQUIRE(block.attributes() == a);
    REQUIRE(block.y.size() == n);
    REQUIRE(block.z.size() == n);
    if (a.velocity) REQUIRE((block.vy.size() == n && block.vz.size() == n));
    auto app = [](auto& dst, const auto& src) { dst.insert(dst.end(), src.begin(), src.end()); };
    app(all.x, block.x); app(all.y, block.y); app(all.z, block.z); app(all.id, block.id);
    app(all.vx, block.vx); app(all.vy, block.vy); app(all.vz, block.vz); app(all.density, block.density);
  }
  REQUIRE(reader.read(block, max_count) == 0);  // stays at end
  REQUIRE(block.size() == 0);
  return all;
}

/// Requires identical float positions and identical attributes (those `expect` names).
inline void check_same_block(const ParticleBlock& got, const ParticleBlock& want, AttributeSet expect) {
  REQUIRE(got.size() == want.size());
  REQUIRE(got.attributes() == expect);
  size_t bad = 0;
  for (size_t i = 0; i < want.size(); ++i) {
    bool ok = float(got.x[i]) == float(want.x[i]) && float(got.y[i]) == float(want.y[i]) &&
              float(got.z[i]) == float(want.z[i]);
    if (expect.id) ok = ok && got.id[i] == want.id[i];
    if (expect.velocity) ok = ok && got.vx[i] == want.vx[i] && got.vy[i] == want.vy[i] && got.vz[i] == want.vz[i];
    if (expect.density) ok = ok && got.density[i] == want.density[i];
    if (!ok && bad++ < 3) {
      INFO("particle " << i << ": got " << got.x[i] << " " << got.y[i] << " " << got.z[i] << " expected "
                       << want.x[i] << " " << want.y[i] << " " << want.z[i]);
      CHECK(ok);
    }
  }
  CHECK(bad == 0);
}

/// Runs `f` and requires a one-line surfstream::Error of `stage` whose message names `name`.
inline void require_error(const std::function<void()>& f, const std::string& name, Stage stage = Stage::input,
                          const std::string& contains = "") {
  try {
    f();
  } catch (const Error& e) {
    std::string msg = e.what();
    INFO("message: " << msg);
    CHECK(e.stage() == stage);
    CHECK(msg.find('\n') == std::string::npos);
    CHECK(msg.find(name) != std::string::npos);
    if (!contains.empty()) CHECK(msg.find(contains) != std::string::npos);
    return;
  } catch (const std::exception& e) {
    FAIL("expected surfstream::Error, got std::exception: " << e.what());
  }
  FAIL("expected surfstream::Error naming " << name << ", nothing was thrown");
}

inline void drain(ParticleReader& r) {
  ParticleBlock b;
  while (r.read(b, 100) > 0) {
  }
}

const AttributeSet kAll{true, true, true};
const AttributeSet kNone{false, false, false};

// ------------------------------------------------------------------------------------------------
// Writers, one per format (moved here from test_readers.cpp and test_readers2.cpp)
// ------------------------------------------------------------------------------------------------
inline std::string fmt9(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}
inline std::string fmt17(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

// The baseline: a binary PLY read by the PLY reader at block size 7.
inline std::string ply_le(const Ref& r) {
  Bytes b;
  b.str("ply\nformat binary_little_endian 1.0\nelement vertex " + std::to_string(r.size()) +
        "\nproperty float x\nproperty float y\nproperty float z\nproperty int id\nproperty float vx\n"
        "property float vy\nproperty float vz\nproperty float density\nend_header\n");
  for (size_t i = 0; i < r.size(); ++i) {
    b.put(r.x[i]); b.put(r.y[i]); b.put(r.z[i]); b.put(r.id[i]);
    b.put(r.vx[i]); b.put(r.vy[i]); b.put(r.vz[i]); b.put(r.density[i]);
  }
  return b.s;
}


inline void write_gz(const std::string& path, const std::string& data) {
  gzFile gz = gzopen(path.c_str(), "wb6");
  REQUIRE(gz != nullptr);
  REQUIRE(gzwrite(gz, data.data(), unsigned(data.size())) == int(data.size()));
  REQUIRE(gzclose(gz) == Z_OK);
}


// PLY ascii: comments, a "face" element with lists before vertex, another element after.
inline std::string ply_ascii(const Ref& r, int64_t declared = -1) {
  std::ostringstream o;
  o << "ply\nformat ascii 1.0\ncomment made by surfstream tests\nobj_info none\n"
    << "element face 2\nproperty list uchar int vertex_indices\n"
    << "element vertex " << (declared < 0 ? int64_t(r.size()) : declared) << "\n"
    << "property float x\nproperty float y\nproperty float z\n"
    << "property float vx\nproperty float vy\nproperty float vz\nproperty float density\nproperty int id\n"
    << "element edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n";
  o << "3 0 1 2\n4 0 1 2 3\n";
  for (size_t i = 0; i < r.size(); ++i) {
    o << fmt9(r.x[i]) << ' ' << fmt9(r.y[i]) << ' ' << fmt9(r.z[i]) << ' ' << fmt9(r.vx[i]) << ' '
      << fmt9(r.vy[i]) << ' ' << fmt9(r.vz[i]) << ' ' << fmt9(r.density[i]) << ' ' << r.id[i] << "\n";
  }
  o << "0 1\n";
  return o.str();
}

// PLY binary LE: shuffled order, alias type names, velocity_* names, rho, an ignored uchar,
// a fixed-size element before vertex and a list element after.
inline std::string ply_binary_le(const Ref& r) {
  Bytes b;
  b.str("ply\r\nformat binary_little_endian 1.0\r\n"
        "element camera 2\r\nproperty float32 fx\r\nproperty int16 w\r\n"
        "element vertex " + std::to_string(r.size()) + "\r\n"
        "property float32 rho\r\nproperty float32 z\r\nproperty int32 id\r\nproperty uint8 flags\r\n"
        "property float32 x\r\nproperty float32 velocity_y\r\nproperty float32 velocity_x\r\n"
        "property float32 y\r\nproperty float32 velocity_z\r\n"
        "element face 1\r\nproperty list uint8 uint32 vertex_indices\r\nend_header\r\n");
  for (int c = 0; c < 2; ++c) { b.put(float(c)); b.put(int16_t(c)); }
  for (size_t i = 0; i < r.size(); ++i) {
    b.put(r.density[i]); b.put(r.z[i]); b.put(r.id[i]); b.put(uint8_t(i));
    b.put(r.x[i]); b.put(r.vy[i]); b.put(r.vx[i]); b.put(r.y[i]); b.put(r.vz[i]);
  }
  b.put(uint8_t(3)); b.put(uint32_t(0)); b.put(uint32_t(1)); b.put(uint32_t(2));
  return b.s;
}

// PLY binary BE: double coordinates, a variable-length list inside vertex, and a "face" element
// with lists before the vertex element.
inline std::string ply_binary_be(const Ref& r, size_t n_faces = 5) {
  Bytes b;
  b.be = true;
  b.str("ply\nformat binary_big_endian 1.0\n"
        "element face " + std::to_string(n_faces) + "\nproperty list uchar int vertex_indices\nproperty ushort mat\n"
        "element vertex " + std::to_string(r.size()) + "\n"
        "property double y\nproperty float vz\nproperty list ushort short neighbours\nproperty double x\n"
        "property float density\nproperty float vx\nproperty int id\nproperty double z\nproperty float vy\n"
        "end_header\n");
  for (size_t f = 0; f < n_faces; ++f) {
    b.put(uint8_t(f % 4));
    for (size_t k = 0; k < f % 4; ++k) b.put(int32_t(k));
    b.put(uint16_t(f));
  }
  for (size_t i = 0; i < r.size(); ++i) {
    b.put(double(r.y[i])); b.put(r.vz[i]);
    uint16_t nn = uint16_t(i % 4);
    b.put(nn);
    for (uint16_t k = 0; k < nn; ++k) b.put(int16_t(k));
    b.put(double(r.x[i])); b.put(r.density[i]); b.put(r.vx[i]); b.put(r.id[i]); b.put(double(r.z[i]));
    b.put(r.vy[i]);
  }
  return b.s;
}

inline std::string xyz(const Ref& r, bool as_double) {
  Bytes b;
  for (size_t i = 0; i < r.size(); ++i) {
    if (as_double) { b.put(double(r.x[i])); b.put(double(r.y[i])); b.put(double(r.z[i])); }
    else { b.put(r.x[i]); b.put(r.y[i]); b.put(r.z[i]); }
  }
  return b.s;
}

struct BgeoOptions {
  int32_t version = 5;
  int32_t declared = -1;
  bool extra_attrs = false;  // an ignored float attribute and an ignored int attribute
  bool index_attr = false;   // a type-4 (index/string) attribute
  size_t points = SIZE_MAX;  // how many point records to actually write
};

inline std::string bgeo(const Ref& r, BgeoOptions opt = {}) {
  Bytes b;
  b.be = true;
  b.str("BgeoV");
  b.put(opt.version);
  int32_t n = opt.declared < 0 ? int32_t(r.size()) : opt.declared;
  int32_t nattr = 3 + (opt.extra_attrs ? 2 : 0) + (opt.index_attr ? 1 : 0);
  for (int32_t v : {n, 0, 0, 0, nattr, 0, 0, 0}) b.put(v);
  auto attr = [&](const std::string& name, uint16_t comps, int32_t type) {
    b.put(int16_t(name.size())); b.str(name); b.put(comps); b.put(type);
    for (uint16_t c = 0; c < comps; ++c) b.put(int32_t(0));
  };
  if (opt.extra_attrs) attr("mass", 1, 0);
  attr("id", 1, 1);
  if (opt.extra_attrs) attr("flags", 2, 1);
  attr("velocity", 3, 5);
  if (opt.index_attr) attr("name", 1, 4);
  attr("density", 1, 0);
  size_t count = std::min(opt.points, r.size());
  for (size_t i = 0; i < count; ++i) {
    b.put(r.x[i]); b.put(r.y[i]); b.put(r.z[i]); b.put(1.0f);
    if (opt.extra_attrs) b.put(0.5f);
    b.put(r.id[i]);
    if (opt.extra_attrs) { b.put(int32_t(7)); b.put(int32_t(-7)); }
    b.put(r.vx[i]); b.put(r.vy[i]); b.put(r.vz[i]);
    b.put(r.density[i]);
  }
  b.put(uint8_t(0)); b.put(uint8_t(0xff));
  return b.s;
}


// ------------------------------------------------------------------------------------------------
// Legacy VTK writer
// ------------------------------------------------------------------------------------------------
struct VtkOpt {
  bool binary = true;
  std::string version = "4.1";
  bool polydata = false;
  bool double_points = false;
  int layout = 0;  // 0: VECTORS velocity + FIELD(density); 1: like SPlisHSPlasH (SCALARS id unsigned_int
                   // LOOKUP_TABLE id_table, FIELD velocity+density); 2: FIELD v + SCALARS density without LOOKUP_TABLE
};

inline std::string vtk_legacy(const Ref& r, const VtkOpt& o) {
  Bytes b;
  b.be = true;
  const size_t n = r.size();
  const bool v5 = o.version[0] == '5';
  b.str("# vtk DataFile Version " + o.version + "\nsurfstream test data\n" + (o.binary ? "BINARY" : "ASCII") +
        "\nDATASET " + (o.polydata ? "POLYDATA" : "UNSTRUCTURED_GRID") + "\n");
  size_t col = 0;
  auto text = [&](const std::string& t) {  // ascii values, 7 per line
    b.str(t);
    b.str(++col % 7 == 0 ? "\n" : " ");
  };
  auto end_array = [&] {
    b.str("\n");
    col = 0;
  };
  auto f32 = [&](float v) { if (o.binary) b.put(v); else text(fmt9(v)); };
  auto f64 = [&](double v) { if (o.binary) b.put(v); else text(fmt17(v)); };
  auto i32 = [&](int32_t v) { if (o.binary) b.put(v); else text(std::to_string(v)); };
  auto i64 = [&](int64_t v) { if (o.binary) b.put(v); else text(std::to_string(v)); };
  auto u32 = [&](uint32_t v) { if (o.binary) b.put(v); else text(std::to_string(v)); };

  b.str("POINTS " + std::to_string(n) + (o.double_points ? " double\n" : " float\n"));
  for (size_t i = 0; i < n; ++i) {
    if (o.double_points) { f64(r.x[i]); f64(r.y[i]); f64(r.z[i]); }
    else { f32(r.x[i]); f32(r.y[i]); f32(r.z[i]); }
  }
  end_array();
  if (v5) b.str("METADATA\nINFORMATION 0\n\n");
  const std::string cells = o.polydata ? "VERTICES" : "CELLS";
  if (v5) {
    b.str(cells + " " + std::to_string(n + 1) + " " + std::to_string(n) + "\nOFFSETS vtktypeint64\n");
    for (size_t i = 0; i <= n; ++i) i64(int64_t(i));
    end_array();
    b.str("CONNECTIVITY vtktypeint64\n");
    for (size_t i = 0; i < n; ++i) i64(int64_t(i));
    end_array();
  } else {
    b.str(cells + " " + std::to_string(n) + " " + std::to_string(2 * n) + "\n");
    for (size_t i = 0; i < n; ++i) { i32(1); i32(int32_t(i)); }
    end_array();
  }
  if (!o.polydata) {
    b.str("CELL_TYPES " + std::to_string(n) + "\n");
    for (size_t i = 0; i < n; ++i) i32(1);
    end_array();
  }
  // Cell data first (skipped).
  b.str("CELL_DATA " + std::to_string(n) + "\nSCALARS cellid int 1\nLOOKUP_TABLE default\n");
  for (size_t i = 0; i < n; ++i) i32(int32_t(i));
  end_array();
  b.str("POINT_DATA " + std::to_string(n) + "\n");
  if (o.layout == 0) {
    b.str("SCALARS id int 1\nLOOKUP_TABLE default\n");
    for (size_t i = 0; i < n; ++i) i32(r.id[i]);
    end_array();
    b.str("SCALARS mass double\nLOOKUP_TABLE default\n");  // ignored
    for (size_t i = 0; i < n; ++i) f64(0.25);
    end_array();
    b.str("VECTORS velocity float\n");
    for (size_t i = 0; i < n; ++i) { f32(r.vx[i]); f32(r.vy[i]); f32(r.vz[i]); }
    end_array();
    b.str("NORMALS nrm float\n");  // ignored
    for (size_t i = 0; i < n; ++i) { f32(0); f32(0); f32(1); }
    end_array();
    b.str("FIELD FieldData 2\nflags 2 " + std::to_string(n) + " int\n");
    for (size_t i = 0; i < n; ++i) { i32(7); i32(-7); }
    end_array();
    if (v5) b.str("METADATA\nINFORMATION 0\n\n");
    b.str("density 1 " + std::to_string(n) + " float\n");
    for (size_t i = 0; i < n; ++i) f32(r.density[i]);
    end_array();
  } else if (o.layout == 1) {
    b.str("SCALARS id unsigned_int 1\nLOOKUP_TABLE id_table\n");
    for (size_t i = 0; i < n; ++i) u32(uint32_t(r.id[i]));  // negative ids wrap: compared modulo 2^32 below
    end_array();
    b.str("FIELD FieldData 2\nvelocity 3 " + std::to_string(n) + " float\n");
    for (size_t i = 0; i < n; ++i) { f32(r.vx[i]); f32(r.vy[i]); f32(r.vz[i]); }
    end_array();
    b.str("density 1 " + std::to_string(n) + " float\n");
    for (size_t i = 0; i < n; ++i) f32(r.density[i]);
    end_array();
  } else {
    b.str("FIELD FieldData 2\nid 1 " + std::to_string(n) + " vtktypeint64\n");
    for (size_t i = 0; i < n; ++i) i64(r.id[i]);
    end_array();
    b.str("v 3 " + std::to_string(n) + " double\n");
    for (size_t i = 0; i < n; ++i) { f64(r.vx[i]); f64(r.vy[i]); f64(r.vz[i]); }
    end_array();
    b.str("SCALARS density float 1\n");  // no LOOKUP_TABLE line
    for (size_t i = 0; i < n; ++i) f32(r.density[i]);
    end_array();
  }
  return b.s;
}

// ------------------------------------------------------------------------------------------------
// VTK XML writer
// ------------------------------------------------------------------------------------------------
enum class Enc { ascii, binary, appended_raw, appended_b64 };

struct XmlOpt {
  Enc enc = Enc::binary;
  bool zlib = false;
  bool header64 = false;
  bool big_endian = false;
  bool polydata = false;
  bool double_points = false;
  std::vector<size_t> pieces = {1000};
  size_t block = 1000;  // zlib block size (small, so that arrays span many blocks)
};

inline std::string b64(const std::string& in) {
  static const char* a = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string o;
  size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    uint32_t v = uint32_t(uint8_t(in[i])) << 16 | uint32_t(uint8_t(in[i + 1])) << 8 | uint8_t(in[i + 2]);
    o += a[v >> 18]; o += a[(v >> 12) & 63]; o += a[(v >> 6) & 63]; o += a[v & 63];
  }
  if (i + 1 == in.size()) {
    uint32_t v = uint32_t(uint8_t(in[i])) << 16;
    o += a[v >> 18]; o += a[(v >> 12) & 63]; o += "==";
  } else if (i + 2 == in.size()) {
    uint32_t v = uint32_t(uint8_t(in[i])) << 16 | uint32_t(uint8_t(in[i + 1])) << 8;
    o += a[v >> 18]; o += a[(v >> 12) & 63]; o += a[(v >> 6) & 63]; o += '=';
  }
  return o;
}

struct XArr {
  std::string name, type;
  int ncomp = 1;
  std::string raw;    // binary values in the file's byte order
  std::string ascii;  // text values
};

inline std::string vtk_xml(const Ref& r, const XmlOpt& o) {
  const std::string dataset = o.polydata ? "PolyData" : "UnstructuredGrid";
  std::string appended;
  auto header = [&](uint64_t v, Bytes& h) {
    if (o.header64) h.put(uint64_t(v)); else h.put(uint32_t(v));
  };
  // Encodes one array's payload (header + data) for inline binary / appended use.
  auto payload = [&](const std::string& data, bool base64) {
    Bytes h;
    h.be = o.big_endian;
    if (!o.zlib) {
      header(data.size(), h);
      return base64 ? b64(h.s + data) : h.s + data;  // VTK encodes header and data together
    }
    std::vector<std::string> blocks;
    for (size_t at = 0; at < data.size(); at += o.block) {
      std::string in = data.substr(at, o.block);
      uLongf len = compressBound(uLong(in.size()));
      std::string out(len, '\0');
      REQUIRE(compress2(reinterpret_cast<Bytef*>(out.data()), &len, reinterpret_cast<const Bytef*>(in.data()),
                        uLong(in.size()), 6) == Z_OK);
      out.resize(len);
      blocks.push_back(out);
    }
    header(blocks.size(), h);
    header(o.block, h);
    header(data.size() % o.block, h);
    std::string body;
    for (const auto& c : blocks) { header(c.size(), h); body += c; }
    return base64 ? b64(h.s) + b64(body) : h.s + body;  // compressed: header encoded separately
  };
  auto data_array = [&](const XArr& a, const std::string& extra = "") {
    std::string s = "<DataArray type=\"" + a.type + "\" Name=\"" + a.name + "\" NumberOfComponents=\"" +
                    std::to_string(a.ncomp) + "\" format=\"";
    switch (o.enc) {
      case Enc::ascii: return s + "ascii\">" + extra + "\n" + a.ascii + "\n</DataArray>\n";
      case Enc::binary: return s + "binary\">" + extra + "\n" + payload(a.raw, true) + "\n</DataArray>\n";
      default: {
        std::string off = std::to_string(appended.size());
        appended += payload(a.raw, o.enc == Enc::appended_b64);
        return s + "appended\" offset=\"" + off + "\"/>\n";
      }
    }
  };
  std::string xml = "<?xml version=\"1.0\"?>\n<VTKFile type=\"" + dataset + "\" version=\"1.0\" byte_order=\"" +
                    (o.big_endian ? "BigEndian" : "LittleEndian") + "\" header_type=\"" +
                    (o.header64 ? "UInt64" : "UInt32") + "\"" +
                    (o.zlib ? " compressor=\"vtkZLibDataCompressor\"" : "") + ">\n  <" + dataset + ">\n";
  size_t first = 0;
  for (size_t np : o.pieces) {
    auto make = [&](const std::string& name, const std::string& type, int nc, auto get) {
      XArr a;
      a.name = name; a.type = type; a.ncomp = nc;
      Bytes bb;
      bb.be = o.big_endian;
      std::string txt;
      for (size_t i = first; i < first + np; ++i)
        for (int c = 0; c < nc; ++c) {
          auto v = get(i, c);
          bb.put(v);
          if constexpr (std::is_floating_point_v<decltype(v)>) txt += (sizeof(v) == 8 ? fmt17(v) : fmt9(v));
          else txt += std::to_string(v);
          txt += ((i * nc + c) % 6 == 5) ? "\n" : " ";
        }
      a.raw = bb.s;
      a.ascii = txt;
      return a;
    };
    xml += "    <Piece NumberOfPoints=\"" + std::to_string(np) + "\" " +
           (o.polydata ? "NumberOfVerts=\"0\"" : "NumberOfCells=\"" + std::to_string(np) + "\"") + ">\n";
    xml += "      <PointData Scalars=\"density\">\n";
    xml += data_array(make("mass", "Float64", 1, [&](size_t, int) { return 0.5; }));
    xml += data_array(make("id", "Int32", 1, [&](size_t i, int) { return r.id[i]; }));
    xml += data_array(make("velocity", "Float32", 3, [&](size_t i, int c) {
      return c == 0 ? r.vx[i] : c == 1 ? r.vy[i] : r.vz[i];
    }));
    xml += data_array(make("density", "Float64", 1, [&](size_t i, int) { return double(r.density[i]); }));
    xml += "      </PointData>\n      <Points>\n";
    const std::string info =
        "<InformationKey name=\"L2_NORM_RANGE\" location=\"vtkDataArray\" length=\"2\"><Value index=\"0\">0</Value>"
        "<Value index=\"1\">3</Value></InformationKey>";
    if (o.double_points)
      xml += data_array(make("Points", "Float64", 3, [&](size_t i, int c) {
        return double(c == 0 ? r.x[i] : c == 1 ? r.y[i] : r.z[i]);
      }), info);
    else
      xml += data_array(make("Points", "Float32", 3, [&](size_t i, int c) {
        return c == 0 ? r.x[i] : c == 1 ? r.y[i] : r.z[i];
      }), info);
    xml += "      </Points>\n";
    if (!o.polydata) {
      xml += "      <Cells>\n";
      xml += data_array(make("connectivity", "Int64", 1, [&](size_t i, int) { return int64_t(i - first); }));
      xml += data_array(make("offsets", "Int64", 1, [&](size_t i, int) { return int64_t(i - first + 1); }));
      xml += data_array(make("types", "UInt8", 1, [&](size_t, int) { return uint8_t(1); }));
      xml += "      </Cells>\n";
    } else {
      xml += "      <Verts>\n      </Verts>\n";
    }
    xml += "    </Piece>\n";
    first += np;
  }
  xml += "  </" + dataset + ">\n";
  if (o.enc == Enc::appended_raw || o.enc == Enc::appended_b64)
    xml += std::string("  <AppendedData encoding=\"") + (o.enc == Enc::appended_raw ? "raw" : "base64") + "\">\n   _" +
           appended + "\n  </AppendedData>\n";
  xml += "</VTKFile>\n";
  return xml;
}


// ------------------------------------------------------------------------------------------------
// CSV writers
// ------------------------------------------------------------------------------------------------
inline std::string csv(const Ref& r, int variant) {
  std::ostringstream o;
  const size_t n = r.size();
  if (variant == 0) {  // ParaView "Save Data"
    o << "\"Points:0\",\"Points:1\",\"Points:2\",\"id\",\"Velocity:0\",\"Velocity:1\",\"Velocity:2\",\"density\"\n";
    for (size_t i = 0; i < n; ++i)
      o << fmt9(r.x[i]) << ',' << fmt9(r.y[i]) << ',' << fmt9(r.z[i]) << ',' << r.id[i] << ',' << fmt9(r.vx[i]) << ','
        << fmt9(r.vy[i]) << ',' << fmt9(r.vz[i]) << ',' << fmt9(r.density[i]) << '\n';
  } else if (variant == 1) {  // ';' with comments and blank lines, shuffled columns
    o << "# exported by a solver\n# units: m\n\nmass;pos_z;pos_y;pos_x;vx;vy;vz;DENSITY;ID\n";
    for (size_t i = 0; i < n; ++i) {
      if (i % 100 == 50) o << "# checkpoint\n\n";
      o << "0.5;" << fmt9(r.z[i]) << ';' << fmt9(r.y[i]) << ';' << fmt9(r.x[i]) << ';' << fmt9(r.vx[i]) << ';'
        << fmt9(r.vy[i]) << ';' << fmt9(r.vz[i]) << ';' << fmt9(r.density[i]) << ';' << r.id[i] << '\n';
    }
  } else if (variant == 2) {  // tab, CRLF, velocity_x names, no trailing newline
    o << "X\tY\tZ\tvelocity_x\tvelocity_y\tvelocity_z\trho\tid\r\n";
    for (size_t i = 0; i < n; ++i) {
      o << fmt9(r.x[i]) << '\t' << fmt9(r.y[i]) << '\t' << fmt9(r.z[i]) << '\t' << fmt9(r.vx[i]) << '\t'
        << fmt9(r.vy[i]) << '\t' << fmt9(r.vz[i]) << '\t' << fmt9(r.density[i]) << '\t' << r.id[i];
      if (i + 1 < n) o << "\r\n";
    }
  } else {  // whitespace, no header: index x y z
    for (size_t i = 0; i < n; ++i)
      o << i << "   " << fmt9(r.x[i]) << ' ' << fmt9(r.y[i]) << "\t " << fmt9(r.z[i]) << '\n';
  }
  return o.str();
}

// A jittered ball of ~2100 particles whose coordinates are multiples of 1/256 (|x| < 1): exact in
// float32 and in 9 significant decimal digits, so every ASCII format round-trips them exactly.
inline Ref ball_on_256_grid() {
  Ref r;
  uint64_t s = 12345;
  auto jitter = [&] {
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    return int(s >> 61) - 3;  // -3..4 (1/256 steps)
  };
  int n = 0;
  for (int k = -8; k <= 8; ++k)
    for (int j = -8; j <= 8; ++j)
      for (int i = -8; i <= 8; ++i) {
        if (i * i + j * j + k * k > 64) continue;
        r.x.push_back(float(16 * i + jitter()) / 256.0f);  // spacing 1/16 = 2r
        r.y.push_back(float(16 * j + jitter()) / 256.0f + 0.25f);
        r.z.push_back(float(16 * k + jitter()) / 256.0f - 0.125f);
        r.id.push_back(n++);
        r.vx.push_back(0.5f);
        r.vy.push_back(-1.0f);
        r.vz.push_back(0.0f);
        r.density.push_back(1000.0f);
      }
  return r;
}

}  // namespace readers2
