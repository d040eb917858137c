// Draco chunk codec: round trip within step/2, exact grid values, seam-exact decoding of two
// chunks sharing vertices, closedness after welding, determinism, degenerate/non-manifold
// input, and rejection of empty meshes and undecodable bytes. Hidden benchmark: [.draco-bench].
#include <catch2/catch.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <set>

#include "engine/error.h"
#include "engine/mesh/mesh_topology.h"
#include "engine/quantization.h"
#include "formats/draco_chunk.h"
#include "tests/io/cache_test_meshes.h"

using namespace surfstream;
using namespace surfstream::cachetest;

namespace {

Quantization quant_for(const std::vector<float>& p, double dx, std::array<double, 3> anchor = {}) {
  std::array<double, 3> lo{1e30, 1e30, 1e30}, hi{-1e30, -1e30, -1e30};
  for (size_t i = 0; i < p.size(); ++i) {
    lo[i % 3] = std::min(lo[i % 3], double(p[i]));
    hi[i % 3] = std::max(hi[i % 3], double(p[i]));
  }
  return make_quantization(Lattice{anchor, dx}, lo, hi);
}

/// What Draco's quantize + dequantize gives for x on axis a (float arithmetic as in Draco).
float expected_decoded(float x, const Quantization& q, int a) {
  const float inv = float((1u << q.bits) - 1) / q.range;
  const int32_t n = int32_t(std::floor((x - q.origin[a]) * inv + 0.5f));
  const float delta = q.range / float((1u << q.bits) - 1);
  return float(n) * delta + q.origin[a];
}

using P3 = std::array<float, 3>;
std::set<P3> position_set(const std::vector<float>& p) {
  std::set<P3> s;
  for (size_t i = 0; i < p.size(); i += 3) s.insert({p[i], p[i + 1], p[i + 2]});
  return s;
}

}  // namespace

TEST_CASE("draco: closed mesh round trip within step/2 and closed after welding",
          "[cache][draco]") {
  SimpleMesh s = sphere(12, 1.3f, {0.25f, -3.7f, 10.1f});
  BrickMesh m = to_brick(s);
  Quantization q = quant_for(s.positions, 0.05, {0.013, 0.7, -0.2});
  std::vector<uint8_t> bytes = encode_draco_chunk(m, q);
  REQUIRE(bytes.size() > 11);
  DecodedMesh d = decode_draco_chunk(bytes);
  CHECK(d.triangle_count() == m.triangle_count());
  CHECK(d.normals.empty());

  std::set<P3> expect;
  for (size_t v = 0; v < s.positions.size(); v += 3) {
    P3 e;
    for (int a = 0; a < 3; ++a) {
      e[a] = expected_decoded(s.positions[v + a], q, a);
      CHECK(std::fabs(double(e[a]) - double(s.positions[v + a])) <= 0.5 * q.step * (1 + 1e-6));
    }
    expect.insert(e);
  }
  CHECK(position_set(d.positions) == expect);

  WeldResult w = weld_by_position(d.positions, d.triangles);
  MeshReport r = analyze_mesh(w.positions, w.triangles);
  CHECK(r.closed_manifold);
  CHECK(r.euler == 2);
  CHECK(w.positions.size() == s.positions.size());
  MeshReport r0 = analyze_mesh(s.positions, s.triangles);
  CHECK(r.volume == Approx(r0.volume).epsilon(1e-3));  // orientation preserved
}

TEST_CASE("draco: tiny steps and offsets stay on the exact grid", "[cache][draco]") {
  // step dx/80 = 1.25e-7 < 1e-6: Draco 1.5.5's own "%f" formatting of the explicit
  // origin/range would move the grid by several steps; encode_draco_chunk must pass them exactly.
  SimpleMesh s = sphere(6, 0.002f, {0.0123457f, -0.0071f, 0.33333f});
  Quantization q = quant_for(s.positions, 1e-5);
  REQUIRE(q.step < 1e-6f);
  DecodedMesh d = decode_draco_chunk(encode_draco_chunk(to_brick(s), q));
  std::set<P3> expect;
  for (size_t v = 0; v < s.positions.size(); v += 3)
    expect.insert({expected_decoded(s.positions[v], q, 0), expected_decoded(s.positions[v + 1], q, 1),
                   expected_decoded(s.positions[v + 2], q, 2)});
  CHECK(position_set(d.positions) == expect);
  for (size_t i = 0; i < d.positions.size(); ++i) {
    const double n = (double(d.positions[i]) - double(q.origin[i % 3])) / double(q.step);
    // Up to float rounding of q·delta + origin (the step is not a power of two; here a float ulp
    // of the coordinate is ~0.25 step).
    const float x = d.positions[i], o = q.origin[i % 3];
    const double ulp = double(std::nextafter(std::fabs(x), INFINITY)) - std::fabs(x) +
                       double(std::nextafter(std::fabs(o), INFINITY)) - std::fabs(o);
    CHECK(std::fabs(n - std::round(n)) * double(q.step) <= 2.0 * ulp);
  }
}

