// Mesh cache I/O: atomic writes, manifest schema round trip and validation errors, the chunk
// cache writer's refusal rules and overwrite hygiene, verified reads, welded frames, export.
#include <catch2/catch.hpp>

#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "engine/error.h"
#include "engine/mesh/mesh_topology.h"
#include "engine/quantization.h"
#include "formats/draco_chunk.h"
#include "io/atomic_file.h"
#include "io/chunk_cache.h"
#include "io/manifest.h"
#include "io/mesh_export.h"
#include "tests/io/cache_test_meshes.h"

using namespace surfstream;
using namespace surfstream::cachetest;
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct TempDir {
  fs::path path;
  TempDir() {
    static std::atomic<int> n{0};
    path = fs::temp_directory_path() /
           ("surfstream_cache_test_" + std::to_string(::getpid()) + "_" + std::to_string(n++));
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::permissions(path, fs::perms::owner_all, fs::perm_options::add, ec);
    fs::remove_all(path, ec);
  }
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void spit(const fs::path& p, const std::string& s) {
  std::ofstream out(p, std::ios::binary);
  out << s;
}

size_t count_temp_files(const fs::path& dir) {
  size_t n = 0;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (is_atomic_temp_name(e.path().filename().string())) ++n;
  return n;
}

template <class F>
std::string error_of(F&& f, Stage expected) {
  try {
    f();
  } catch (const Error& e) {
    CHECK(e.stage() == expected);
    std::string m = e.what();
    CHECK(m.find('\n') == std::string::npos);
    return m;
  }
  FAIL("expected surfstream::Error");
  return {};
}

ManifestHeader test_header() {
  ManifestHeader h;
  h.units = "m";
  h.up_axis = "y";
  h.fps = 30.0;
  h.lattice.anchor = {0.1, -1.0 / 3.0, 12345.678901234567};
  h.lattice.dx = 0.01;
  h.brick_cells = 32;
  h.method = "zb05";
  h.parameters = {{"radius", 0.025}, {"smoothing", {{"passes", 2}, {"kind", "laplace"}}}};
  return h;
}

Quantization test_quant(double lo = -2.0) {
  return make_quantization(Lattice{{0, 0, 0}, 0.01}, {lo, lo, lo}, {2, 2, 2});
}

}  // namespace

TEST_CASE("atomic_file: writes, replaces, leaves no temp files", "[cache][atomic]") {
  TempDir d;
  const fs::path p = d.path / "out.bin";
  write_file_atomic(p, std::string_view("first"));
  CHECK(slurp(p) == "first");
  std::vector<uint8_t> bytes{1, 2, 3, 0, 255};
  write_file_atomic(p, bytes);
  CHECK(slurp(p) == std::string("\x01\x02\x03\x00\xff", 5));
  write_file_atomic(p, [](std::ostream& os) {
    for (int i = 0; i < 300000; ++i) os << i << '\n';  // > 1 MiB through the streambuf
  });
  CHECK(slurp(p).size() > (1u << 20));
  CHECK(count_temp_files(d.path) == 0);

  // A throwing callback leaves the old file and no temp file behind.
  write_file_atomic(p, std::string_view("keep"));
  CHECK_THROWS_AS(write_file_atomic(p, [](std::ostream& os) {
                    os << "partial";
                    throw std::runtime_error("boom");
                  }),
                  std::runtime_error);
  CHECK(slurp(p) == "keep");
  CHECK(count_temp_files(d.path) == 0);

  // Missing directory: one-line output error naming the path.
  const std::string m = error_of(
      [&] { write_file_atomic(d.path / "nope" / "x.bin", std::string_view("x")); }, Stage::output);
  CHECK(m.find("nope") != std::string::npos);
  CHECK(m.find("No such file") != std::string::npos);

  CHECK(is_atomic_temp_name("manifest.json.tmp.123.4"));
  CHECK_FALSE(is_atomic_temp_name("manifest.json"));
  CHECK_FALSE(is_atomic_temp_name("a.tmp.x.1"));
}

