// Vertex attributes (vertex_attributes.h): Shepard interpolation reproduces constant fields
// exactly and linear fields inside a symmetric particle lattice, the result depends only on
// the particles within the support (extra far particles do not change a bit), the Σw = 0
// fallback, and the halo covers the kernel support for every field method.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>

#include "engine/error.h"
#include "engine/fields/field_factory.h"
#include "engine/mesh/vertex_attributes.h"
#include "engine/particle_bins.h"
#include "engine/pipeline/brick_pipeline.h"

using namespace surfstream;

namespace {

/// A cubic lattice of particles, spacing s, n per axis, centred on 0; velocity = f(x).
LatticeParticles lattice_block(int n, float s, bool linear) {
  LatticeParticles p;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const float x = (i - (n - 1) / 2.0f) * s, y = (j - (n - 1) / 2.0f) * s,
                    z = (k - (n - 1) / 2.0f) * s;
        p.x.push_back(x);
        p.y.push_back(y);
        p.z.push_back(z);
        p.vx.push_back(linear ? x : 1.5f);
        p.vy.push_back(linear ? 0.f : -2.25f);
        p.vz.push_back(linear ? 0.f : 0.75f);
        p.density.push_back(linear ? 1000.f + y : 997.f);
      }
  return p;
}

BrickMesh points_mesh(const std::vector<std::array<float, 3>>& pts) {
  BrickMesh m;
  for (size_t i = 0; i < pts.size(); ++i) {
    m.keys.push_back(i);
    m.positions.insert(m.positions.end(), pts[i].begin(), pts[i].end());
  }
  return m;
}

const VertexAttribute& attr(const BrickMesh& m, const char* name) {
  for (const VertexAttribute& a : m.attributes)
    if (a.name == name) return a;
  FAIL("no attribute " << name);
  return m.attributes.front();
}

}  // namespace

TEST_CASE("vertex attributes: constant and linear fields", "[attributes]") {
  Lattice lat;
  lat.dx = 0.005;
  VertexAttributeSettings s;
  s.velocity = s.density = true;
  s.support = 0.04;
  s.fallback_reach = 0.04;
  const std::vector<std::array<float, 3>> pts = {
      {0.f, 0.f, 0.f}, {0.013f, -0.007f, 0.021f}, {-0.031f, 0.004f, 0.f}, {0.1f, 0.1f, 0.1f}};
  {
    LatticeParticles p = lattice_block(9, 0.02f, false);
    sort_global_order(lat, p);
    BrickMesh m = points_mesh(pts);
    interpolate_vertex_attributes(lat, p, s, m);
    REQUIRE(m.attributes.size() == 2);
    CHECK(m.attributes[0].name == "velocity");
    CHECK(m.attributes[1].name == "density");
    const VertexAttribute& v = attr(m, "velocity");
    for (size_t i = 0; i < pts.size(); ++i) {
      CHECK(v.values[3 * i] == 1.5f);  // clamped convex combination of equal values
      CHECK(v.values[3 * i + 1] == -2.25f);
      CHECK(v.values[3 * i + 2] == 0.75f);
      CHECK(attr(m, "density").values[i] == 997.f);
    }
  }
  {
    // Linear v = (x, 0, 0): at interior points of a symmetric lattice the weights are
    // symmetric, so Shepard reproduces x up to rounding (|error| < 1e-6).
    LatticeParticles p = lattice_block(11, 0.02f, true);
    sort_global_order(lat, p);
    BrickMesh m = points_mesh({pts[0], pts[1], pts[2]});
    interpolate_vertex_attributes(lat, p, s, m);
    const VertexAttribute& v = attr(m, "velocity");
    for (size_t i = 0; i < 3; ++i) {
      INFO("point " << i);
      CHECK(std::fabs(v.values[3 * i] - pts[i][0]) < 2e-3f);  // off-lattice: weights asymmetric
      CHECK(v.values[3 * i + 1] == 0.f);
    }
    CHECK(std::fabs(v.values[0]) < 1e-6f);  // the lattice centre
  }
}

