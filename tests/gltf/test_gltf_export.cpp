// GLB export: the container structure (magic, version, chunks, alignment), one Draco primitive
// per cache chunk with the chunk's bytes embedded verbatim and accessor counts/bounds equal to
// the decoded chunk, --all-frames naming, and the Khronos glTF-Validator (tests/gltf/validate.mjs,
// needs node + `npm ci --prefix tests/gltf`; a visible SKIP warning when either is missing).
#include <catch2/catch.hpp>

#include <cstring>
#include <nlohmann/json.hpp>

#include "../cli/attribute_particles.h"
#include "../cli/cli_helpers.h"
#include "engine/error.h"
#include "formats/draco_chunk.h"
#include "formats/gltf_writer.h"
#include "io/chunk_cache.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

uint32_t u32(const std::string& b, size_t at) {
  uint32_t v;
  std::memcpy(&v, b.data() + at, 4);
  return v;
}

struct Glb {
  json doc;
  std::string bin;
};

Glb parse_glb(const std::string& b) {
  REQUIRE(b.size() >= 28);
  CHECK(b.compare(0, 4, "glTF") == 0);
  CHECK(u32(b, 4) == 2);
  CHECK(u32(b, 8) == b.size());
  CHECK(b.size() % 4 == 0);
  const uint32_t jlen = u32(b, 12);
  CHECK(jlen % 4 == 0);
  CHECK(u32(b, 16) == 0x4E4F534Au);  // "JSON"
  REQUIRE(20 + size_t(jlen) <= b.size());
  Glb g;
  g.doc = json::parse(b.substr(20, jlen));  // throws on bad JSON (padding is spaces)
  const size_t at = 20 + jlen;
  if (at < b.size()) {
    REQUIRE(at + 8 <= b.size());
    const uint32_t blen = u32(b, at);
    CHECK(blen % 4 == 0);
    CHECK(u32(b, at + 4) == 0x004E4942u);  // "BIN\0"
    REQUIRE(at + 8 + blen == b.size());
    CHECK((at + 8) % 4 == 0);
    g.bin = b.substr(at + 8, blen);
  }
  return g;
}

fs::path reconstruct(const fs::path& d, const std::string& name, const std::string& extra) {
  const fs::path out = d / name;
  RunResult r = run_cli("reconstruct scene:dambreak:8000:jitter=0.3 -r 0.01 --quiet "
                        "--brick-cells 12 -o " + out.string() + " " + extra);
  INFO(r.err);
  REQUIRE(r.code == 0);
  return out;
}