TEST_CASE("manifest: round trip is exact, shared quantization goes top-level",
          "[cache][manifest]") {
  TempDir d;
  Manifest m;
  m.header = test_header();
  for (int64_t idx : {36, 2}) {
    FrameRecord f;
    f.index = idx;
    f.source = "in/frame_" + std::to_string(idx) + ".bgeo";
    f.complete = true;
    f.particles = 1234567;
    f.dropped_outside_clip = 3;
    f.dropped_invalid = 1;
    f.quantization = test_quant();
    ChunkRecord c;
    c.brick = {1, -2, 3};
    c.file = chunk_file_name(idx, c.brick);
    c.vertices = 10;
    c.triangles = 16;
    c.bytes = 99;
    c.bbox = {{{0.1f, -0.2f, 1.0f / 3.0f}, {0.7f, 0.3f, 0.9f}}};
    c.xxh64 = 0x0123456789abcdefULL;
    ChunkRecord c2 = c;
    c2.brick = {0, 5, 5};
    c2.file = chunk_file_name(idx, c2.brick);
    f.chunks = {c, c2};
    f.empty_bricks = {{2, 2, 2}, {-1, 0, 0}};
    m.frames.push_back(f);
  }
  const fs::path p = d.path / "manifest.json";
  write_manifest_atomic(p, m);
  json j = json::parse(slurp(p));
  CHECK(j["format"] == "surfstream-mesh-cache");
  CHECK(j["version"] == 1);
  CHECK(j.contains("quantization"));
  CHECK(j["frames"][0]["index"] == 2);  // sorted by index
  CHECK_FALSE(j["frames"][0].contains("quantization"));
  CHECK(j["frames"][0]["chunks"][0]["brick"] == json::array({0, 5, 5}));  // sorted by brick
  CHECK(j["frames"][0]["chunks"][1]["xxh64"] == "0123456789abcdef");
  CHECK(j["frames"][0]["empty_bricks"][0] == json::array({-1, 0, 0}));
  CHECK(j["parameters_hash"] == parameters_hash(m.header.parameters));
  CHECK(j["parameters_hash"].get<std::string>().size() == 16);

  Manifest r = read_manifest(p);
  CHECK(r.header.units == m.header.units);
  CHECK(r.header.up_axis == m.header.up_axis);
  CHECK(r.header.fps == m.header.fps);
  CHECK(r.header.lattice.anchor == m.header.lattice.anchor);
  CHECK(r.header.lattice.dx == m.header.lattice.dx);
  CHECK(r.header.parameters == m.header.parameters);
  REQUIRE(r.frames.size() == 2);
  CHECK(r.frames[0].index == 2);
  CHECK(r.frames[1].index == 36);
  const FrameRecord& f = *r.find_frame(36);
  REQUIRE(f.quantization);
  CHECK(same(*f.quantization, test_quant()));
  CHECK(f.chunks.size() == 2);
  CHECK(f.chunks[1] == m.frames[0].chunks[0]);  // bbox floats, hash, counts exact
  CHECK(f.particles == 1234567);
  CHECK(f.source == "in/frame_36.bgeo");

  // Differing quantization: no top-level one, every frame carries its own.
  m.frames[1].quantization = test_quant(-3.0);
  write_manifest_atomic(p, m);
  j = json::parse(slurp(p));
  CHECK_FALSE(j.contains("quantization"));
  CHECK(j["frames"][0].contains("quantization"));
  CHECK(j["frames"][1].contains("quantization"));
  r = read_manifest(p);
  CHECK(same(*r.find_frame(2)->quantization, test_quant(-3.0)));
  CHECK(same(*r.find_frame(36)->quantization, test_quant()));

  // Null metadata round-trips as null.
  m.header.units.reset();
  m.header.up_axis.reset();
  m.header.fps.reset();
  write_manifest_atomic(p, m);
  j = json::parse(slurp(p));
  CHECK(j["units"].is_null());
  CHECK(j["fps"].is_null());
  r = read_manifest(p);
  CHECK_FALSE(r.header.units);
  CHECK_FALSE(r.header.fps);
}

