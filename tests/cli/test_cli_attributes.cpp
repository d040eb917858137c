// --attributes end to end: particle velocity / density interpolated onto the vertices, stored
// as named Draco generic attributes with one quantization per frame, recorded in the manifest,
// bit-identical for any brick size, in-core or out-of-core and through the welded PLY export;
// with --mesh-smoothing they are the raw-position values carried through the second pass.
#include <catch2/catch.hpp>

#include <algorithm>
#include <map>
#include <nlohmann/json.hpp>

#include "attribute_particles.h"
#include "cache_helpers.h"
#include "cli_helpers.h"
#include "formats/draco_chunk.h"
#include "io/chunk_cache.h"
#include "io/verify.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

constexpr const char* kCommon = "-r 0.01 --quiet --overwrite --anchor -0.4137,-0.2,-0.35 ";

RunResult reconstruct(const fs::path& input, const fs::path& out, const std::string& extra) {
  return run_cli("reconstruct " + input.string() + " " + kCommon + "-o " + out.string() + " " +
                 extra);
}

const VertexAttribute* find_attr(const DecodedMesh& m, const std::string& name) {
  for (const VertexAttribute& a : m.attributes)
    if (a.name == name) return &a;
  return nullptr;
}

/// Every chunk of frame 0, decoded.
std::vector<DecodedMesh> decoded_chunks(const fs::path& dir) {
  ChunkCacheReader r(dir);
  std::vector<DecodedMesh> out;
  for (const ChunkRecord& c : r.manifest().frames.at(0).chunks)
    out.push_back(decode_draco_chunk(r.read_chunk_verified(c)));
  return out;
}

std::array<float, 3> swirl(float x, float y, float z) {
  return {std::sin(5.f * y), x * z * 10.f, 1.f - 2.f * x};
}

}  // namespace

TEST_CASE("attributes: a constant velocity field decodes to that velocity at every vertex",
          "[cli][attributes]") {
  fs::path d = fresh_dir("attr_const");
  const std::array<float, 3> v0 = {1.5f, -2.25f, 0.75f};
  write_attribute_ball(d / "p.ply", 0.15, 0.02, [&](float, float, float) { return v0; }, true);
  RunResult r = reconstruct(d / "p.ply", d / "c", "--attributes velocity,density --brick-cells 16");
  INFO(r.err);
  REQUIRE(r.code == 0);
  ChunkCacheReader cache(d / "c");
  const FrameRecord& f = cache.manifest().frames.at(0);
  REQUIRE(f.attributes.size() == 2);
  CHECK(f.attributes[0].name == "velocity");
  CHECK(f.attributes[0].components == 3);
  CHECK(f.attributes[0].bits == 16);
  CHECK(f.attributes[1].name == "density");
  CHECK(f.attributes[1].components == 1);
  CHECK(cache.manifest().header.parameters["attributes"] ==
        nlohmann::json::array({"velocity", "density"}));
  const float step = f.attributes[0].step();
  size_t vertices = 0;
  for (const DecodedMesh& m : decoded_chunks(d / "c")) {
    const VertexAttribute* v = find_attr(m, "velocity");
    REQUIRE(v);
    REQUIRE(v->components == 3);
    REQUIRE(v->values.size() == 3 * m.vertex_count());
    for (size_t i = 0; i < v->values.size(); ++i) REQUIRE(std::fabs(v->values[i] - v0[i % 3]) <= step);
    const VertexAttribute* rho = find_attr(m, "density");
    REQUIRE(rho);
    for (size_t i = 0; i < rho->values.size(); ++i) {
      // density = 1000 + 50 z lies within the frame's range (Shepard: convex combination)
      REQUIRE(rho->values[i] >= f.attributes[1].origin[0]);
      REQUIRE(rho->values[i] <= f.attributes[1].origin[0] + f.attributes[1].range);
    }
    vertices += m.vertex_count();
  }
  CHECK(vertices > 1000);
  RunResult info = run_cli("info " + (d / "c").string());
  CHECK(info.code == 0);
  CHECK(info.out.find("attribute velocity: 3 component(s)") != std::string::npos);
  CHECK(info.out.find("attribute density: 1 component(s)") != std::string::npos);
  RunResult ver = run_cli("verify " + (d / "c").string());
  INFO(ver.out);
  CHECK(ver.code == 0);
  fs::remove_all(d);
}