/// Checks the GLB of `frame` against the cache: one primitive per chunk, bytes verbatim,
/// accessors from the decoded chunk.
void check_glb_against_cache(const fs::path& glb, const fs::path& cache, int64_t frame,
                             bool normals) {
  Glb g = parse_glb(slurp(glb));
  const json& d = g.doc;
  CHECK(d["asset"]["version"] == "2.0");
  CHECK(d["extensionsUsed"] == json::array({"KHR_draco_mesh_compression"}));
  CHECK(d["extensionsRequired"] == json::array({"KHR_draco_mesh_compression"}));
  REQUIRE(d["nodes"].size() == 1);
  REQUIRE(d["meshes"].size() == 1);
  CHECK(d["nodes"][0]["mesh"] == 0);
  CHECK(d["buffers"].size() == 1);
  CHECK(d["buffers"][0]["byteLength"].get<size_t>() <= g.bin.size());
  CHECK(g.bin.size() - d["buffers"][0]["byteLength"].get<size_t>() < 4);

  ChunkCacheReader reader(cache);
  const FrameRecord* f = reader.manifest().find_frame(frame);
  REQUIRE(f);
  const json& prims = d["meshes"][0]["primitives"];
  REQUIRE(prims.size() == f->chunks.size());
  REQUIRE(f->chunks.size() > 1);
  for (size_t i = 0; i < prims.size(); ++i) {
    INFO("chunk " << f->chunks[i].file);
    const std::vector<uint8_t> drc = reader.read_chunk_verified(f->chunks[i]);
    DracoAttributeIds ids;
    const DecodedMesh m = decode_draco_chunk(drc, &ids);
    const json& p = prims[i];
    CHECK(p.value("mode", 4) == 4);
    const json& ext = p["extensions"]["KHR_draco_mesh_compression"];
    const json& view = d["bufferViews"][ext["bufferView"].get<size_t>()];
    const size_t off = view["byteOffset"], len = view["byteLength"];
    CHECK(off % 4 == 0);
    REQUIRE(off + len <= g.bin.size());
    REQUIRE(len == drc.size());
    CHECK(std::memcmp(g.bin.data() + off, drc.data(), len) == 0);  // embedded verbatim
    CHECK(ext["attributes"]["POSITION"] == ids.position);
    CHECK(ids.position == 0);  // encode_draco_chunk adds POSITION first, NORMAL second
    const json& pos = d["accessors"][p["attributes"]["POSITION"].get<size_t>()];
    CHECK(!pos.contains("bufferView"));
    CHECK(pos["componentType"] == 5126);
    CHECK(pos["type"] == "VEC3");
    CHECK(pos["count"] == m.vertex_count());
    for (int a = 0; a < 3; ++a) {
      float lo = INFINITY, hi = -INFINITY;
      for (size_t v = 0; v < m.vertex_count(); ++v) {
        lo = std::min(lo, m.positions[3 * v + a]);
        hi = std::max(hi, m.positions[3 * v + a]);
      }
      CHECK(pos["min"][a].get<float>() == lo);
      CHECK(pos["max"][a].get<float>() == hi);
    }
    const json& idx = d["accessors"][p["indices"].get<size_t>()];
    CHECK(!idx.contains("bufferView"));
    CHECK(idx["count"] == m.triangles.size());
    CHECK(idx["type"] == "SCALAR");
    CHECK(idx["componentType"] == (m.vertex_count() <= 65535 ? 5123 : 5125));
    if (normals) {
      REQUIRE(!m.normals.empty());
      CHECK(ids.normal == 1);
      CHECK(ext["attributes"]["NORMAL"] == ids.normal);
      const json& nrm = d["accessors"][p["attributes"]["NORMAL"].get<size_t>()];
      CHECK(nrm["count"] == m.vertex_count());
      CHECK(nrm["type"] == "VEC3");
      CHECK(!nrm.contains("bufferView"));
    } else {
      CHECK(m.normals.empty());
      CHECK(!p["attributes"].contains("NORMAL"));
      CHECK(!ext["attributes"].contains("NORMAL"));
    }
  }
}

/// Runs the Khronos validator; returns false (after a visible WARN) when it is unavailable.
bool validate_with_khronos(const std::vector<fs::path>& files) {
  const fs::path dir = fs::path(SURFSTREAM_SOURCE_DIR) / "tests" / "gltf";
  if (std::system("node --version >/dev/null 2>&1") != 0) {
    WARN("SKIP gltf-validator: node is not installed (apt-get install nodejs npm)");
    return false;
  }
  if (!fs::exists(dir / "node_modules" / "gltf-validator" / "package.json") ||
      !fs::exists(dir / "node_modules" / "draco3d" / "package.json")) {
    WARN("SKIP gltf-validator: not installed (npm ci --prefix tests/gltf)");
    return false;
  }
  std::string cmd = "node " + (dir / "validate.mjs").string();
  for (const fs::path& f : files) cmd += " " + f.string();
  const fs::path log = fresh_dir("gltf_validator") / "report.txt";
  cmd += " >" + log.string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  const std::string report = slurp(log);
  INFO(report);
  CHECK(report.find("ERROR") == std::string::npos);
  CHECK(report.find("cannot validate") == std::string::npos);
  for (const fs::path& f : files) {  // both checks ran on every file
    CHECK(report.find("gltf-validator 2.0.0-dev.3.10: " + f.string() + ": 0 error(s)") !=
          std::string::npos);
    CHECK(report.find("draco3d: " + f.string() + ": ") != std::string::npos);
  }
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  return true;
}

}  // namespace