TEST_CASE("draco: normals survive octahedral quantization", "[cache][draco]") {
  SimpleMesh s = sphere(8, 2.f, {0, 0, 0});
  BrickMesh m = to_brick(s);
  for (size_t v = 0; v < s.positions.size(); v += 3)
    for (int a = 0; a < 3; ++a) m.normals.push_back(s.positions[v + a] / 2.f);
  Quantization q = quant_for(s.positions, 0.1);
  DecodedMesh d = decode_draco_chunk(encode_draco_chunk(m, q));
  REQUIRE(d.normals.size() == d.positions.size());
  for (size_t v = 0; v < d.positions.size(); v += 3) {
    double dot = 0, len = 0;
    for (int a = 0; a < 3; ++a) {
      dot += d.normals[v + a] * d.positions[v + a] / 2.0;
      len += d.positions[v + a] * d.positions[v + a] / 4.0;
    }
    CHECK(dot / std::sqrt(len) > 0.9995);
  }
}

TEST_CASE("draco: two chunks sharing boundary vertices decode them identically",
          "[cache][draco]") {
  SimpleMesh s = sphere(10, 1.f, {0.5f, 0.5f, 0.5f});
  const size_t nt = s.triangles.size() / 3;
  BrickMesh a = sub_mesh(s, 0, nt / 2), b = sub_mesh(s, nt / 2, nt);
  Quantization q = quant_for(s.positions, 0.02);
  DecodedMesh da = decode_draco_chunk(encode_draco_chunk(a, q));
  DecodedMesh db = decode_draco_chunk(encode_draco_chunk(b, q));

  // Original float position -> decoded position, per chunk; shared ones must agree.
  auto decoded_of = [&](const BrickMesh& m, const DecodedMesh& d) {
    std::map<P3, P3> out;
    std::set<P3> dec = position_set(d.positions);
    for (size_t v = 0; v < m.positions.size(); v += 3) {
      P3 e{expected_decoded(m.positions[v], q, 0), expected_decoded(m.positions[v + 1], q, 1),
           expected_decoded(m.positions[v + 2], q, 2)};
      REQUIRE(dec.count(e) == 1);
      out[{m.positions[v], m.positions[v + 1], m.positions[v + 2]}] = e;
    }
    return out;
  };
  auto ma = decoded_of(a, da), mb = decoded_of(b, db);
  size_t shared = 0;
  for (auto& [orig, dec] : ma) {
    auto it = mb.find(orig);
    if (it == mb.end()) continue;
    ++shared;
    CHECK(it->second == dec);
  }
  CHECK(shared > 10);

  // Concatenate and weld: the same closed sphere as the unsplit mesh.
  std::vector<float> p = da.positions;
  p.insert(p.end(), db.positions.begin(), db.positions.end());
  std::vector<uint32_t> t = da.triangles;
  for (uint32_t i : db.triangles) t.push_back(i + uint32_t(da.vertex_count()));
  WeldResult w = weld_by_position(p, t);
  MeshReport r = analyze_mesh(w.positions, w.triangles);
  CHECK(r.closed_manifold);
  CHECK(r.euler == 2);
  CHECK(r.triangles == nt);
  CHECK(w.positions.size() == s.positions.size());
  DecodedMesh whole = decode_draco_chunk(encode_draco_chunk(to_brick(s), q));
  WeldResult ww = weld_by_position(whole.positions, whole.triangles);
  CHECK(ww.positions == w.positions);
}

TEST_CASE("draco: encoding is deterministic", "[cache][draco]") {
  SimpleMesh s = torus(40, 20);
  Quantization q = quant_for(s.positions, 0.05);
  BrickMesh m1 = to_brick(s), m2 = to_brick(s);
  for (int speed : {0, 5, 7, 9}) {
    std::vector<uint8_t> a = encode_draco_chunk(m1, q, speed);
    std::vector<uint8_t> b = encode_draco_chunk(m2, q, speed);
    CHECK(a == b);
    WeldResult w = weld_by_position(decode_draco_chunk(a).positions, decode_draco_chunk(a).triangles);
    MeshReport r = analyze_mesh(w.positions, w.triangles);
    CHECK(r.closed_manifold);
    CHECK(r.euler == 0);
  }
}