TEST_CASE("attributes: a linear field v = (x, 0, 0) is reproduced within 1.5 r at the surface",
          "[cli][attributes]") {
  // Shepard interpolation is exact for linear fields only where the weights are symmetric; at
  // the surface the support is one-sided, so the weighted mean x̄ of the particles shifts inward
  // by a fraction of the support R = 4r (measured: at most ~1.03 r on this ball). Asserted:
  // |v_x − x| ≤ 1.5 r at every vertex, and the mean error over the (symmetric) ball ≤ 0.05 r.
  fs::path d = fresh_dir("attr_linear");
  write_attribute_ball(d / "p.ply", 0.15, 0.02,
                       [](float x, float, float) { return std::array<float, 3>{x, 0.f, 0.f}; },
                       false);
  RunResult r = reconstruct(d / "p.ply", d / "c", "--attributes velocity --brick-cells 16");
  INFO(r.err);
  REQUIRE(r.code == 0);
  const DecodedMesh m = welded(d / "c");
  const VertexAttribute* v = find_attr(m, "velocity");
  REQUIRE(v);
  REQUIRE(m.attributes.size() == 1);
  double worst = 0, mean = 0;
  for (size_t i = 0; i < m.vertex_count(); ++i) {
    const double e = double(v->values[3 * i]) - double(m.positions[3 * i]);
    worst = std::max(worst, std::fabs(e));
    mean += e;
    REQUIRE(v->values[3 * i + 1] == 0.f);
    REQUIRE(v->values[3 * i + 2] == 0.f);
  }
  mean /= double(m.vertex_count());
  INFO("max |v_x - x| = " << worst << ", mean " << mean);
  CHECK(worst <= 0.015);
  CHECK(std::fabs(mean) <= 0.0005);
  CHECK(worst > 0.0);  // the surface bias exists: the check above is not vacuous
  fs::remove_all(d);
}