TEST_CASE("gltf: GLB embeds every chunk as a Draco primitive and passes the validator",
          "[gltf][cli]") {
  fs::path d = fresh_dir("gltf");
  std::vector<fs::path> glbs;
  for (bool normals : {false, true}) {
    INFO("normals " << normals);
    const std::string tag = normals ? "field" : "none";
    const fs::path cache =
        reconstruct(d, "cache_" + tag, normals ? "--normals field --up-axis z" : "");
    const fs::path glb = d / ("frame_" + tag + ".GLB");  // extension is case-insensitive
    RunResult r = run_cli("export " + cache.string() + " -o " + glb.string());
    INFO(r.err);
    REQUIRE(r.code == 0);
    check_glb_against_cache(glb, cache, ChunkCacheReader(cache).manifest().frames.at(0).index,
                            normals);
    const json doc = parse_glb(slurp(glb)).doc;
    CHECK(doc["nodes"][0].contains("rotation") == normals);  // --up-axis z -> rotated to +Y
    glbs.push_back(glb);
  }
  validate_with_khronos(glbs);
}

TEST_CASE("gltf: vertex attributes map to _VELOCITY / _DENSITY and pass the validator",
          "[gltf][cli][attributes]") {
  fs::path d = fresh_dir("gltf_attr");
  write_attribute_ball(d / "p.ply", 0.12, 0.02,
                       [](float x, float y, float z) {
                         return std::array<float, 3>{std::sin(5.f * y), x * z, 1.f - x};
                       },
                       true);
  const fs::path cache = d / "c";
  RunResult r = run_cli("reconstruct " + (d / "p.ply").string() +
                        " -r 0.01 --quiet --brick-cells 12 --attributes velocity,density -o " +
                        cache.string());
  INFO(r.err);
  REQUIRE(r.code == 0);
  const fs::path glb = d / "frame.glb";
  r = run_cli("export " + cache.string() + " -o " + glb.string());
  INFO(r.err);
  REQUIRE(r.code == 0);
  check_glb_against_cache(glb, cache, 0, false);
  const Glb g = parse_glb(slurp(glb));
  ChunkCacheReader reader(cache);
  const FrameRecord& f = reader.manifest().frames.at(0);
  const json& prims = g.doc["meshes"][0]["primitives"];
  REQUIRE(prims.size() == f.chunks.size());
  for (size_t i = 0; i < prims.size(); ++i) {
    DracoAttributeIds ids;
    const DecodedMesh m = decode_draco_chunk(reader.read_chunk_verified(f.chunks[i]), &ids);
    REQUIRE(m.attributes.size() == 2);
    REQUIRE(ids.generic.size() == 2);
    const json& p = prims[i];
    const json& ext = p["extensions"]["KHR_draco_mesh_compression"];
    for (int k = 0; k < 2; ++k) {
      const std::string sem = k == 0 ? "_VELOCITY" : "_DENSITY";
      INFO(sem);
      CHECK(ext["attributes"][sem] == ids.generic[k]);
      const json& acc = g.doc["accessors"][p["attributes"][sem].get<size_t>()];
      CHECK(acc["type"] == (k == 0 ? "VEC3" : "SCALAR"));
      CHECK(acc["componentType"] == 5126);
      CHECK(acc["count"] == m.vertex_count());
      CHECK(!acc.contains("bufferView"));
      const VertexAttribute& a = m.attributes[k];
      for (int c = 0; c < a.components; ++c) {
        float lo = INFINITY, hi = -INFINITY;
        for (size_t v = 0; v < m.vertex_count(); ++v) {
          lo = std::min(lo, a.values[v * a.components + c]);
          hi = std::max(hi, a.values[v * a.components + c]);
        }
        CHECK(acc["min"][c].get<float>() == lo);
        CHECK(acc["max"][c].get<float>() == hi);
      }
    }
  }
  validate_with_khronos({glb});
  fs::remove_all(d);
}

