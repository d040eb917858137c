// readers2_fixtures.h — fixtures shared by test_readers2.cpp and test_vdb_points.cpp: the deterministic
// 1000-particle reference (same generator as test_readers.cpp), temp dirs, byte writers, block helpers.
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
#include <string>
#include <vector>

#include <unistd.h>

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

}  // namespace readers2
