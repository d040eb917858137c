#include <atomic>
// Mesh smoothing (mesh_smoothing.h, mesh_smoothing_pass.h): Taubin keeps a sphere's volume while
// removing its marching-cubes/particle noise; the weighted method keeps an isolated particle's
// blob that plain Laplacian shrinks; the collapse rule on a hand-built mesh; and bricked == one
// brick, bit for bit, with identical seam vertices, through the two-pass pipeline.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <unistd.h>

#include "engine/mesh/marching_cubes.h"
#include "engine/mesh/mesh_smoothing.h"
#include "engine/pipeline/mesh_smoothing_pass.h"
#include "engine/error.h"
#include "engine/mesh/brick_mesh_codec.h"
#include "engine/mesh/vertex_adjacency.h"
#include "engine/mesh/vertex_normals.h"
#include "engine_helpers.h"
#include "io/record_spill_file.h"
#include "smoothed_run.h"

using namespace surfstream;
using namespace surfstream::testing;

namespace {

// Deterministic jitter in [-a, a] (no <random> distributions: their output is not portable).
struct Lcg {
  uint64_t s = 0x9E3779B97F4A7C15ull;
  double next(double a) {
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    return a * (2.0 * double(s >> 11) / double(1ull << 53) - 1.0);
  }
};

World jittered_ball(double spacing, double radius, std::array<double, 3> c, double jitter) {
  World w = from_scene_lattice(spacing, radius, c);
  Lcg g;
  for (auto& p : w.p)
    for (double& x : p) x += g.next(jitter * spacing);
  return w;
}

LocalMesh to_local(const KeyedMesh& k) {
  LocalMesh m;
  for (auto& [key, p] : k.vertex) m.keys.push_back(key);
  m.positions = k.positions;
  m.triangles = k.indices;
  return m;
}

// RMS distance to the algebraic least-squares sphere |x|² = 2c·x + d.
double sphere_rms(const std::vector<float>& pos) {
  double A[4][5] = {};
  const size_t n = pos.size() / 3;
  for (size_t v = 0; v < n; ++v) {
    const double x[4] = {pos[3 * v], pos[3 * v + 1], pos[3 * v + 2], 1.0};
    const double b = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    const double row[4] = {2 * x[0], 2 * x[1], 2 * x[2], 1.0};
    for (int i = 0; i < 4; ++i) {
      for (int j = 0; j < 4; ++j) A[i][j] += row[i] * row[j];
      A[i][4] += row[i] * b;
    }
  }
  for (int i = 0; i < 4; ++i)
    for (int k = i + 1; k < 4; ++k) {
      const double f = A[k][i] / A[i][i];
      for (int j = i; j < 5; ++j) A[k][j] -= f * A[i][j];
    }
  double s[4];
  for (int i = 3; i >= 0; --i) {
    double t = A[i][4];
    for (int j = i + 1; j < 4; ++j) t -= A[i][j] * s[j];
    s[i] = t / A[i][i];
  }
  const double rad = std::sqrt(s[3] + s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
  double e = 0;
  for (size_t v = 0; v < n; ++v) {
    const double d = std::hypot(pos[3 * v] - s[0], pos[3 * v + 1] - s[1], pos[3 * v + 2] - s[2]);
    e += (d - rad) * (d - rad);
  }
  return std::sqrt(e / double(n));
}

double volume(const std::vector<float>& pos, const std::vector<uint32_t>& tri) {
  return analyze_mesh(pos, tri).volume;
}

// Marching cubes of an analytic sphere of radius rho over nodes [-h, h]³, as a LocalMesh.
LocalMesh mc_sphere(const Lattice& lat, const double c[3], double rho, int64_t h) {
  NodeBox box;
  box.lo = {-h, -h, -h};
  box.hi = {h, h, h};
  std::vector<float> phi;
  for (int64_t k = box.lo[2]; k <= box.hi[2]; ++k)
    for (int64_t j = box.lo[1]; j <= box.hi[1]; ++j)
      for (int64_t i = box.lo[0]; i <= box.hi[0]; ++i)
        phi.push_back(float(std::hypot(lat.world(0, i) - c[0], lat.world(1, j) - c[1],
                                       lat.world(2, k) - c[2]) - rho));
  BrickMesh bm;
  march_cubes(lat, box, phi, box.lo, {2 * h, 2 * h, 2 * h}, MeshingSettings{}, bm);
  LocalMesh m;
  m.keys = bm.keys;
  m.positions = bm.positions;
  m.triangles = bm.triangles;
  return m;
}

/// The jittered sphere's centre and radius (world units).
constexpr double kJitterCentre[3] = {0.0013, -0.0021, 0.0007}, kJitterRadius = 0.1;
/// Marching cubes of an analytic sphere (radius 10 cells), every vertex jittered by up to
/// ±0.2 Δx per axis (lattice Δx = 0.01).
LocalMesh jittered_sphere(Lattice& lat) {
  lat.dx = 0.01;
  const double* c = kJitterCentre;
  const double rho = kJitterRadius;
  LocalMesh m = mc_sphere(lat, c, rho, 14);
  Lcg g;
  for (float& x : m.positions) x += float(g.next(0.2 * lat.dx));
  return m;
}

}  // namespace

TEST_CASE("mesh smoothing: taubin keeps a jittered lattice sphere's volume, halves its noise",
          "[meshsmooth]") {
  // Marching cubes of an analytic sphere (radius 10 cells), every vertex jittered by up to
  // ±0.2 Δx per axis: high-frequency noise on a shape Taubin's pass band keeps.
  Lattice lat;
  LocalMesh m = jittered_sphere(lat);
  REQUIRE(analyze_mesh(m.positions, m.triangles).closed_manifold);
  MeshSmoothingSettings s;
  s.method = MeshSmoothingMethod::taubin;
  s.iterations = 20;
  std::vector<float> out;
  smooth_mesh(m, s, lat.dx, {}, out);
  const double v0 = volume(m.positions, m.triangles), v1 = volume(out, m.triangles);
  const double rms0 = sphere_rms(m.positions), rms1 = sphere_rms(out);
  INFO("volume " << v0 << " -> " << v1 << ", rms " << rms0 << " -> " << rms1);
  CHECK(std::abs(v1 / v0 - 1.0) < 0.005);
  CHECK(rms1 * 2 <= rms0);
  // Plain Laplacian with as many steps shrinks visibly more.
  s.method = MeshSmoothingMethod::laplacian;
  smooth_mesh(m, s, lat.dx, {}, out);
  const double vl = volume(out, m.triangles);
  INFO("laplacian volume " << vl);
  CHECK(vl < v0 * 0.99);
}

TEST_CASE("mesh smoothing: 1-rings taken from the triangles give the adjacency path bit for bit",
          "[meshsmooth]") {
  // A jittered marching-cubes sphere, targets = a cap of it (the cone of Jacobi steps then
  // stops inside the mesh), every method: smooth_mesh_from_triangles (the pass's path without
  // normal smoothing) == smooth_mesh with the whole mesh's adjacency, on every target.
  Lattice lat;
  LocalMesh m = jittered_sphere(lat);
  for (size_t v = 0; v < m.keys.size(); ++v) m.neighbor_counts.push_back(float(v % 17));
  std::vector<uint8_t> target(m.keys.size(), 0);
  size_t targets = 0;
  for (size_t v = 0; v < m.keys.size(); ++v)
    if (m.positions[3 * v + 2] > kJitterCentre[2] + 0.6 * kJitterRadius) target[v] = 1, ++targets;
  REQUIRE(targets > 20);
  REQUIRE(targets < m.keys.size() / 4);
  for (MeshSmoothingMethod method :
       {MeshSmoothingMethod::laplacian, MeshSmoothingMethod::taubin, MeshSmoothingMethod::weighted}) {
    MeshSmoothingSettings s;
    s.method = method;
    s.iterations = 7;
    VertexLists adj;
    build_vertex_neighbours(m.keys.size(), m.triangles, adj);
    MeshSmoothingWorkspace ws;
    std::vector<float> ref, lazy;
    smooth_mesh(m, adj, s, lat.dx, target, ref, ws);
    LocalMesh copy = m;
    smooth_mesh_from_triangles(copy, s, lat.dx, target, lazy, ws, true);
    CHECK(copy.triangles.empty());  // released
    size_t moved = 0, same = 0;
    for (size_t v = 0; v < m.keys.size(); ++v) {
      if (!target[v]) continue;
      bool eq = true;
      for (int a = 0; a < 3; ++a) {
        eq = eq && std::memcmp(&ref[3 * v + a], &lazy[3 * v + a], 4) == 0;
        moved += ref[3 * v + a] != m.positions[3 * v + a];
      }
      same += eq;
    }
    CHECK(same == targets);
    CHECK(moved > targets);
  }
}

TEST_CASE("mesh smoothing: the weighted method keeps an isolated particle's blob",
          "[meshsmooth]") {
  const double r = 0.01, R = 4 * r;
  World w;
  w.p.push_back({0.0123, 0.0456, -0.0078});
  KeyedMesh k = reconstruct_keyed(w, r, 0.5 * r, R, 1 << 12);
  LocalMesh m = to_local(k);
  REQUIRE(m.keys.size() > 20);
  Lattice lat;
  lat.dx = 0.5 * r;
  weighted_neighbor_counts(lat, to_lattice(w, lat), R, m.positions, m.neighbor_counts);
  for (float n : m.neighbor_counts) CHECK((n > 0.8f && n < 1.0f));  // 1 − |v − x|²/R², |v−x| ≈ r
  MeshSmoothingSettings s;
  s.iterations = 25;
  s.method = MeshSmoothingMethod::weighted;
  std::vector<float> weighted, plain;
  smooth_mesh(m, s, lat.dx, {}, weighted);
  s.method = MeshSmoothingMethod::laplacian;
  smooth_mesh(m, s, lat.dx, {}, plain);
  const double v0 = volume(m.positions, m.triangles);
  const double vw = volume(weighted, m.triangles), vl = volume(plain, m.triangles);
  INFO("volume raw " << v0 << " weighted " << vw << " laplacian " << vl);
  CHECK(std::abs(vw / v0 - 1.0) < 0.10);
  CHECK(vl < 0.8 * v0);
  CHECK(vl < vw);
}

TEST_CASE("mesh smoothing: weighted neighbour counts equal the sorted per-vertex sum bit for bit",
          "[meshsmooth]") {
  // The reference: for every vertex, every particle within R in the particles' given order,
  // w = 1 − d²/R² summed in double (what the smoothing pass must reproduce in every brick).
  const double r = 0.01, R = 4 * r;
  World w = jittered_ball(2 * r, 0.07, {0.003, -0.002, 0.001}, 0.3);
  for (int i = 0; i < 5; ++i) w.p.push_back({0.09 + 0.015 * i, 0.004, -0.003});  // a filament
  const std::array<double, 3> anchor{-0.0371, 0.0113, -0.0052};
  KeyedMesh k = reconstruct_keyed(w, r, 0.5 * r, R, 1 << 12, anchor);
  LocalMesh m = to_local(k);
  REQUIRE(m.keys.size() > 1000);
  Lattice lat;
  lat.anchor = anchor;
  lat.dx = 0.5 * r;
  const LatticeParticles p = to_lattice(w, lat);
  std::vector<float> fast;
  weighted_neighbor_counts(lat, p, R, m.positions, fast);
  REQUIRE(fast.size() == m.keys.size());
  size_t mismatches = 0, partial = 0;
  for (size_t v = 0; v < m.keys.size(); ++v) {
    double x[3], n = 0;
    for (int a = 0; a < 3; ++a) x[a] = double(m.positions[3 * v + a]) - anchor[a];
    for (size_t i = 0; i < p.size(); ++i) {
      const double dx = x[0] - double(p.x[i]), dy = x[1] - double(p.y[i]),
                   dz = x[2] - double(p.z[i]);
      const double d2 = dx * dx + dy * dy + dz * dz;
      if (!(d2 < R * R)) continue;
      const double wt = 1.0 - d2 / (R * R);
      if (wt > 0) n += wt;
    }
    mismatches += fast[v] != float(n);
    partial += n > 0 && n < 13;
  }
  CHECK(mismatches == 0);
  CHECK(partial > 100);  // surface vertices: the weights are not all saturated
  // Particles whose ball misses every vertex, and none at all.
  World far = w;
  far.p.push_back({5.0, 5.0, 5.0});
  std::vector<float> again;
  weighted_neighbor_counts(lat, to_lattice(far, lat), R, m.positions, again);
  CHECK(again == fast);
  weighted_neighbor_counts(lat, LatticeParticles{}, R, m.positions, again);
  CHECK(again == std::vector<float>(m.keys.size(), 0.0f));
}

TEST_CASE("mesh smoothing: the collapse rule on a hand-built tetrahedron", "[meshsmooth]") {
  // Grid step 1/256 from the origin. Raw positions are distinct grid points; smoothing moved
  //   v0 (key 10) and v1 (key 20) onto grid point (64, 64, 64): v0 keeps it, v1 goes back;
  //   v2 (key 30) onto v3's raw point (192, 0, 0): v2 goes back;
  //   v3 (key 40) stays where it was: keeps it.
  Quantization q;
  q.step = 1.0f / 256;
  q.bits = 16;
  q.range = q.step * float((1 << 16) - 1);
  LocalMesh m;
  m.keys = {10, 20, 30, 40};
  const float g = q.step;
  m.positions = {0, 0, 0, 128 * g, 0, 0, 0, 128 * g, 0, 192 * g, 0, 0};
  m.triangles = {0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3};
  std::vector<float> smoothed = {64 * g,         64 * g, 64 * g, 64.2f * g, 63.9f * g, 64 * g,
                                 192.1f * g,     0,      0,      192 * g,   0,         0};
  std::vector<float> out;
  CHECK(resolve_quantization_collisions(m, smoothed, q, {}, {}, out) == 2);
  const std::vector<float> expect = {64 * g, 64 * g, 64 * g, 128 * g, 0, 0,
                                     0,      128 * g, 0,     192 * g, 0, 0};
  CHECK(out == expect);
  // Deciding only v1 reads the same neighbourhood and gives the same answer.
  std::vector<uint8_t> decide = {0, 1, 0, 0};
  CHECK(resolve_quantization_collisions(m, smoothed, q, {}, decide, out) == 1);
  CHECK(out[3] == 128 * g);
  CHECK(draco_quantize(q, 0, 64.4f * g) == 64);
  CHECK(draco_quantize(q, 0, 64.5f * g) == 65);
}


TEST_CASE("mesh smoothing: bricked == one brick bit for bit through both passes",
          "[meshsmooth]") {
  const double r = 0.01;
  World w = jittered_ball(2 * r, 0.09, {0.0, 0.0, 0.0}, 0.3);
  // A thin filament and a lone particle: weights vary and blobs shrink under laplacian.
  for (int i = 0; i < 6; ++i) w.p.push_back({0.12 + 0.02 * i, 0.005, 0.0});
  w.p.push_back({-0.16, 0.0, 0.03});
  for (auto method : {MeshSmoothingMethod::laplacian, MeshSmoothingMethod::taubin,
                      MeshSmoothingMethod::weighted}) {
    for (int n : {1, 3, 9}) {
      MeshSmoothingSettings s;
      s.method = method;
      s.iterations = n;
      INFO("method " << int(method) << " iterations " << n);
      const KeyedMesh ref = smoothed_keyed(w, r, 1 << 12, s);
      const KeyedMesh raw = reconstruct_keyed(w, r, 0.5 * r, 4 * r, 1 << 12,
                                              {-0.0371, 0.0113, -0.0052});
      REQUIRE(ref.triangles == raw.triangles);
      CHECK(ref.positions != raw.positions);
      MeshReport rep = analyze_mesh(ref.positions, ref.indices);
      CHECK(rep.closed_manifold);
      for (int b : {8, 17}) {
        INFO("brick " << b);
        const KeyedMesh m = smoothed_keyed(w, r, b, s);
        CHECK(m.vertex == ref.vertex);
        CHECK(m.triangles == ref.triangles);
      }
    }
  }
}

TEST_CASE("mesh smoothing: the collapse rule keeps a collapsing blob closed after quantization",
          "[meshsmooth]") {
  // 150 Laplacian steps pull a lone particle's blob onto its centre until the displacement clamp
  // stops them: many vertices meet on one quantization grid point.
  const double r = 0.01;
  World w;
  w.p.push_back({0.0123, 0.0456, -0.0078});
  const std::array<double, 3> anchor{-0.0371, 0.0113, -0.0052};
  KeyedMesh k = reconstruct_keyed(w, r, 0.5 * r, 4 * r, 1 << 12, anchor);
  LocalMesh m = to_local(k);
  Lattice lat;
  lat.anchor = anchor;
  lat.dx = 0.5 * r;
  const Quantization q = make_quantization(lat, {-0.0877, -0.0544, -0.1078},
                                           {0.1123, 0.1456, 0.0922});
  MeshSmoothingSettings s;
  s.iterations = 150;
  std::vector<float> smoothed, out;
  smooth_mesh(m, s, lat.dx, {}, smoothed);
  auto decoded = [&](const std::vector<float>& p) {
    std::vector<float> d(p.size());
    for (size_t i = 0; i < p.size(); ++i)
      d[i] = q.origin[i % 3] + float(draco_quantize(q, int(i % 3), p[i])) * q.step;
    return d;
  };
  WeldResult before = weld_by_position(decoded(smoothed), m.triangles, {}, false);
  REQUIRE(before.positions.size() / 3 < m.keys.size());  // vertices did meet
  const size_t reverted = resolve_quantization_collisions(m, smoothed, q, {}, {}, out);
  CHECK(reverted > 0);
  WeldResult after = weld_by_position(decoded(out), m.triangles, {}, false);
  CHECK(after.positions.size() / 3 == m.keys.size());
  MeshReport rep = analyze_mesh(after.positions, after.triangles);
  CHECK(rep.closed_manifold);
  // The same through both passes, bricked and not: identical, with the rule at work.
  size_t rev_mono = 0, rev_8 = 0;
  const KeyedMesh mono = smoothed_keyed(w, r, 1 << 12, s, &rev_mono);
  const KeyedMesh b8 = smoothed_keyed(w, r, 8, s, &rev_8);
  CHECK(rev_mono == reverted);
  CHECK(rev_8 >= rev_mono);  // seam vertices are decided (identically) by each brick holding them
  CHECK(b8.vertex == mono.vertex);
  CHECK(mono.positions == out);
}

namespace {

// A raw marching-cubes mesh of a small jittered ball (one brick, canonical triangles) on `lat`,
// for the raw mesh codec and store tests; nlo/nhi: the box of its vertices' edge nodes.
// The reference for stitch_mesh_parts: the meshes stitched by edge key, one vertex per key
// (ascending; its data from the first mesh holding it), only vertices some triangle uses,
// triangles concatenated in mesh order and renumbered; normals when every mesh with vertices
// has them; counts (one vector per mesh) when given.
LocalMesh reference_stitch(const std::vector<const BrickMesh*>& meshes,
                           const std::vector<const std::vector<float>*>& counts) {
  std::map<uint64_t, std::pair<size_t, uint32_t>> first;  // key -> (mesh, vertex)
  for (size_t m = 0; m < meshes.size(); ++m)
    for (uint32_t c : meshes[m]->triangles) first.emplace(meshes[m]->keys[c], std::pair{m, c});
  bool normals = false;
  for (const BrickMesh* bm : meshes) {
    if (bm->vertex_count() == 0) continue;
    normals = bm->normals.size() == bm->positions.size();
    if (!normals) break;
  }
  LocalMesh out;
  std::map<uint64_t, uint32_t> index;
  for (const auto& [key, at] : first) {
    const BrickMesh& bm = *meshes[at.first];
    index[key] = uint32_t(out.keys.size());
    out.keys.push_back(key);
    out.positions.insert(out.positions.end(), &bm.positions[3 * at.second],
                         &bm.positions[3 * at.second] + 3);
    if (normals)
      out.normals.insert(out.normals.end(), &bm.normals[3 * at.second],
                         &bm.normals[3 * at.second] + 3);
    if (!counts.empty()) out.neighbor_counts.push_back((*counts[at.first])[at.second]);
  }
  for (const BrickMesh* bm : meshes)
    for (uint32_t c : bm->triangles) out.triangles.push_back(index.at(bm->keys[c]));
  return out;
}

BrickMesh codec_ball(Lattice& lat, Index3& nlo, Index3& nhi) {
  const double r = 0.01;
  World w = jittered_ball(2 * r, 0.05, {0.0, 0.0, 0.0}, 0.3);
  lat.anchor = {-0.0371, 0.0113, -0.0052};
  lat.dx = 0.5 * r;
  KeyedMesh k = reconstruct_keyed(w, r, 0.5 * r, 4 * r, 1 << 12, lat.anchor);
  BrickMesh m;
  for (auto& [key, p] : k.vertex) m.keys.push_back(key);
  m.positions = k.positions;
  m.triangles = k.indices;  // canonical: sorted, smallest index first
  nlo = nhi = edge_key_node(m.keys.front());
  for (uint64_t key : m.keys) {
    const Index3 n = edge_key_node(key);
    for (int a = 0; a < 3; ++a) nlo[a] = std::min(nlo[a], n[a]), nhi[a] = std::max(nhi[a], n[a]);
  }
  return m;
}

}  // namespace

TEST_CASE("mesh smoothing: the raw mesh codec gives back the identical arrays", "[meshsmooth]") {
  Lattice lat;
  Index3 nlo, nhi;
  BrickMesh m = codec_ball(lat, nlo, nhi);
  REQUIRE(m.vertex_count() > 500);
  std::vector<float> extra(m.vertex_count());
  for (size_t v = 0; v < extra.size(); ++v) extra[v] = float(v) * 0.37f;
  std::vector<uint8_t> rec;
  BrickMesh back;
  std::vector<float> back_extra;
  encode_brick_mesh(lat, m, extra, rec);
  INFO("bytes per vertex " << double(rec.size()) / m.vertex_count());
  CHECK(rec.size() < 14 * m.vertex_count() + 4 * extra.size());  // vs 44 + 4 raw
  decode_brick_mesh(lat, rec, back, back_extra);
  CHECK(back.keys == m.keys);
  CHECK(back.positions == m.positions);
  CHECK(back.triangles == m.triangles);
  CHECK(back.normals.empty());
  CHECK(back_extra == extra);
  // The cut decode (what the smoothing pass reads of a neighbour) equals the full decode
  // followed by the cut: triangles whose smallest node per axis lies in a box, their vertices.
  // Twice: canonical triangles, then in another order with each triangle's corners rotated
  // (marching cubes' cell order is not canonical; such records code the smallest corner and
  // its position).
  m.normals.assign(m.positions.size(), 0.25f);
  for (size_t v = 0; v < m.normals.size(); ++v) m.normals[v] = float(v) * 0.01f;
  BrickMeshCutScratch cut_scratch;
  for (int order = 0; order < 2; ++order) {
    INFO("order " << order);
    if (order == 1) {
      std::vector<uint32_t> tris;
      const size_t nt = m.triangle_count();
      for (size_t k = 0; k < nt; ++k) {
        const size_t f = (k * 7919) % nt;  // a permutation (nt is not a multiple of 7919)
        const uint32_t* c = &m.triangles[3 * f];
        const int rot = int(k % 3);
        for (int j = 0; j < 3; ++j) tris.push_back(c[(j + rot) % 3]);
      }
      REQUIRE(nt % 7919 != 0);
      m.triangles = tris;
      encode_brick_mesh(lat, m, {}, rec);
      const size_t with_keys = rec.size();
      decode_brick_mesh(lat, rec, back, back_extra);
      CHECK(back.triangles == m.triangles);
      CHECK(back.keys == m.keys);
      CHECK(back.positions == m.positions);
      CHECK(back.normals == m.normals);
      INFO("bytes per vertex, normals included " << double(with_keys) / m.vertex_count());
      CHECK(with_keys < (14 + 12) * m.vertex_count());
    }
    encode_brick_mesh(lat, m, extra, rec);
    size_t partial = 0;
    for (int box = 0; box < 6; ++box) {
      Index3 lo = nlo, hi = nhi;
      if (box >= 1 && box <= 3) lo[0] = (nlo[0] + nhi[0]) / 2;  // half along x
      if (box >= 2 && box <= 3) hi[2] = (nlo[2] + nhi[2]) / 2;  // and along z
      if (box == 3) lo = hi = {nhi[0] + 1, nhi[1], nhi[2]};  // nothing
      if (box == 4) lo[2] = (nlo[2] + nhi[2]) / 2;  // the upper half along z
      if (box == 5) lo[2] = hi[2] = (nlo[2] + nhi[2]) / 2;  // one z-plane of smallest nodes
      for (int with = 0; with < 2; ++with) {
        BrickMesh want, got;
        std::vector<float> want_extra, got_extra;
        std::vector<uint32_t> renumber(m.vertex_count(), 0);
        for (size_t f = 0; f < m.triangle_count(); ++f) {
          const uint32_t* c = &m.triangles[3 * f];
          bool in = true;
          for (int a = 0; a < 3; ++a) {
            const int64_t e = std::min({edge_key_node(m.keys[c[0]])[a],
                                        edge_key_node(m.keys[c[1]])[a],
                                        edge_key_node(m.keys[c[2]])[a]});
            in = in && e >= lo[a] && e <= hi[a];
          }
          if (!in) continue;
          want.triangles.insert(want.triangles.end(), c, c + 3);
          for (int k = 0; k < 3; ++k) renumber[c[k]] = 1;
        }
        uint32_t at = 0;
        for (size_t v = 0; v < m.vertex_count(); ++v) {
          if (!renumber[v]) continue;
          renumber[v] = at++;
          want.keys.push_back(m.keys[v]);
          want.positions.insert(want.positions.end(), &m.positions[3 * v], &m.positions[3 * v + 3]);
          if (with) {
            want.normals.insert(want.normals.end(), &m.normals[3 * v], &m.normals[3 * v + 3]);
            want_extra.push_back(extra[v]);
          }
        }
        for (uint32_t& c : want.triangles) c = renumber[c];
        decode_brick_mesh_cut(lat, rec, lo, hi, with == 1, with == 1, got, got_extra, cut_scratch);
        CHECK(got.keys == want.keys);
        CHECK(got.positions == want.positions);
        CHECK(got.triangles == want.triangles);
        CHECK(got.normals == want.normals);
        CHECK(got_extra == want_extra);
        if (box == 1 || box == 2 || box == 4 || box == 5)
          partial += got.vertex_count() > 0 && got.vertex_count() < m.vertex_count();
      }
    }
    CHECK(partial == 8);  // the half boxes really cut
    {  // Overlapping cuts (shared vertices, as on brick seams) appended into one set of arrays
       // and stitched give what stitching the separate cut meshes gives.
      const int64_t mid_x = (nlo[0] + nhi[0]) / 2, mid_z = (nlo[2] + nhi[2]) / 2;
      const std::array<std::pair<Index3, Index3>, 4> boxes = {{
          {{mid_x, nlo[1], nlo[2]}, nhi},                 // upper half along x
          {{nhi[0] + 1, nhi[1], nhi[2]}, nhi},            // nothing
          {nlo, {mid_x + 2, nhi[1], mid_z}},              // overlaps the first
          {{nlo[0], nlo[1], mid_z - 1}, nhi},             // overlaps both
      }};
      for (int with = 0; with < 2; ++with) {
        std::vector<BrickMesh> cuts(boxes.size());
        std::vector<std::vector<float>> cut_extra(boxes.size());
        std::vector<const BrickMesh*> ptr;
        std::vector<const std::vector<float>*> cnt;
        MeshParts parts;
        bool all_normals = true;
        for (size_t b = 0; b < boxes.size(); ++b) {
          decode_brick_mesh_cut(lat, rec, boxes[b].first, boxes[b].second, with == 1, with == 1,
                                cuts[b], cut_extra[b], cut_scratch);
          ptr.push_back(&cuts[b]);
          if (with) cnt.push_back(&cut_extra[b]);
          const size_t before = parts.mesh.keys.size();
          const unsigned has = append_brick_mesh_cut(lat, rec, boxes[b].first, boxes[b].second,
                                                     with == 1, with == 1, parts.mesh,
                                                     parts.counts, cut_scratch);
          CHECK(has == (with ? 3u : 0u));
          CHECK(parts.mesh.keys.size() - before == cuts[b].vertex_count());
          if (parts.mesh.keys.size() > before && !(has & 1)) all_normals = false;
          parts.begin.push_back(uint32_t(parts.mesh.keys.size()));
        }
        LocalMesh got;
        const LocalMesh want = reference_stitch(ptr, cnt);
        stitch_mesh_parts(parts, with == 1 && all_normals, with == 1, got);
        CHECK(want.keys.size() < parts.mesh.keys.size());  // the overlaps were merged
        CHECK(got.keys == want.keys);
        CHECK(got.positions == want.positions);
        CHECK(got.normals == want.normals);
        CHECK(got.neighbor_counts == want.neighbor_counts);
        CHECK(got.triangles == want.triangles);
        CHECK(want.normals.size() == (with ? want.positions.size() : 0));
      }
    }
  }
  m.normals.clear();
  // Normals, a moved vertex (no longer on its edge) and non-canonical triangles: still exact.
  m.normals.assign(m.positions.size(), 0.5f);
  m.positions[1] += 1e-3f;
  std::swap(m.triangles[0], m.triangles[1]);
  encode_brick_mesh(lat, m, {}, rec);
  decode_brick_mesh(lat, rec, back, back_extra);
  CHECK(back.positions == m.positions);
  CHECK(back.triangles == m.triangles);
  CHECK(back.normals == m.normals);
  CHECK(back_extra.empty());
  {  // the same through the cut decode with a box holding everything
    BrickMesh all;
    std::vector<float> all_extra;
    decode_brick_mesh_cut(lat, rec, nlo, nhi, true, true, all, all_extra, cut_scratch);
    CHECK(all.keys == m.keys);
    CHECK(all.positions == m.positions);
    CHECK(all.triangles == m.triangles);
    CHECK(all.normals == m.normals);
  }
  rec.pop_back();
  CHECK_THROWS(decode_brick_mesh(lat, rec, back, back_extra));
  CHECK_THROWS(decode_brick_mesh_cut(lat, rec, nlo, nhi, true, true, back, back_extra,
                                     cut_scratch));
}

TEST_CASE("mesh smoothing: a damaged raw mesh record is an error and never a crash",
          "[meshsmooth]") {
  // A spilled record read back from a damaged work file: every truncation and single-byte
  // change must decode (the damage may land in a float) or throw surfstream::Error, in the
  // whole and in the cut decoder, for both triangle codings (canonical; marching cubes' order).
  Lattice lat;
  Index3 nlo, nhi;
  BrickMesh m = codec_ball(lat, nlo, nhi);
  std::vector<float> extra(m.vertex_count(), 0.5f);
  Index3 lo = nlo, hi = nhi;
  for (int a = 0; a < 3; ++a) lo[a] = (2 * nlo[a] + nhi[a]) / 3, hi[a] = (nlo[a] + 2 * nhi[a]) / 3;
  for (int coding = 0; coding < 2; ++coding) {
    if (coding == 1)  // not canonical: every triangle's corners rotated once
      for (size_t t = 0; t < m.triangle_count(); ++t)
        std::rotate(&m.triangles[3 * t], &m.triangles[3 * t + 1], &m.triangles[3 * t + 3]);
    std::vector<uint8_t> rec;
    encode_brick_mesh(lat, m, extra, rec);
    BrickMesh out;
    std::vector<float> out_extra;
    BrickMeshCutScratch cut;
    size_t errors = 0, decoded = 0, bad_corners = 0;
    auto both = [&](std::span<const uint8_t> bytes) {
      for (int which = 0; which < 2; ++which) {
        try {
          if (which == 0) decode_brick_mesh(lat, bytes, out, out_extra);
          else decode_brick_mesh_cut(lat, bytes, lo, hi, false, true, out, out_extra, cut);
          ++decoded;
          // What decodes is well-formed: every corner indexes a vertex.
          for (uint32_t c : out.triangles) bad_corners += c >= out.vertex_count();
        } catch (const Error&) {
          ++errors;
        }
      }
    };
    for (size_t n = 0; n < rec.size(); n += 1 + n / 64) both(std::span(rec.data(), n));
    uint64_t state = 12345 + coding;
    for (int k = 0; k < 3000; ++k) {
      state = state * 6364136223846793005ull + 1442695040888963407ull;
      std::vector<uint8_t> bad = rec;
      bad[(state >> 33) % bad.size()] ^= uint8_t(1 + (state >> 20) % 255);
      both(bad);
    }
    INFO("coding " << coding << ": " << errors << " errors, " << decoded << " decoded");
    CHECK(errors > 0);
    CHECK(decoded > 0);
    CHECK(bad_corners == 0);
  }
  // A key whose axis bits say 3 keys a cell's feature vertex (sharp_features.h): valid in a
  // record that stores all three coordinates, decoded as it was written ...
  BrickMesh odd;
  odd.keys = {edge_key(1, 1, 1, 0), edge_key(1, 1, 1, 0) | 3u, edge_key(2, 1, 1, 1)};
  odd.positions = {0.1f, 0.2f, 0.3f, 0.4f, 0.5f, 0.6f, 0.7f, 0.8f, 0.9f};  // not on the nodes
  odd.triangles = {0, 1, 2};
  std::vector<uint8_t> rec;
  encode_brick_mesh(lat, odd, {}, rec);
  BrickMesh out;
  std::vector<float> out_extra;
  BrickMeshCutScratch cut;
  decode_brick_mesh(lat, rec, out, out_extra);
  CHECK(out.keys == odd.keys);
  CHECK(out.positions == odd.positions);
  // ... but an error in a compact record (one stored float per vertex, along an edge axis:
  // the float would land past the vertex's three coordinates), in both decoders.
  // (The encoder never writes one: the record's flags are forged, nv, nt < 128 fit a byte.)
  REQUIRE(rec[0] == 3);
  REQUIRE(rec[1] == 1);
  rec[2] |= 1u;
  CHECK_THROWS_AS(decode_brick_mesh(lat, rec, out, out_extra), Error);
  CHECK_THROWS_AS(decode_brick_mesh_cut(lat, rec, {0, 0, 0}, {4, 4, 4}, false, false, out,
                                        out_extra, cut),
                  Error);
}

TEST_CASE("mesh smoothing: a spilled raw mesh store gives the in-memory output bit for bit",
          "[meshsmooth]") {
  const double r = 0.01;
  World w = jittered_ball(2 * r, 0.09, {0.0, 0.0, 0.0}, 0.3);
  w.p.push_back({-0.16, 0.0, 0.03});
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("surfstream_rawspill_" + std::to_string(getpid()));
  for (auto method : {MeshSmoothingMethod::taubin, MeshSmoothingMethod::weighted}) {
    MeshSmoothingSettings s;
    s.method = method;
    s.iterations = 4;
    INFO("method " << int(method));
    SmoothedRunStats mem, all, part;
    const KeyedMesh ref = smoothed_keyed(w, r, 8, s, nullptr, UINT64_MAX, nullptr, &mem);
    CHECK(mem.store_spilled_records == 0);
    {
      RecordSpillFile spill(dir, 1 << 16);
      const KeyedMesh m = smoothed_keyed(w, r, 8, s, nullptr, 0, &spill, &all);
      CHECK(all.store_spilled_records > 0);
      CHECK(all.store_bytes == 0);
      CHECK(all.store_spilled_bytes > 0);
      CHECK(m.vertex == ref.vertex);
      CHECK(m.triangles == ref.triangles);
      CHECK(std::filesystem::exists(dir / "raw_meshes.smr"));
    }
    CHECK(!std::filesystem::exists(dir));  // removed with the spill
    {
      RecordSpillFile spill(dir, 1 << 16);
      const KeyedMesh m = smoothed_keyed(w, r, 8, s, nullptr, mem.store_bytes / 3, &spill, &part);
      CHECK(part.store_spilled_records > 0);
      CHECK(part.store_bytes > 0);
      CHECK(part.store_bytes <= mem.store_bytes / 3);
      CHECK(m.vertex == ref.vertex);
    }
  }
}

TEST_CASE("mesh smoothing: a trimmed raw mesh record cuts like the whole one", "[meshsmooth]") {
  // RawMeshStore::trim keeps what a box cuts; every later cut by a box inside it must decode the
  // arrays the untrimmed record gives (counts and normals included), and the record shrinks.
  Lattice lat;
  Index3 nlo, nhi;
  BrickMesh m = codec_ball(lat, nlo, nhi);
  m.normals.resize(m.positions.size());
  for (size_t v = 0; v < m.normals.size(); ++v) m.normals[v] = float(v) * 0.01f;
  std::vector<float> counts(m.vertex_count());
  for (size_t v = 0; v < counts.size(); ++v) counts[v] = float(v) * 0.37f;
  REQUIRE(m.vertex_count() > 500);
  for (int axis = 0; axis < 3; ++axis) {
    INFO("axis " << axis);
    RawMeshStore whole(lat, 1), trimmed(lat, 1);
    whole.put(0, m, counts);
    trimmed.put(0, m, counts);
    Index3 lo = nlo, hi = nhi;
    lo[axis] = (nlo[axis] + nhi[axis]) / 2;
    BrickMeshCutScratch cut;
    trimmed.trim(0, lo, hi, cut);
    CHECK(trimmed.resident_bytes() < whole.resident_bytes());
    CHECK(trimmed.resident_bytes() > 0);
    for (int sub = 0; sub < 3; ++sub) {
      Index3 a = lo, b = hi;
      if (sub == 1) a[axis] += 2;                          // a thinner slab
      if (sub == 2) b[(axis + 1) % 3] = (lo[(axis + 1) % 3] + hi[(axis + 1) % 3]) / 2;  // and half
      BrickMesh want, got;
      std::vector<float> want_counts, got_counts;
      std::vector<uint8_t> scratch;
      CHECK(whole.append_cut(0, a, b, true, true, want, want_counts, scratch, cut) == 3u);
      CHECK(trimmed.append_cut(0, a, b, true, true, got, got_counts, scratch, cut) == 3u);
      CHECK(want.vertex_count() > 0);
      CHECK(want.vertex_count() < m.vertex_count());
      CHECK(got.keys == want.keys);
      CHECK(got.positions == want.positions);
      CHECK(got.triangles == want.triangles);
      CHECK(got.normals == want.normals);
      CHECK(got_counts == want_counts);
    }
    // A box beyond every triangle leaves a record that cuts to nothing.
    trimmed.trim(0, {nhi[0] + 5, nhi[1] + 5, nhi[2] + 5}, {nhi[0] + 6, nhi[1] + 6, nhi[2] + 6},
                 cut);
    BrickMesh none;
    std::vector<float> none_counts;
    std::vector<uint8_t> scratch;
    trimmed.append_cut(0, lo, hi, true, true, none, none_counts, scratch, cut);
    CHECK(none.vertex_count() == 0);
    CHECK(none.triangle_count() == 0);
    CHECK(none_counts.empty());
    trimmed.release(0);
    CHECK(trimmed.resident_bytes() == 0);
  }
}

TEST_CASE("mesh smoothing: the overlapped passes keep a window of raw meshes, same output",
          "[meshsmooth]") {
  // A rod along x, 25 bricks long: pass 1 feeds brick layers along x, groups are smoothed as
  // soon as their ring is meshed and the layers behind them are freed, so the store never
  // holds the whole frame; the output is the one-brick result bit for bit.
  const double r = 0.01;
  World w;
  Lcg g;
  for (int i = 0; i <= 50; ++i)
    for (int j = -1; j <= 1; ++j)
      for (int k = -1; k <= 1; ++k)
        w.p.push_back({-0.5 + 0.02 * i + g.next(0.006), 0.02 * j + g.next(0.006),
                       0.02 * k + g.next(0.006)});
  for (auto method : {MeshSmoothingMethod::laplacian, MeshSmoothingMethod::weighted}) {
    MeshSmoothingSettings s;
    s.method = method;
    s.iterations = 3;
    INFO("method " << int(method));
    SmoothedRunStats one, st;
    const KeyedMesh ref = smoothed_keyed(w, r, 1 << 12, s, nullptr, UINT64_MAX, nullptr, &one);
    const KeyedMesh m = smoothed_keyed(w, r, 8, s, nullptr, UINT64_MAX, nullptr, &st);
    CHECK(m.vertex == ref.vertex);
    CHECK(m.triangles == ref.triangles);
    CHECK(st.store_total_bytes > 0);
    CHECK(st.store_bytes * 2 < st.store_total_bytes);
    CHECK(st.pipeline.bricks_with_triangles > 20);
  }
}

TEST_CASE("mesh smoothing: the pass's groups give each brick its one-brick result (and pass 1 "
          "freeing its scratch changes no mesh)",
          "[meshsmooth]") {
  // Bricks of 8 cells, 3 iterations (ring 7): the pass runs groups of G = 2 and 3 bricks per
  // axis here (4 by default); smooth_one_brick uses G = 1.
  const double r = 0.01;
  World w = jittered_ball(2 * r, 0.07, {0.0, 0.0, 0.0}, 0.3);
  BrickPlan plan;
  plan.lattice.anchor = {-0.0371, 0.0113, -0.0052};
  plan.lattice.dx = 0.5 * r;
  plan.brick_cells = 8;
  ZhuBridsonField field({r, 4 * r, 0.0});
  BrickStages stages;
  stages.field = &field;
  plan.halo = derive_halo(stages);
  InCoreBins bins(plan, to_lattice(w, plan.lattice));
  const Quantization q = make_quantization(plan.lattice, {-0.2, -0.2, -0.2}, {0.2, 0.2, 0.2});
  MeshSmoothingSettings s;
  s.method = MeshSmoothingMethod::taubin;
  s.iterations = 3;
  REQUIRE(smoothing_group_bricks(s, 8) == 4);
  RawMeshStore store(plan.lattice, bins.bricks().size());
  PipelineHooks first;
  std::vector<BrickMesh> plain(bins.bricks().size());
  first.meshed = [&](BrickResult& b, const LatticeParticles&) {
    store.put(b.index, b.mesh, {});
    plain[b.index] = b.mesh;
  };
  run_bricks(plan, stages, bins, 2, first);
  {
    // PipelineHooks::release_scratch frees the gather and field buffers between meshed and
    // finish (what a group smoothed beside pass 1 asks for); the next brick on that thread grows
    // them again, and every mesh stays the same.
    std::vector<BrickMesh> freed(bins.bricks().size());
    PipelineHooks again;
    std::atomic<size_t> asked{0};
    again.release_scratch = [&](const BrickResult& br) { return ++asked % 2 == br.index % 2; };
    again.finish = [&](BrickResult& br) { freed[br.index] = br.mesh; };
    run_bricks(plan, stages, bins, 2, again);
    CHECK(asked.load() == bins.bricks().size());
    size_t with = 0;
    for (size_t i = 0; i < plain.size(); ++i) {
      CHECK(freed[i].keys == plain[i].keys);
      CHECK(freed[i].positions == plain[i].positions);
      CHECK(freed[i].triangles == plain[i].triangles);
      with += !plain[i].empty();
    }
    CHECK(with > 20);
  }
  for (int64_t g : {2, 3}) {
    size_t checked = 0;
    PipelineHooks hooks;
    hooks.emit = [&](BrickResult& b) {
      BrickMesh one;
      smooth_one_brick(plan, s, q, bins.bricks(), store, b.index, one);
      CHECK(b.mesh.keys == one.keys);
      CHECK(b.mesh.positions == one.positions);
      CHECK(b.mesh.triangles == one.triangles);
      checked += !one.empty();
    };
    const MeshSmoothingPassStats st =
        run_mesh_smoothing_pass(plan, s, q, bins.bricks(), store, 2, hooks, g);
    CHECK(st.pipeline.bricks == bins.bricks().size());
    CHECK(checked > 20);
  }
}

namespace {

// RMS angle (degrees) between per-vertex normals and the sphere's radial directions about c.
double normal_rms_deg(const std::vector<float>& pos, const std::vector<float>& nrm,
                      const double c[3]) {
  double sum = 0;
  const size_t n = pos.size() / 3;
  for (size_t v = 0; v < n; ++v) {
    double d[3], dot = 0, dl = 0, nl = 0;
    for (int a = 0; a < 3; ++a) {
      d[a] = pos[3 * v + a] - c[a];
      dot += d[a] * nrm[3 * v + a];
      dl += d[a] * d[a];
      nl += double(nrm[3 * v + a]) * nrm[3 * v + a];
    }
    const double ang = std::acos(std::clamp(dot / std::sqrt(dl * nl), -1.0, 1.0)) * 180 / M_PI;
    sum += ang * ang;
  }
  return std::sqrt(sum / double(n));
}

}  // namespace

TEST_CASE("normals: area-weighted normals of a sphere, and normal smoothing of a jittered one",
          "[meshsmooth][normals]") {
  Lattice lat;
  lat.dx = 0.01;
  // rho = 20 cells (at 10 cells the marching-cubes facets alone give 2.2° RMS).
  const double c[3] = {0.0013, -0.0021, 0.0007}, rho = 0.2;
  LocalMesh m = mc_sphere(lat, c, rho, 24);
  REQUIRE(m.keys.size() > 6000);
  VertexLists tris, nbr;
  build_vertex_triangles(m.keys.size(), m.triangles, tris);
  build_vertex_neighbours(m.keys.size(), m.triangles, nbr);
  std::vector<float> n(m.positions.size());
  area_weighted_normals(m.positions, m.triangles, tris, {}, {}, n);
  const double clean = normal_rms_deg(m.positions, n, c);
  for (size_t v = 0; v < m.keys.size(); ++v)
    CHECK(std::abs(std::hypot(n[3 * v], n[3 * v + 1], n[3 * v + 2]) - 1.0) < 1e-6);
  // Jitter every vertex by up to ±0.2 Δx per axis: noisy face normals.
  std::vector<float> jit = m.positions;
  Lcg g;
  for (float& x : jit) x += float(g.next(0.2 * lat.dx));
  area_weighted_normals(jit, m.triangles, tris, {}, {}, n);
  const double noisy = normal_rms_deg(jit, n, c);
  std::vector<float> s1 = n, s4 = n;
  smooth_normals(nbr, 1, {}, s1);
  smooth_normals(nbr, 4, {}, s4);
  const double one = normal_rms_deg(jit, s1, c), four = normal_rms_deg(jit, s4, c);
  std::printf("[normals] MC sphere rho = 20 dx: area normals %.3f deg RMS; jittered %.3f deg, "
              "smoothed 1 step %.3f, 4 steps %.3f\n", clean, noisy, one, four);
  CHECK(clean < 1.5);  // the bound for fine meshes: 2–3°
  CHECK(noisy > 2 * clean);
  CHECK(one < 0.8 * noisy);
  CHECK(four < one);
  // Only the targets are exact: smoothing a subset reads K rings and matches the whole result.
  std::vector<uint8_t> target(m.keys.size(), 0);
  for (size_t v = 0; v < target.size(); v += 7) target[v] = 1;
  std::vector<float> part = n;
  smooth_normals(nbr, 4, target, part);
  for (size_t v = 0; v < target.size(); ++v)
    if (target[v])
      for (int a = 0; a < 3; ++a) CHECK(part[3 * v + a] == s4[3 * v + a]);
}

TEST_CASE("normals: area normals and normal smoothing are bricked == monolithic bit for bit",
          "[meshsmooth][normals][bricks]") {
  const double r = 0.01;
  World w = jittered_ball(2 * r, 0.09, {0.0, 0.0, 0.0}, 0.3);
  for (int i = 0; i < 6; ++i) w.p.push_back({0.12 + 0.02 * i, 0.005, 0.0});
  w.p.push_back({-0.16, 0.0, 0.03});
  struct Case {
    NormalMode mode;
    int iterations, normal_smoothing;
  };
  for (const Case& cs : {Case{NormalMode::area, 0, 0}, Case{NormalMode::area, 3, 0},
                         Case{NormalMode::area, 2, 2}, Case{NormalMode::area, 0, 3},
                         Case{NormalMode::field, 0, 2}, Case{NormalMode::sph, 3, 1}}) {
    MeshSmoothingSettings s;
    s.method = MeshSmoothingMethod::weighted;
    s.iterations = cs.iterations;
    s.area_normals = cs.mode == NormalMode::area;
    s.normal_smoothing = cs.normal_smoothing;
    INFO("mode " << int(cs.mode) << " iterations " << cs.iterations << " normal smoothing "
                 << cs.normal_smoothing);
    const KeyedMesh ref = smoothed_keyed(w, r, 1 << 12, s, nullptr, UINT64_MAX, nullptr, nullptr,
                                         cs.mode);
    REQUIRE(ref.normal.size() == ref.vertex.size());
    REQUIRE(analyze_mesh(ref.positions, ref.indices).closed_manifold);
    for (int b : {8, 16, 17}) {
      INFO("brick " << b);
      // smoothed_keyed throws "seam normal differs" if two bricks disagree on a vertex.
      const KeyedMesh m = smoothed_keyed(w, r, b, s, nullptr, UINT64_MAX, nullptr, nullptr,
                                         cs.mode);
      CHECK(m == ref);
    }
    if (cs.mode == NormalMode::area) {
      // The stored normals are the final mesh's own area-weighted normals.
      auto fn = [&](const KeyedMesh& k) {
        std::vector<double> acc(k.positions.size(), 0.0);
        for (size_t t = 0; t < k.indices.size(); t += 3) {
          const float* p[3] = {&k.positions[3 * k.indices[t]], &k.positions[3 * k.indices[t + 1]],
                               &k.positions[3 * k.indices[t + 2]]};
          double e1[3], e2[3];
          for (int a = 0; a < 3; ++a) {
            e1[a] = double(p[1][a]) - p[0][a];
            e2[a] = double(p[2][a]) - p[0][a];
          }
          const double cr[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                                e1[0] * e2[1] - e1[1] * e2[0]};
          for (int q = 0; q < 3; ++q)
            for (int a = 0; a < 3; ++a) acc[3 * k.indices[t + q] + a] += cr[a];
        }
        double worst = 0;  // largest component difference (acos near 1 is too coarse)
        for (size_t v = 0; v < k.positions.size() / 3; ++v) {
          const double l = std::hypot(acc[3 * v], acc[3 * v + 1], acc[3 * v + 2]);
          for (int a = 0; a < 3; ++a)
            worst = std::max(worst, std::abs(acc[3 * v + a] / l - k.normals[3 * v + a]));
        }
        return worst;
      };
      if (cs.normal_smoothing == 0) CHECK(fn(ref) < 1e-6);
    }
  }
}