TEST_CASE("vertex attributes: only particles within the support matter, in global order",
          "[attributes]") {
  Lattice lat;
  lat.dx = 0.005;
  VertexAttributeSettings s;
  s.velocity = true;
  s.support = 0.04;
  s.fallback_reach = 0.04;
  LatticeParticles p = lattice_block(7, 0.017f, true);
  for (size_t i = 0; i < p.size(); ++i) p.vy[i] = std::sin(37.f * p.x[i] + 11.f * p.z[i]);
  LatticeParticles q = p;
  // q: more particles beyond the support of every query point, appended in another order.
  for (int i = 0; i < 500; ++i) {
    q.x.push_back(0.3f + 0.001f * float(i % 17));
    q.y.push_back(-0.2f - 0.001f * float(i % 13));
    q.z.push_back(0.25f);
    q.vx.push_back(float(i));
    q.vy.push_back(-float(i));
    q.vz.push_back(1.f);
    q.density.push_back(2.f);
  }
  std::reverse(q.x.begin(), q.x.end());
  std::reverse(q.y.begin(), q.y.end());
  std::reverse(q.z.begin(), q.z.end());
  std::reverse(q.vx.begin(), q.vx.end());
  std::reverse(q.vy.begin(), q.vy.end());
  std::reverse(q.vz.begin(), q.vz.end());
  std::reverse(q.density.begin(), q.density.end());
  sort_global_order(lat, p);
  sort_global_order(lat, q);
  const std::vector<std::array<float, 3>> pts = {
      {0.011f, 0.002f, -0.013f}, {0.05f, 0.05f, 0.05f}, {-0.02f, 0.031f, 0.007f}};
  BrickMesh a = points_mesh(pts), b = points_mesh(pts);
  interpolate_vertex_attributes(lat, p, s, a);
  interpolate_vertex_attributes(lat, q, s, b);
  CHECK(a.attributes == b.attributes);
}

TEST_CASE("vertex attributes: fallback when no particle is within the support", "[attributes]") {
  Lattice lat;
  lat.dx = 0.005;
  VertexAttributeSettings s;
  s.velocity = s.density = true;
  s.support = 0.04;
  s.fallback_reach = 0.1;
  s.velocity_fallback = {0.5f, 0.f, -0.5f};
  s.density_fallback = 990.f;
  LatticeParticles p;
  for (float x : {0.f, 0.2f}) {
    p.x.push_back(x);
    p.y.push_back(0.f);
    p.z.push_back(0.f);
    p.vx.push_back(x + 1.f);
    p.vy.push_back(2.f);
    p.vz.push_back(3.f);
    p.density.push_back(1000.f + x);
  }
  sort_global_order(lat, p);
  // 0.05 from particle 0 (outside the support, inside the reach); 0.5 from both.
  BrickMesh m = points_mesh({{0.05f, 0.f, 0.f}, {0.f, 0.5f, 0.f}});
  interpolate_vertex_attributes(lat, p, s, m);
  const VertexAttribute& v = attr(m, "velocity");
  CHECK(v.values[0] == 1.f);
  CHECK(v.values[1] == 2.f);
  CHECK(attr(m, "density").values[0] == 1000.f);
  CHECK(v.values[3] == 0.5f);
  CHECK(v.values[5] == -0.5f);
  CHECK(attr(m, "density").values[1] == 990.f);
  // Particles without the requested attribute are refused.
  LatticeParticles bare;
  bare.x = p.x;
  bare.y = p.y;
  bare.z = p.z;
  CHECK_THROWS_AS(interpolate_vertex_attributes(lat, bare, s, m), Error);
}

TEST_CASE("vertex attributes: the halo covers the kernel support for every method",
          "[attributes]") {
  for (const std::string& method : field_methods()) {
    for (double K : {2.5, 4.0, 6.0}) {
      FieldOptions fo;
      fo.method = method;
      fo.particle_radius = 0.01;
      fo.kernel_radius = K;
      auto field = make_field(fo);
      BrickStages st;
      st.field = field.get();
      st.vertex_query_radius = K * 0.01;
      INFO(method << " K " << K);
      CHECK(derive_halo(st).particle_reach >= K * 0.01);
      // The query radius only ever widens the field's own reach.
      CHECK(derive_halo(st).particle_reach == std::max(field->halo().particle_reach, K * 0.01));
    }
  }
}