TEST_CASE("draco: zero-area slivers and non-manifold input stay intact after welding",
          "[cache][draco]") {
  {  // cube with vertex m (a new index) at the exact position of vertex 0 spliced into an edge
    SimpleMesh c = cube_grid(1);
    // Find a triangle pair across edge (0, x): split it with m coincident with 0.
    const uint32_t mid = uint32_t(c.positions.size() / 3);
    c.positions.insert(c.positions.end(), {c.positions[0], c.positions[1], c.positions[2]});
    // Find an edge 0->x in some triangle and x->0 in another.
    size_t t0 = SIZE_MAX, t1 = SIZE_MAX;
    uint32_t x = 0;
    for (size_t t = 0; t < c.triangles.size() / 3 && t0 == SIZE_MAX; ++t)
      for (int k = 0; k < 3; ++k)
        if (c.triangles[3 * t + k] == 0) {
          t0 = t;
          x = c.triangles[3 * t + (k + 1) % 3];
          break;
        }
    for (size_t t = 0; t < c.triangles.size() / 3; ++t)
      for (int k = 0; k < 3; ++k)
        if (c.triangles[3 * t + k] == x && c.triangles[3 * t + (k + 1) % 3] == 0) t1 = t;
    REQUIRE(t1 != SIZE_MAX);
    std::vector<uint32_t> tris;
    for (size_t t = 0; t < c.triangles.size() / 3; ++t) {
      uint32_t v[3] = {c.triangles[3 * t], c.triangles[3 * t + 1], c.triangles[3 * t + 2]};
      if (t != t0 && t != t1) {
        tris.insert(tris.end(), v, v + 3);
        continue;
      }
      // (p, q, r) with edge p->q being 0->x or x->0: split into (p, m, r), (m, q, r).
      int k = 0;
      while (!((v[k] == 0 && v[(k + 1) % 3] == x) || (v[k] == x && v[(k + 1) % 3] == 0))) ++k;
      const uint32_t p = v[k], qq = v[(k + 1) % 3], r = v[(k + 2) % 3];
      tris.insert(tris.end(), {p, mid, r, mid, qq, r});
    }
    MeshReport before = analyze_mesh(c.positions, tris);
    REQUIRE(before.closed_manifold);
    REQUIRE(before.degenerate_triangles == 2);
    BrickMesh m;
    m.positions = c.positions;
    m.triangles = tris;
    m.keys.resize(m.positions.size() / 3);
    Quantization q = quant_for(c.positions, 0.1);
    DecodedMesh d = decode_draco_chunk(encode_draco_chunk(m, q));
    WeldResult w = weld_by_position(d.positions, d.triangles);
    MeshReport r = analyze_mesh(w.positions, w.triangles);
    CHECK(r.closed_manifold);
    CHECK(r.euler == 2);
    CHECK(r.volume == Approx(1.0));
  }
  {  // bowtie + fin: Draco may split vertices, welding restores the topology
    std::vector<float> p{0, 0, 0, 1, 0, 0, 1, 1, 0, -1, 0, 0, -1, -1, 0, 0, 0, 1};
    std::vector<uint32_t> t{0, 1, 2, 0, 3, 4, 0, 1, 5, 1, 0, 4};
    BrickMesh m;
    m.positions = p;
    m.triangles = t;
    m.keys.resize(6);
    Quantization q = quant_for(p, 0.5);
    DecodedMesh d = decode_draco_chunk(encode_draco_chunk(m, q));
    WeldResult w = weld_by_position(d.positions, d.triangles);
    MeshReport r0 = analyze_mesh(p, t), r = analyze_mesh(w.positions, w.triangles);
    CHECK(r.triangles == r0.triangles);
    CHECK(r.vertices == r0.vertices);
    CHECK(r.nonmanifold_edges == r0.nonmanifold_edges);
    CHECK(r.edges == r0.edges);
  }
}