TEST_CASE("manifest: malformed files give one-line input errors", "[cache][manifest]") {
  TempDir d;
  Manifest m;
  m.header = test_header();
  FrameRecord f;
  f.index = 1;
  f.complete = true;
  f.quantization = test_quant();
  ChunkRecord c;
  c.file = chunk_file_name(1, c.brick);
  f.chunks = {c};
  m.frames = {f};
  json good;
  to_json(good, m);
  const fs::path p = d.path / "manifest.json";

  auto expect = [&](const std::string& text, const std::string& needle) {
    spit(p, text);
    const std::string msg = error_of([&] { read_manifest(p); }, Stage::input);
    INFO(msg);
    CHECK(msg.find(p.string()) != std::string::npos);
    CHECK(msg.find(needle) != std::string::npos);
  };
  auto edited = [&](auto&& edit) {
    json j = good;
    edit(j);
    return j.dump();
  };
  expect("{ not json", "not valid JSON");
  expect("[]", "expected a JSON object");
  expect(edited([](json& j) { j["format"] = "something-else"; }), "not a surfstream mesh cache");
  expect(edited([](json& j) { j.erase("format"); }), "format");
  expect(edited([](json& j) { j["version"] = 3; }), "unsupported version 3");  // 2: points
  expect(edited([](json& j) { j["lattice"].erase("cell_size"); }), "lattice.cell_size: missing");
  expect(edited([](json& j) { j["lattice"]["anchor"] = {1, 2}; }), "lattice.anchor");
  expect(edited([](json& j) { j["parameters"]["radius"] = 0.5; }), "parameters_hash");
  expect(edited([](json& j) { j["frames"][0]["chunks"][0]["file"] = "../../etc/passwd"; }),
         "relative path");
  expect(edited([](json& j) { j["frames"][0]["chunks"][0]["xxh64"] = "xyz"; }), "xxh64");
  expect(edited([](json& j) { j["frames"][0].erase("complete"); }), "frames[0].complete");
  expect(edited([](json& j) { j["frames"][0]["particles"] = -1; }), "frames[0].particles");
  expect(edited([](json& j) { j["quantization"]["bits"] = 99; }), "quantization.bits");
  expect(edited([](json& j) { j["frames"].push_back(j["frames"][0]); }), "duplicate frame");
  CHECK_NOTHROW((spit(p, good.dump()), read_manifest(p)));
  const std::string msg =
      error_of([&] { read_manifest(d.path / "missing.json"); }, Stage::input);
  CHECK(msg.find("missing.json") != std::string::npos);
}

