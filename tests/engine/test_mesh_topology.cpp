// analyze_mesh / weld_by_position on meshes with known topology: cube (χ=2, volume 1), open
// square, torus (χ=0), bowtie (non-manifold vertex), fins, flipped faces, split faces.
#include <catch2/catch.hpp>

#include <cmath>

#include "engine/mesh/mesh_topology.h"
#include "tests/io/cache_test_meshes.h"

using namespace surfstream;
using namespace surfstream::cachetest;

TEST_CASE("topology: cube is a closed manifold with chi 2 and volume 1", "[cache][topology]") {
  for (int n : {1, 4}) {
    SimpleMesh m = cube_grid(n);
    MeshReport r = analyze_mesh(m.positions, m.triangles);
    INFO("n = " << n);
    CHECK(r.closed_manifold);
    CHECK(r.euler == 2);
    CHECK(r.components == 1);
    CHECK(r.boundary_edges == 0);
    CHECK(r.nonmanifold_edges == 0);
    CHECK(r.nonmanifold_vertices == 0);
    CHECK(r.inconsistent_orientation_edges == 0);
    CHECK(r.degenerate_triangles == 0);
    CHECK(r.volume == Approx(1.0).epsilon(1e-12));
    CHECK(r.edges == 3 * r.triangles / 2);
    REQUIRE(r.component_euler.size() == 1);
    CHECK(r.component_euler[0] == 2);
    CHECK(r.component_closed[0]);
  }
  SimpleMesh c = cube_grid(1);
  MeshReport r = analyze_mesh(c.positions, c.triangles);
  CHECK(r.vertices == 8);
  CHECK(r.edges == 18);
  CHECK(r.triangles == 12);
}

TEST_CASE("topology: open square has boundary edges", "[cache][topology]") {
  std::vector<float> p{0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
  std::vector<uint32_t> t{0, 1, 2, 0, 2, 3};
  MeshReport r = analyze_mesh(p, t);
  CHECK_FALSE(r.closed_manifold);
  CHECK(r.boundary_edges == 4);
  CHECK(r.edges == 5);
  CHECK(r.euler == 1);
  CHECK(r.nonmanifold_vertices == 0);
  CHECK(r.components == 1);
}

TEST_CASE("topology: torus has chi 0", "[cache][topology]") {
  SimpleMesh m = torus(96, 48);
  MeshReport r = analyze_mesh(m.positions, m.triangles);
  CHECK(r.closed_manifold);
  CHECK(r.euler == 0);
  const double exact = 2 * M_PI * M_PI * 2.0 * 0.25;
  CHECK(r.volume == Approx(exact).epsilon(0.01));
  CHECK(r.volume > 0);
}

TEST_CASE("topology: bowtie vertex, fin edge, flipped face, two components",
          "[cache][topology]") {
  {  // two triangles sharing one vertex
    std::vector<float> p{0, 0, 0, 1, 0, 0, 1, 1, 0, -1, 0, 0, -1, -1, 0};
    std::vector<uint32_t> t{0, 1, 2, 0, 3, 4};
    MeshReport r = analyze_mesh(p, t);
    CHECK(r.nonmanifold_vertices == 1);
    CHECK(r.nonmanifold_edges == 0);
    CHECK(r.boundary_edges == 6);
    CHECK(r.components == 1);
    CHECK_FALSE(r.closed_manifold);
  }
  {  // three triangles on one edge
    std::vector<float> p{0, 0, 0, 1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1};
    std::vector<uint32_t> t{0, 1, 2, 1, 0, 3, 0, 1, 4};
    MeshReport r = analyze_mesh(p, t);
    CHECK(r.nonmanifold_edges == 1);
    CHECK_FALSE(r.closed_manifold);
  }
  {  // cube with one flipped triangle
    SimpleMesh m = cube_grid(1);
    std::swap(m.triangles[1], m.triangles[2]);
    MeshReport r = analyze_mesh(m.positions, m.triangles);
    CHECK(r.inconsistent_orientation_edges == 3);
    CHECK(r.boundary_edges == 0);
    CHECK_FALSE(r.closed_manifold);
  }
  {  // two disjoint cubes
    SimpleMesh a = cube_grid(2), b = cube_grid(1, {3, 0, 0});
    const uint32_t off = uint32_t(a.positions.size() / 3);
    a.positions.insert(a.positions.end(), b.positions.begin(), b.positions.end());
    for (uint32_t i : b.triangles) a.triangles.push_back(i + off);
    MeshReport r = analyze_mesh(a.positions, a.triangles);
    CHECK(r.components == 2);
    CHECK(r.euler == 4);
    CHECK(r.component_euler == std::vector<int64_t>{2, 2});
    CHECK(r.closed_manifold);
    CHECK(r.volume == Approx(2.0));
  }
  {  // repeated-index triangle
    std::vector<float> p{0, 0, 0, 1, 0, 0, 0, 1, 0};
    std::vector<uint32_t> t{0, 1, 1};
    MeshReport r = analyze_mesh(p, t);
    CHECK(r.degenerate_triangles == 1);
    CHECK_FALSE(r.closed_manifold);
  }
}

TEST_CASE("weld: faces with their own vertices weld into the closed cube", "[cache][topology]") {
  SimpleMesh c = cube_grid(3);
  // Unshare: every triangle gets its own three vertices (+ a per-vertex normal).
  std::vector<float> p, nrm;
  std::vector<uint32_t> t;
  for (size_t i = 0; i < c.triangles.size(); ++i) {
    const uint32_t v = c.triangles[i];
    for (int a = 0; a < 3; ++a) p.push_back(c.positions[3 * v + a]);
    for (int a = 0; a < 3; ++a) nrm.push_back(float(i));  // marks first occurrence
    t.push_back(uint32_t(i));
  }
  MeshReport before = analyze_mesh(p, t);
  CHECK(before.components == c.triangles.size() / 3);
  WeldResult w = weld_by_position(p, t, nrm);
  CHECK(w.positions.size() == c.positions.size());
  CHECK(w.dropped_triangles == 0);
  MeshReport r = analyze_mesh(w.positions, w.triangles);
  CHECK(r.closed_manifold);
  CHECK(r.euler == 2);
  CHECK(r.volume == Approx(1.0));
  // Normals come from the first occurrence (smallest input index) of each position.
  for (size_t v = 0; v < p.size() / 3; ++v) {
    const uint32_t nv = w.remap[v];
    CHECK(w.normals[3 * nv] <= float(v));
  }
  // Deterministic: a permuted input gives the same welded positions.
  std::vector<float> p2(p.rbegin(), p.rend());  // reverses xyz order too -> fix per vertex
  for (size_t v = 0; v < p2.size(); v += 3) std::swap(p2[v], p2[v + 2]);
  std::vector<uint32_t> t2;
  const uint32_t nvtx = uint32_t(p.size() / 3);
  for (uint32_t i : t) t2.push_back(nvtx - 1 - i);
  WeldResult w2 = weld_by_position(p2, t2);
  CHECK(w2.positions == w.positions);
}

TEST_CASE("weld: -0 equals +0, collapsed triangles are dropped", "[cache][topology]") {
  std::vector<float> p{0.f, 1, 2, -0.f, 1, 2, 5, 5, 5, 6, 6, 6};
  std::vector<uint32_t> t{0, 1, 2, 0, 2, 3};
  WeldResult w = weld_by_position(p, t);
  CHECK(w.positions.size() == 9);
  CHECK(w.dropped_triangles == 1);
  CHECK(w.triangles.size() == 3);
  WeldResult k = weld_by_position(p, t, {}, false);
  CHECK(k.triangles.size() == 6);
}