TEST_CASE("attributes: bricked output equals one brick bit for bit, chunks and welded PLY",
          "[cli][attributes]") {
  fs::path d = fresh_dir("attr_bricks");
  write_attribute_ball(d / "p.ply", 0.15, 0.02, swirl, true, {0.013, -0.02, 0.007});
  const std::string attrs = "--attributes velocity,density ";
  RunResult r0 = reconstruct(d / "p.ply", d / "ref", attrs + "--brick-cells 1024 --merged " +
                                                         (d / "ref.ply").string());
  INFO(r0.err);
  REQUIRE(r0.code == 0);
  const DecodedMesh ref = welded(d / "ref");
  REQUIRE(ref.attributes.size() == 2);
  const std::string ref_ply = slurp(d / "ref.ply");
  CHECK(ref_ply.find("property float vx\nproperty float vy\nproperty float vz\n"
                     "property float density\n") != std::string::npos);
  for (int b : {8, 16, 17}) {
    INFO("brick " << b);
    const fs::path out = d / (std::string("b") + std::to_string(b));
    RunResult r = reconstruct(d / "p.ply", out, attrs + "--brick-cells " + std::to_string(b) +
                                                    " --merged " + (d / "m.ply").string());
    INFO(r.err);
    REQUIRE(r.code == 0);
    const DecodedMesh m = welded(out);
    CHECK(m.positions == ref.positions);
    CHECK(m.triangles == ref.triangles);
    REQUIRE(m.attributes.size() == 2);
    CHECK(m.attributes[0] == ref.attributes[0]);
    CHECK(m.attributes[1] == ref.attributes[1]);
    CHECK(slurp(d / "m.ply") == ref_ply);
    VerifyReport rep = verify_cache(out);
    for (const VerifyFault& f : rep.faults) INFO(f.file << ": " << f.what);
    CHECK(rep.ok());
    CHECK(rep.shared_vertices > 100);
    // Every chunk's own vertices carry the same values as the monolithic run at that position.
    std::map<std::array<float, 3>, std::array<float, 4>> by_pos;
    for (size_t i = 0; i < ref.vertex_count(); ++i)
      by_pos[{ref.positions[3 * i], ref.positions[3 * i + 1], ref.positions[3 * i + 2]}] = {
          ref.attributes[0].values[3 * i], ref.attributes[0].values[3 * i + 1],
          ref.attributes[0].values[3 * i + 2], ref.attributes[1].values[i]};
    size_t mismatched = 0, seen = 0;
    for (const DecodedMesh& c : decoded_chunks(out)) {
      const VertexAttribute *v = find_attr(c, "velocity"), *rho = find_attr(c, "density");
      REQUIRE(v);
      REQUIRE(rho);
      for (size_t i = 0; i < c.vertex_count(); ++i) {
        auto it = by_pos.find({c.positions[3 * i], c.positions[3 * i + 1], c.positions[3 * i + 2]});
        if (it == by_pos.end()) continue;  // a vertex the weld dropped (none expected)
        ++seen;
        const std::array<float, 4> got = {v->values[3 * i], v->values[3 * i + 1],
                                          v->values[3 * i + 2], rho->values[i]};
        mismatched += got != it->second;
      }
    }
    CHECK(seen >= ref.vertex_count());
    CHECK(mismatched == 0);
  }
  fs::remove_all(d);
}

TEST_CASE("attributes: out-of-core chunks equal in-core chunks byte for byte",
          "[cli][attributes][outofcore]") {
  fs::path d = fresh_dir("attr_ooc");
  // ~41k particles carrying 28 bytes each (1.1 MB). The limit is derived from the in-core
  // run's per-brick bytes pb so that the planner's room (7/8 of limit − 40 MiB) holds one brick
  // plus 0.3 MB: fewer bytes than the bins, which are spilled when binning ends.
  const size_t n = write_attribute_ball(d / "p.ply", 0.3, 0.014, swirl, true);
  REQUIRE(n > 30000);
  REQUIRE(n <= 50000);
  const std::string attrs = "--attributes velocity,density --brick-cells 32 ";
  RunResult a = reconstruct(d / "p.ply", d / "in", attrs + "--stats-json " + (d / "in.json").string());
  INFO(a.err);
  REQUIRE(a.code == 0);
  const uint64_t pb = nlohmann::json::parse(slurp(d / "in.json"))["frames"][0]["memory"]
                          ["per_brick_bytes"].get<uint64_t>();
  const uint64_t limit = (40ull << 20) + (pb + 300000) * 8 / 7 + 8;
  RunResult b = reconstruct(d / "p.ply", d / "ooc", attrs + "--memory-limit " +
                                                        std::to_string(limit) + " --stats-json " +
                                                        (d / "ooc.json").string());
  INFO(b.err);
  REQUIRE(b.code == 0);
  const auto in = nlohmann::json::parse(slurp(d / "in.json"));
  const auto ooc = nlohmann::json::parse(slurp(d / "ooc.json"));
  CHECK(in["frames"][0]["spill"]["flushes"] == 0);
  CHECK(ooc["frames"][0]["spill"]["flushes"].get<int>() > 0);
  const auto h = chunk_hashes(d / "in");
  REQUIRE(h.size() > 10);
  CHECK(h == chunk_hashes(d / "ooc"));
  fs::remove_all(d);
}