TEST_CASE("chunk cache: refuses existing caches and files, overwrite keeps user files",
          "[cache][writer]") {
  TempDir d;
  const fs::path out = d.path / "out";
  {
    ChunkCacheWriter w(out, false, test_header());
    CHECK(fs::exists(out / "manifest.json"));
  }
  std::string m = error_of([&] { ChunkCacheWriter w(out, false, test_header()); }, Stage::output);
  CHECK(m.find("already holds a surfstream cache (use --overwrite") != std::string::npos);
  CHECK(m.find(out.string()) != std::string::npos);

  // Populate, add user files, overwrite: only cache files disappear.
  {
    ChunkCacheWriter w(out, true, test_header());
    SimpleMesh s = cube_grid(2);
    Quantization q = make_quantization(Lattice{{0, 0, 0}, 0.1}, {0, 0, 0}, {1, 1, 1});
    std::vector<uint8_t> drc = encode_draco_chunk(to_brick(s), q);
    FrameRecord f;
    f.index = 7;
    f.quantization = q;
    f.chunks.push_back(w.write_chunk(7, {0, 0, 0}, drc, 26, 48, {}));
    w.complete_frame(f);
  }
  CHECK(fs::exists(out / "frames/000007/b_0_0_0.drc"));
  spit(out / "notes.txt", "mine");
  spit(out / "frames/000007/user.txt", "mine too");
  spit(out / "manifest.json.tmp.1.2", "stale temp");
  {
    ChunkCacheWriter w(out, true, test_header());
    CHECK(w.manifest().frames.empty());
  }
  CHECK(fs::exists(out / "notes.txt"));
  CHECK(fs::exists(out / "frames/000007/user.txt"));
  CHECK_FALSE(fs::exists(out / "frames/000007/b_0_0_0.drc"));
  CHECK_FALSE(fs::exists(out / "manifest.json.tmp.1.2"));
  CHECK(read_manifest(out / "manifest.json").frames.empty());

  // OUTDIR is a regular file.
  spit(d.path / "afile", "x");
  m = error_of([&] { ChunkCacheWriter w(d.path / "afile", false, test_header()); }, Stage::output);
  CHECK(m.find("exists and is not a directory") != std::string::npos);

  // Not writable (root ignores permissions, so only checked as a normal user).
  if (::geteuid() != 0) {
    const fs::path ro = d.path / "ro";
    fs::create_directories(ro);
    fs::permissions(ro, fs::perms::owner_read | fs::perms::owner_exec);
    m = error_of([&] { ChunkCacheWriter w(ro, false, test_header()); }, Stage::output);
    CHECK(m.find("not writable") != std::string::npos);
    m = error_of([&] { ChunkCacheWriter w(ro / "sub", false, test_header()); }, Stage::output);
    fs::permissions(ro, fs::perms::owner_all);
  }
}

