// ParticleReader::select_range (distributed reads, io/mpi/exchange.h): raw xyz, binary PLY with
// fixed vertex records, uncompressed BGEO and VTK XML with appended raw data (ranges crossing
// pieces) read exactly particles [first, first + count), in order; ASCII PLY, gzip BGEO and
// base64 VTK decline (nothing changed). Ranges that tile the file give the file.
#include <catch2/catch.hpp>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <unistd.h>
#include <zlib.h>

#include "io/input.h"

using namespace surfstream;
namespace fs = std::filesystem;

namespace {

fs::path temp_dir() {
  const fs::path d = fs::temp_directory_path() / ("surfstream_select_range_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

std::vector<float> read_x(ParticleReader& r, size_t block = 7) {
  std::vector<float> out;
  ParticleBlock b;
  while (size_t n = r.read(b, block))
    for (size_t i = 0; i < n; ++i) out.push_back(b.x[i]);
  return out;
}

// Big-endian bytes (BGEO).
struct Be {
  std::string s;
  template <class T>
  void put(T v) {
    unsigned char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    for (size_t i = sizeof(T); i-- > 0;) s += char(b[i]);
  }
};

// BGEO v5 with an id attribute: x = i.
std::string bgeo_bytes(int n) {
  Be b;
  b.s = "BgeoV";
  b.put(int32_t(5));
  for (int32_t v : {n, 0, 0, 0, 1, 0, 0, 0}) b.put(v);
  b.put(uint16_t(2)); b.s += "id"; b.put(uint16_t(1)); b.put(int32_t(1)); b.put(int32_t(0));
  for (int i = 0; i < n; ++i) {
    b.put(float(i)); b.put(float(2 * i)); b.put(float(-i)); b.put(1.0f); b.put(int32_t(i));
  }
  return b.s;
}

std::string base64(const std::string& in) {
  static const char* a = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (size_t i = 0; i < in.size(); i += 3) {
    uint32_t v = uint32_t(uint8_t(in[i])) << 16;
    if (i + 1 < in.size()) v |= uint32_t(uint8_t(in[i + 1])) << 8;
    if (i + 2 < in.size()) v |= uint8_t(in[i + 2]);
    out += a[v >> 18 & 63];
    out += a[v >> 12 & 63];
    out += i + 1 < in.size() ? a[v >> 6 & 63] : '=';
    out += i + 2 < in.size() ? a[v & 63] : '=';
  }
  return out;
}

// VTK XML PolyData, two pieces (600 + 400 points, x = i), appended raw (or base64: each array
// encoded on its own, offsets in characters, as VTK writes it) with the ids before the points.
std::string vtp_bytes(bool b64) {
  std::string data, xml = "<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"0.1\" "
                          "byte_order=\"LittleEndian\" header_type=\"UInt32\">\n<PolyData>\n";
  auto array = [&](const std::string& raw) {
    const size_t at = data.size();
    data += b64 ? base64(raw) : raw;
    return at;
  };
  int first = 0;
  for (int n : {600, 400}) {
    std::string ids, pos;
    auto put = [](std::string& s, const void* p, size_t k) { s.append(static_cast<const char*>(p), k); };
    uint32_t nb = uint32_t(4 * n);
    put(ids, &nb, 4);
    nb = uint32_t(12 * n);
    put(pos, &nb, 4);
    for (int i = first; i < first + n; ++i) {
      const float p[3] = {float(i), float(2 * i), float(-i)};
      put(ids, &i, 4);
      put(pos, p, 12);
    }
    const size_t id_at = array(ids), pos_at = array(pos);
    xml += "<Piece NumberOfPoints=\"" + std::to_string(n) +
           "\"><PointData><DataArray type=\"Int32\" Name=\"id\" format=\"appended\" offset=\"" +
           std::to_string(id_at) + "\"/></PointData><Points><DataArray type=\"Float32\" "
           "NumberOfComponents=\"3\" format=\"appended\" offset=\"" + std::to_string(pos_at) +
           "\"/></Points></Piece>\n";
    first += n;
  }
  xml += std::string("</PolyData>\n<AppendedData encoding=\"") + (b64 ? "base64" : "raw") + "\">\n_" + data;
  return xml + "\n</AppendedData>\n</VTKFile>\n";
}

}  // namespace

TEST_CASE("select_range: BGEO and VTK XML appended raw read their range, gzip and base64 decline",
          "[formats][select_range]") {
  const fs::path d = temp_dir();
  const int n = 1000;
  {
    std::ofstream(d / "p.bgeo", std::ios::binary) << bgeo_bytes(n);
    std::ofstream(d / "p.vtp", std::ios::binary) << vtp_bytes(false);
    std::ofstream(d / "b.vtp", std::ios::binary) << vtp_bytes(true);
    const std::string b = bgeo_bytes(n);
    gzFile gz = gzopen((d / "z.bgeo").c_str(), "wb");
    REQUIRE(gz);
    REQUIRE(gzwrite(gz, b.data(), unsigned(b.size())) == int(b.size()));
    gzclose(gz);
  }
  for (const char* name : {"p.bgeo", "p.vtp"}) {
    INFO(name);
    std::vector<float> all;
    // 3 ranges tile the file (the VTK ones cross the piece boundary at 600), then odd ones.
    const std::vector<std::pair<uint64_t, uint64_t>> ranges = {
        {0, 333}, {333, 666}, {666, 1000}, {599, 601}, {600, 1000}, {0, 0}, {1000, 1000}, {5, 995}};
    for (size_t r = 0; r < ranges.size(); ++r) {
      const auto [first, last] = ranges[r];
      auto rd = open_particle_file((d / name).string());
      REQUIRE(rd->select_range(first, last - first));
      ParticleBlock b;
      std::vector<float> x;
      while (size_t k = rd->read(b, 7))
        for (size_t i = 0; i < k; ++i) {
          x.push_back(b.x[i]);
          CHECK(b.id[i] == int64_t(b.x[i]));
          CHECK(b.y[i] == 2 * b.x[i]);
        }
      REQUIRE(x.size() == last - first);
      for (size_t i = 0; i < x.size(); ++i) CHECK(x[i] == float(first + i));
      if (r < 3) all.insert(all.end(), x.begin(), x.end());
    }
    REQUIRE(all.size() == size_t(n));
    auto rd = open_particle_file((d / name).string());
    CHECK_FALSE(rd->select_range(990, 11));  // past the end
    CHECK(read_x(*rd).size() == size_t(n));  // declined: nothing changed
  }
  for (const char* name : {"z.bgeo", "b.vtp"}) {
    INFO(name);
    auto rd = open_particle_file((d / name).string());
    CHECK_FALSE(rd->select_range(10, 20));
    const std::vector<float> x = read_x(*rd);  // declined: the whole file, as before
    REQUIRE(x.size() == size_t(n));
    for (int i = 0; i < n; ++i) CHECK(x[size_t(i)] == float(i));
  }
  fs::remove_all(d);
}

TEST_CASE("select_range: xyz and binary PLY read their range, ASCII PLY declines",
          "[formats][select_range]") {
  const fs::path d = temp_dir();
  const int n = 1000;
  {
    std::ofstream xyz(d / "p.xyz", std::ios::binary);
    std::ofstream ply(d / "p.ply", std::ios::binary);
    // An element before the vertices: its records are skipped by offset, not read.
    ply << "ply\nformat binary_little_endian 1.0\nelement camera 3\nproperty double f\n"
           "element vertex " << n << "\nproperty float x\nproperty float y\nproperty float z\n"
           "property int id\nend_header\n";
    for (int k = 0; k < 3; ++k) {
      const double f = k;
      ply.write(reinterpret_cast<const char*>(&f), 8);
    }
    for (int i = 0; i < n; ++i) {
      const float p[3] = {float(i), float(2 * i), float(-i)};
      const int32_t id = i;
      xyz.write(reinterpret_cast<const char*>(p), 12);
      ply.write(reinterpret_cast<const char*>(p), 12);
      ply.write(reinterpret_cast<const char*>(&id), 4);
    }
    std::ofstream ascii(d / "a.ply");
    ascii << "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
             "property float z\nend_header\n0 0 0\n1 1 1\n";
  }
  for (const char* name : {"p.xyz", "p.ply"}) {
    INFO(name);
    std::vector<float> all;
    for (int r = 0; r < 3; ++r) {
      auto rd = open_particle_file((d / name).string());
      const uint64_t first = uint64_t(n) * r / 3, last = uint64_t(n) * (r + 1) / 3;
      REQUIRE(rd->select_range(first, last - first));
      const std::vector<float> x = read_x(*rd);
      REQUIRE(x.size() == last - first);
      CHECK(x.front() == float(first));
      all.insert(all.end(), x.begin(), x.end());
    }
    REQUIRE(all.size() == size_t(n));
    for (int i = 0; i < n; ++i) CHECK(all[size_t(i)] == float(i));
    auto rd = open_particle_file((d / name).string());
    CHECK_FALSE(rd->select_range(990, 11));  // past the end
    CHECK(read_x(*rd).size() == size_t(n));  // declined: nothing changed
  }
  auto a = open_particle_file((d / "a.ply").string());
  CHECK_FALSE(a->select_range(1, 1));
  CHECK(read_x(*a).size() == 2);
  fs::remove_all(d);
}