TEST_CASE("attributes: missing and unknown attributes, resume with other attributes",
          "[cli][attributes]") {
  fs::path d = fresh_dir("attr_bad");
  write_attribute_ball(d / "nov.ply", 0.08, 0.02, nullptr, false);
  RunResult r = reconstruct(d / "nov.ply", d / "c", "--attributes velocity");
  CHECK(r.code == 1);
  CHECK(count_lines(r.err) == 1);
  CHECK(r.err.find("'velocity'") != std::string::npos);
  CHECK(r.err.find("nov.ply") != std::string::npos);
  CHECK_FALSE(fs::exists(d / "c" / "manifest.json"));
  r = reconstruct(d / "nov.ply", d / "c", "--attributes density");
  CHECK(r.code == 1);
  CHECK(r.err.find("'density'") != std::string::npos);
  // Built-in scenes carry no velocity either.
  r = run_cli("reconstruct scene:ball:2000 -r 0.01 --quiet -o " + (d / "s").string() +
              " --attributes velocity");
  CHECK(r.code == 1);
  CHECK(r.err.find("'velocity'") != std::string::npos);
  // Unknown names are a command-line error.
  r = reconstruct(d / "nov.ply", d / "c", "--attributes pressure");
  CHECK(r.code == 2);
  CHECK_FALSE(fs::exists(d / "c" / "manifest.json"));

  // The parameters hash covers --attributes: resuming with others is refused.
  write_attribute_ball(d / "v.ply", 0.08, 0.02, swirl, true);
  r = reconstruct(d / "v.ply", d / "c", "");
  REQUIRE(r.code == 0);
  r = run_cli("reconstruct " + (d / "v.ply").string() + " -r 0.01 --quiet --anchor "
              "-0.4137,-0.2,-0.35 -o " + (d / "c").string() + " --resume --attributes velocity");
  CHECK(r.code == 1);
  CHECK(r.err.find("other parameters") != std::string::npos);
  fs::remove_all(d);
}

TEST_CASE("attributes: with --mesh-smoothing 3 they are the raw-position values, seam-exact",
          "[cli][attributes][meshsmooth]") {
  fs::path d = fresh_dir("attr_smooth");
  write_attribute_ball(d / "p.ply", 0.15, 0.02, swirl, true, {0.013, -0.02, 0.007});
  const std::string attrs = "--attributes velocity,density ";
  RunResult r = reconstruct(d / "p.ply", d / "raw", attrs + "--brick-cells 16");
  REQUIRE(r.code == 0);
  r = reconstruct(d / "p.ply", d / "ref", attrs + "--mesh-smoothing 3 --brick-cells 1024");
  INFO(r.err);
  REQUIRE(r.code == 0);
  const DecodedMesh raw = welded(d / "raw"), ref = welded(d / "ref");
  REQUIRE(ref.attributes.size() == 2);
  CHECK(ref.positions != raw.positions);  // smoothing moved the vertices
  // Same vertices (no weld merges), same per-vertex values: compare sorted value tuples.
  auto tuples = [](const DecodedMesh& m) {
    std::vector<std::array<float, 4>> t;
    for (size_t i = 0; i < m.vertex_count(); ++i)
      t.push_back({m.attributes[0].values[3 * i], m.attributes[0].values[3 * i + 1],
                   m.attributes[0].values[3 * i + 2], m.attributes[1].values[i]});
    std::sort(t.begin(), t.end());
    return t;
  };
  REQUIRE(raw.vertex_count() == ref.vertex_count());
  CHECK(tuples(raw) == tuples(ref));
  r = reconstruct(d / "p.ply", d / "b8", attrs + "--mesh-smoothing 3 --brick-cells 8");
  REQUIRE(r.code == 0);
  const DecodedMesh m = welded(d / "b8");
  CHECK(m.positions == ref.positions);
  CHECK(m.triangles == ref.triangles);
  CHECK(m.attributes == ref.attributes);
  CHECK(verify_cache(d / "b8").ok());
  fs::remove_all(d);
}