TEST_CASE("chunk cache: frames round trip, verified reads, welded frames, export",
          "[cache][writer][reader]") {
  TempDir d;
  const fs::path out = d.path / "cache";
  SimpleMesh s = sphere(9, 0.8f, {0.1f, 0.2f, 0.3f});
  const size_t nt = s.triangles.size() / 3;
  Quantization q = make_quantization(Lattice{{0, 0, 0}, 0.02}, {-1, -1, -1}, {1.5, 1.5, 1.5});
  {
    ChunkCacheWriter w(out, false, test_header());
    for (int64_t frame : {5, 3}) {
      FrameRecord f;
      f.index = frame;
      f.source = "sim/" + std::to_string(frame) + ".bgeo";
      f.particles = 1000;
      f.quantization = q;
      const Index3 bricks[3] = {{1, 0, 0}, {0, 0, 0}, {-1, 2, 0}};
      const size_t cut[4] = {0, nt / 3, 2 * nt / 3, nt};
      for (int b = 0; b < 3; ++b) {
        BrickMesh part = sub_mesh(s, cut[b], cut[b + 1]);
        std::vector<uint8_t> drc = encode_draco_chunk(part, q);
        f.chunks.push_back(
            w.write_chunk(frame, bricks[b], drc, part.vertex_count(), part.triangle_count(), {}));
      }
      f.empty_bricks = {{9, 9, 9}};
      w.complete_frame(f);
    }
    CHECK(w.manifest().frames.size() == 2);
    CHECK(w.manifest().frames[0].index == 3);
    CHECK(w.manifest().frames[0].complete);
    CHECK(w.manifest().frames[0].chunks[0].brick == Index3{-1, 2, 0});

    // A frame naming a chunk that was never written is refused.
    FrameRecord bad;
    bad.index = 9;
    ChunkRecord ghost;
    ghost.brick = {0, 0, 0};
    ghost.file = chunk_file_name(9, ghost.brick);
    ghost.bytes = 10;
    bad.chunks = {ghost};
    const std::string m = error_of([&] { w.complete_frame(bad); }, Stage::output);
    CHECK(m.find("b_0_0_0.drc") != std::string::npos);
  }
  CHECK(count_temp_files(out) == 0);

  ChunkCacheReader r(out);
  REQUIRE(r.manifest().frames.size() == 2);
  json j = json::parse(slurp(out / "manifest.json"));
  CHECK(j.contains("quantization"));
  for (const FrameRecord& f : r.manifest().frames) {
    CHECK(f.complete);
    for (const ChunkRecord& c : f.chunks) CHECK(r.read_chunk_verified(c).size() == c.bytes);
  }
  DecodedMesh mesh = r.load_frame_welded(5);
  MeshReport rep = analyze_mesh(mesh.positions, mesh.triangles);
  CHECK(rep.closed_manifold);
  CHECK(rep.euler == 2);
  CHECK(rep.triangles == nt);
  CHECK(mesh.vertex_count() == s.positions.size() / 3);
  CHECK_THROWS_AS(r.load_frame_welded(4), Error);

  // Export.
  export_mesh(out, -1, d.path / "m.ply");
  export_mesh(out, 5, d.path / "m.OBJ");
  const std::string ply = slurp(d.path / "m.ply");
  CHECK(ply.rfind("ply\nformat binary_little_endian 1.0\n", 0) == 0);
  const size_t hdr = ply.find("end_header\n") + 11;
  CHECK(ply.size() == hdr + mesh.vertex_count() * 12 + mesh.triangle_count() * 13);
  const std::string obj = slurp(d.path / "m.OBJ");
  CHECK(std::count(obj.begin(), obj.end(), 'f') >= long(mesh.triangle_count()));
  CHECK(obj.find("\nv ") != std::string::npos);
  std::string m = error_of([&] { export_mesh(out, 5, d.path / "m.stl"); }, Stage::settings);
  CHECK(m.find("m.stl") != std::string::npos);
  CHECK_FALSE(fs::exists(d.path / "m.stl"));
  CHECK(count_temp_files(d.path) == 0);

  // Corruption: flip one byte -> the verified read names the file.
  const ChunkRecord c = r.manifest().find_frame(5)->chunks[1];
  const fs::path cp = out / c.file;
  std::string bytes = slurp(cp);
  bytes[bytes.size() / 2] ^= 0x5a;
  spit(cp, bytes);
  m = error_of([&] { r.read_chunk_verified(c); }, Stage::input);
  CHECK(m.find(c.file) != std::string::npos);
  CHECK(m.find("corrupt") != std::string::npos);
  CHECK_THROWS_AS(r.load_frame_welded(5), Error);
  spit(cp, bytes.substr(0, 5));
  m = error_of([&] { r.read_chunk_verified(c); }, Stage::input);
  CHECK(m.find("bytes") != std::string::npos);
  CHECK_NOTHROW(r.load_frame_welded(3));

  // Not a cache.
  m = error_of([&] { ChunkCacheReader x(d.path); }, Stage::input);
  CHECK(m.find("manifest.json missing") != std::string::npos);
}

TEST_CASE("chunk cache: replacing a frame removes its orphaned chunks", "[cache][writer]") {
  TempDir d;
  ChunkCacheWriter w(d.path / "c", false, test_header());
  SimpleMesh s = cube_grid(2);
  Quantization q = make_quantization(Lattice{{0, 0, 0}, 0.1}, {0, 0, 0}, {1, 1, 1});
  std::vector<uint8_t> drc = encode_draco_chunk(to_brick(s), q);
  FrameRecord f;
  f.index = 0;
  f.quantization = q;
  f.chunks = {w.write_chunk(0, {0, 0, 0}, drc, 26, 48, {}), w.write_chunk(0, {1, 0, 0}, drc, 26, 48, {})};
  w.complete_frame(f);
  f.chunks.pop_back();
  w.complete_frame(f);
  CHECK(fs::exists(d.path / "c/frames/000000/b_0_0_0.drc"));
  CHECK_FALSE(fs::exists(d.path / "c/frames/000000/b_1_0_0.drc"));
  CHECK(w.manifest().frames.size() == 1);
  CHECK(w.manifest().frames[0].chunks.size() == 1);
}