TEST_CASE("gltf: --all-frames writes one GLB per frame", "[gltf][cli]") {
  fs::path d = fresh_dir("gltf_all");
  // Two frames of raw float32 particles: a 14^3 block of particles, shifted per frame.
  for (int fr : {3, 4}) {
    std::ofstream f(d / ("p_" + std::to_string(fr) + ".xyz"), std::ios::binary);
    for (int i = 0; i < 14; ++i)
      for (int j = 0; j < 14; ++j)
        for (int k = 0; k < 14; ++k) {
          const float xyz[3] = {0.01f * i + 0.003f * fr, 0.01f * j, 0.011f * k};
          f.write(reinterpret_cast<const char*>(xyz), sizeof xyz);
        }
  }
  const fs::path cache = d / "seq";
  RunResult r;
  r = run_cli("reconstruct " + (d / "p_{}.xyz").string() + " --frames 3:4 -r 0.01 --quiet "
              "--brick-cells 12 -o " + cache.string());
  INFO(r.err);
  REQUIRE(r.code == 0);

  r = run_cli("export " + cache.string() + " --all-frames -o " + (d / "out_{:03}.glb").string());
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(r.out.find("out_003.glb") != std::string::npos);
  CHECK(r.out.find("out_004.glb") != std::string::npos);
  check_glb_against_cache(d / "out_003.glb", cache, 3, false);
  check_glb_against_cache(d / "out_004.glb", cache, 4, false);

  fs::create_directories(d / "dir");
  r = run_cli("export " + cache.string() + " --all-frames -o " + (d / "dir").string());
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(fs::exists(d / "dir" / "frame_000003.glb"));
  CHECK(fs::exists(d / "dir" / "frame_000004.glb"));

  r = run_cli("export " + cache.string() + " --all-frames -o " + (d / "x.glb").string());
  CHECK(r.code == 1);
  CHECK(r.err.find("frame pattern") != std::string::npos);
  r = run_cli("export " + cache.string() + " --all-frames --frame 3 -o " + (d / "dir").string());
  CHECK(r.code == 2);
  r = run_cli("export " + cache.string() + " -o " + (d / "x.stl").string());
  CHECK(r.code == 1);

  validate_with_khronos({d / "out_003.glb", d / "out_004.glb"});
}

TEST_CASE("gltf: a frame without chunks is a valid GLB with an empty node", "[gltf]") {
  const std::vector<GltfDracoPrimitive> none;
  const std::vector<uint8_t> b = build_glb_draco(none);
  Glb g = parse_glb(std::string(b.begin(), b.end()));
  CHECK(g.bin.empty());
  CHECK(!g.doc.contains("meshes"));
  CHECK(g.doc["nodes"].size() == 1);
  CHECK(!g.doc["nodes"][0].contains("mesh"));
  const std::vector<uint8_t> bad{'D', 'R', 'A', 'C', 'O'};
  CHECK_THROWS_AS(inspect_draco_chunk(bad), surfstream::Error);
}

TEST_CASE("gltf: --spray points are a POINTS primitive with plain accessors, validator passes",
          "[gltf][cli][spray]") {
  const fs::path d = fresh_dir("gltf_spray");
  const fs::path cache = reconstruct(d, "c", "--spray");
  ChunkCacheReader reader(cache);
  const int64_t frame = reader.manifest().frames.at(0).index;
  const PointSet pts = reader.load_frame_points(frame);
  REQUIRE(pts.size() > 5);
  const fs::path glb = d / "f.glb";
  REQUIRE(run_cli("export " + cache.string() + " -o " + glb.string()).code == 0);
  Glb g = parse_glb(slurp(glb));
  const json& doc = g.doc;
  REQUIRE(doc["nodes"].size() == 2);
  REQUIRE(doc["meshes"].size() == 2);
  CHECK(doc["scenes"][0]["nodes"] == json::array({0, 1}));
  CHECK(doc["nodes"][1]["mesh"] == 1);
  const json& prim = doc["meshes"][1]["primitives"][0];
  CHECK(prim["mode"] == 0);
  CHECK(!prim.contains("extensions"));
  CHECK(!prim.contains("indices"));
  // The accessors are the decoded points, verbatim.
  auto floats = [&](const char* semantic) {
    const json& acc = doc["accessors"][prim["attributes"][semantic].get<size_t>()];
    const json& view = doc["bufferViews"][acc["bufferView"].get<size_t>()];
    CHECK(acc["count"] == pts.size());
    std::vector<float> v(view["byteLength"].get<size_t>() / 4);
    std::memcpy(v.data(), g.bin.data() + view["byteOffset"].get<size_t>(), v.size() * 4);
    return v;
  };
  CHECK(floats("POSITION") == pts.positions);
  CHECK(floats("_RADIUS") == pts.radius);
  CHECK(!prim["attributes"].contains("_VELOCITY"));  // the built-in scenes carry none
  validate_with_khronos({glb});
  fs::remove_all(d);
}
