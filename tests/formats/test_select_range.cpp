// ParticleReader::select_range (distributed reads, io/mpi/exchange.h): raw xyz and binary PLY
// with fixed vertex records read exactly particles [first, first + count), in order, after any
// element before the vertices; ASCII PLY declines. Ranges that tile the file give the file.
#include <catch2/catch.hpp>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <unistd.h>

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

}  // namespace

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
