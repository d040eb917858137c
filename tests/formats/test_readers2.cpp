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

std::string fmt9(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}
std::string fmt17(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

// The baseline: a binary PLY read by the PLY reader at block size 7.
std::string ply_le(const Ref& r) {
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

std::string vtk_legacy(const Ref& r, const VtkOpt& o) {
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

std::string b64(const std::string& in) {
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

std::string vtk_xml(const Ref& r, const XmlOpt& o) {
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
std::string csv(const Ref& r, int variant) {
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
      bad("corrupt_zlib.vtu", s, "zlib error");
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
      s.replace(at, 20, "compressor=\"vtkLZ4DataCompressor\"");
      bad("lz4.vtu", s, "unsupported compressor");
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