TEST_CASE("draco: rejects empty meshes, out-of-box vertices and undecodable bytes",
          "[cache][draco]") {
  SimpleMesh s = cube_grid(2);
  Quantization q = quant_for(s.positions, 0.1);
  BrickMesh empty;
  try {
    encode_draco_chunk(empty, q);
    FAIL("expected an error");
  } catch (const Error& e) {
    CHECK(e.stage() == Stage::encode);
  }
  BrickMesh outside = to_brick(s);
  outside.positions[0] = -5.f;
  CHECK_THROWS_AS(encode_draco_chunk(outside, q), Error);

  std::vector<uint8_t> good = encode_draco_chunk(to_brick(s), q);
  auto expect_input_error = [](std::span<const uint8_t> b) {
    try {
      decode_draco_chunk(b);
      return false;
    } catch (const Error& e) {
      return e.stage() == Stage::input;
    }
  };
  CHECK(expect_input_error({}));
  CHECK(expect_input_error(std::span<const uint8_t>(good.data(), 8)));
  std::vector<uint8_t> bad_magic = good;
  bad_magic[0] = 'X';
  CHECK(expect_input_error(bad_magic));
  std::vector<uint8_t> text{'h', 'e', 'l', 'l', 'o', ' ', 'w', 'o', 'r', 'l', 'd', '!'};
  CHECK(expect_input_error(text));
  for (size_t len : {size_t(11), size_t(16), good.size() / 2, good.size() - 1}) {
    INFO("truncated to " << len << " of " << good.size());
    CHECK(expect_input_error(std::span<const uint8_t>(good.data(), len)));
  }
}

TEST_CASE("draco: encode throughput by speed (about 1M triangles)", "[.draco-bench]") {
  for (int jitter = 0; jitter < 2; ++jitter) {
  SimpleMesh s = sphere(290, 1.f, {0, 0, 0});  // 6 * 290^2 * 2 = 1.009M triangles
  if (jitter) {  // irregular vertex placement (pessimistic stand-in for marching cubes)
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> u(-0.3f / 290, 0.3f / 290);
    for (float& x : s.positions) x += u(rng);
  }
  BrickMesh m = to_brick(s);
  Quantization q = quant_for(s.positions, 1.0 / 256);  // ~512 cells across, step 2^-13
  std::printf("mesh (%s): %zu vertices, %zu triangles, quantization bits %d step %g\n",
              jitter ? "jittered" : "smooth", m.vertex_count(), m.triangle_count(), q.bits,
              double(q.step));
  for (int speed = 0; speed <= 9; ++speed) {
    double best = 1e30;
    std::vector<uint8_t> bytes;
    for (int rep = 0; rep < 3; ++rep) {
      auto t0 = std::chrono::steady_clock::now();
      bytes = encode_draco_chunk(m, q, speed);
      best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    auto t0 = std::chrono::steady_clock::now();
    DecodedMesh d = decode_draco_chunk(bytes);
    double dec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    WeldResult w = weld_by_position(d.positions, d.triangles);
    MeshReport r = analyze_mesh(w.positions, w.triangles);
    std::printf("speed %d: encode %.3f s = %.2f Mtri/s, decode %.3f s, %.3f bytes/tri, closed %d\n",
                speed, best, m.triangle_count() / best / 1e6, dec,
                double(bytes.size()) / double(m.triangle_count()), int(r.closed_manifold));
    CHECK(r.closed_manifold);
  }
  }
  {  // brick-sized chunks: fixed per-chunk overhead
    SimpleMesh s = sphere(18, 1.f, {0, 0, 0});  // 3888 triangles
    std::mt19937 rng(5);
    std::uniform_real_distribution<float> u(-0.3f / 18, 0.3f / 18);
    for (float& x : s.positions) x += u(rng);
    BrickMesh m = to_brick(s);
    Quantization q = quant_for(s.positions, 1.0 / 16);
    for (int speed : {0, 2, 3, 4, 5, 7, 8}) {
      std::vector<uint8_t> bytes;
      auto t0 = std::chrono::steady_clock::now();
      for (int rep = 0; rep < 200; ++rep) bytes = encode_draco_chunk(m, q, speed);
      double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::printf("small chunk speed %d: %.2f Mtri/s, %zu bytes = %.3f bytes/tri\n", speed,
                  200.0 * m.triangle_count() / t / 1e6, bytes.size(),
                  double(bytes.size()) / double(m.triangle_count()));
    }
  }
  {  // analysis/weld cost at ~5M triangles (weld of the unshared soup)
    SimpleMesh big = sphere(640, 1.f, {0, 0, 0});
    auto t0 = std::chrono::steady_clock::now();
    MeshReport r = analyze_mesh(big.positions, big.triangles);
    double ta = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    t0 = std::chrono::steady_clock::now();
    WeldResult w = weld_by_position(big.positions, big.triangles);
    double tw = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("%zu triangles: analyze_mesh %.2f s (closed %d), weld %.2f s\n", r.triangles, ta,
                int(r.closed_manifold), tw);
  }
}
