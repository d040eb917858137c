// Per-vertex normals (vertex_normals.h): accuracy against analytic spheres, unit length and
// orientation, and bit-identical seam normals (bricked == monolithic, normals included).
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <random>

#include "engine/kernels/sph_kernel.h"
#include "engine/fields/zhu_bridson.h"
#include "engine/mesh/vertex_normals.h"
#include "engine/node_stages/grid_smoothing.h"
#include "engine/node_stages/pde_reinit.h"
#include "engine_helpers.h"

using namespace surfstream;
using namespace surfstream::testing;

namespace {

struct AngleStats {
  double rms_deg = 0, max_deg = 0, max_len_err = 0;
  size_t n = 0;
  bool outward = true;
};

// Angles between the mesh normals and the sphere normals (x − c)/|x − c|.
AngleStats against_sphere(const KeyedMesh& m, std::array<double, 3> c) {
  AngleStats s;
  double sum = 0;
  for (auto& [k, p] : m.vertex) {
    const auto& nrm = m.normal.at(k);
    double d[3] = {p[0] - c[0], p[1] - c[1], p[2] - c[2]};
    double dl = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    double nl = std::sqrt(double(nrm[0]) * nrm[0] + double(nrm[1]) * nrm[1] +
                          double(nrm[2]) * nrm[2]);
    s.max_len_err = std::max(s.max_len_err, std::abs(nl - 1.0));
    double cosv = (d[0] * nrm[0] + d[1] * nrm[1] + d[2] * nrm[2]) / (dl * nl);
    if (cosv <= 0) s.outward = false;
    double a = std::acos(std::clamp(cosv, -1.0, 1.0)) * 180.0 / M_PI;
    sum += a * a;
    s.max_deg = std::max(s.max_deg, a);
    s.n++;
  }
  s.rms_deg = std::sqrt(sum / double(s.n));
  return s;
}

// Area-weighted face normals of the (stitched, closed) mesh at each vertex: the reconstructed
// surface's own normals, to compare the per-vertex normals with.
std::vector<std::array<double, 3>> face_normals(const KeyedMesh& m) {
  std::vector<std::array<double, 3>> n(m.positions.size() / 3, {0, 0, 0});
  for (size_t t = 0; t + 2 < m.indices.size(); t += 3) {
    const float* p[3] = {&m.positions[3 * m.indices[t]], &m.positions[3 * m.indices[t + 1]],
                         &m.positions[3 * m.indices[t + 2]]};
    double e1[3], e2[3];
    for (int a = 0; a < 3; ++a) {
      e1[a] = double(p[1][a]) - p[0][a];
      e2[a] = double(p[2][a]) - p[0][a];
    }
    const double c[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                         e1[0] * e2[1] - e1[1] * e2[0]};
    for (int k = 0; k < 3; ++k)
      for (int a = 0; a < 3; ++a) n[m.indices[t + k]][a] += c[a];
  }
  return n;
}

double rms_against_faces(const KeyedMesh& m) {
  auto fn = face_normals(m);
  double sum = 0;
  for (size_t v = 0; v < fn.size(); ++v) {
    const float* q = &m.normals[3 * v];
    const double l = std::sqrt(fn[v][0] * fn[v][0] + fn[v][1] * fn[v][1] + fn[v][2] * fn[v][2]);
    const double cosv = (fn[v][0] * q[0] + fn[v][1] * q[1] + fn[v][2] * q[2]) / l;
    const double a = std::acos(std::clamp(cosv, -1.0, 1.0)) * 180.0 / M_PI;
    sum += a * a;
  }
  return std::sqrt(sum / double(fn.size()));
}

const char* mode_name(NormalMode m) {
  return m == NormalMode::field ? "field" : m == NormalMode::grid ? "grid" : "sph";
}

}  // namespace

TEST_CASE("normals: single particle sphere, field and grid", "[normals]") {
  const double r = 1.0, dx = r / 8, R = 4 * r;
  World w;
  w.p.push_back({0.3 * dx, -0.17 * dx, 0.41 * dx});
  for (NormalMode mode : {NormalMode::field, NormalMode::grid, NormalMode::sph}) {
    KeyedMesh m = reconstruct_keyed(w, r, dx, R, 16, {0, 0, 0}, 2, false, {}, mode);
    REQUIRE(m.vertex.size() > 1000);
    REQUIRE(m.normal.size() == m.vertex.size());
    REQUIRE(m.normals.size() == m.positions.size());
    AngleStats s = against_sphere(m, w.p[0]);
    std::printf("[normals] single particle r=8dx, %s: RMS %.4f deg, max %.4f deg (%zu vertices)\n",
                mode_name(mode), s.rms_deg, s.max_deg, s.n);
    CHECK(s.outward);
    CHECK(s.max_len_err < 1e-6);
    // field and sph are gradients of radial functions of the one particle: exact up to float.
    CHECK(s.rms_deg < (mode == NormalMode::grid ? 2.0 : 0.01));
  }
}

TEST_CASE("normals: particle ball against its best-fit sphere", "[normals]") {
  // A ball of concentric Fibonacci shells, spacing Δp = 1 along and across shells (~8k
  // particles), r = 0.5, R = 3Δp, Δx = 0.25: a sphere up to particle-scale bumps. (A cubic-
  // lattice ball is a faceted polyhedron, 3.9–4.3° RMS from any sphere with either mode.)
  const double r = 0.5, dx = 0.25, R = 3.0;
  const std::array<double, 3> c{0.13, -0.21, 0.07};
  World w;
  w.p.push_back(c);
  for (int shell = 1; shell <= 12; ++shell) {
    const double rho = shell;
    const int n = int(std::lround(4 * M_PI * rho * rho));
    for (int i = 0; i < n; ++i) {
      const double z = 1 - (2 * i + 1.0) / n, s = std::sqrt(1 - z * z);
      const double ph = i * M_PI * (3 - std::sqrt(5.0)) + shell;
      w.p.push_back({c[0] + rho * s * std::cos(ph), c[1] + rho * s * std::sin(ph), c[2] + rho * z});
    }
  }
  for (NormalMode mode : {NormalMode::field, NormalMode::grid, NormalMode::sph}) {
    KeyedMesh m = reconstruct_keyed(w, r, dx, R, 32, {0, 0, 0}, 2, false, {}, mode);
    REQUIRE(m.vertex.size() > 10000);
    MeshReport rep = analyze_mesh(m.positions, m.indices);
    REQUIRE(rep.closed_manifold);
    // Best-fit sphere about the (known) centre of the ball: the mean vertex distance.
    double rad = 0;
    for (auto& [k, p] : m.vertex)
      rad += std::sqrt(std::pow(p[0] - c[0], 2) + std::pow(p[1] - c[1], 2) +
                       std::pow(p[2] - c[2], 2));
    rad /= double(m.vertex.size());
    AngleStats s = against_sphere(m, c);
    const double faces = rms_against_faces(m);
    std::printf("[normals] shell ball (%zu particles, fit radius %.3f), %s: vs sphere RMS %.3f deg "
                "(max %.3f); vs the mesh's area-weighted face normals RMS %.3f deg\n",
                w.p.size(), rad, mode_name(mode), s.rms_deg,
                s.max_deg, faces);
    CHECK(s.outward);
    CHECK(s.max_len_err < 1e-6);
    CHECK(s.rms_deg < 2.0);
    CHECK(faces < 2.0);
  }
}

TEST_CASE("normals: lattice ball, field normals follow the faceted surface", "[normals]") {
  // The cubic-lattice ball (7153 particles, R = 3Δp) is faceted, so it is compared with the
  // mesh's own face normals; its deviation from the best-fit sphere is printed for reference.
  const double r = 0.5, dx = 0.25, R = 3.0;
  const std::array<double, 3> c{0.13, -0.21, 0.07};
  World w = from_scene_lattice(1.0, 12.0, c);
  KeyedMesh m = reconstruct_keyed(w, r, dx, R, 32, {0, 0, 0}, 2, false, {}, NormalMode::field);
  AngleStats s = against_sphere(m, c);
  const double faces = rms_against_faces(m);
  std::printf("[normals] lattice ball (%zu particles), field: vs best-fit sphere RMS %.3f deg; "
              "vs face normals RMS %.3f deg\n", w.p.size(), s.rms_deg, faces);
  CHECK(s.outward);
  CHECK(faces < 2.0);
}

TEST_CASE("normals: seam vertices get bit-identical normals, bricked == monolithic",
          "[normals][bricks]") {
  const double r = 0.05, dx = 0.5 * r, R = 4 * r;
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  World w = from_scene_lattice(2 * r, 0.45, {0.11, 0.02, -0.05});
  for (auto& p : w.p)
    for (double& x : p) x += 0.2 * r * u(rng);
  for (int i = 0; i < 20; ++i) w.p.push_back({0.7 + 0.02 * i, 0.3 * u(rng), 0.3 * u(rng)});
  const std::array<double, 3> anchor{0.3711, -1.25, 5.1};
  GridSmoothing gs({2, GridSmoothingSettings::Mode::gaussian});
  PdeReinit pr({2, PdeReinitSettings::Sign::peng, true});
  struct Case {
    NormalMode mode;
    std::vector<const NodeStage*> st;
  };
  for (const Case& cs : {Case{NormalMode::field, {}}, Case{NormalMode::grid, {}},
                         Case{NormalMode::sph, {}},
                         Case{NormalMode::field, {&gs}}, Case{NormalMode::grid, {&gs, &pr}}}) {
    KeyedMesh mono = reconstruct_keyed(w, r, dx, R, 4096, anchor, 1, false, cs.st, cs.mode);
    REQUIRE(mono.triangles.size() > 5000);
    REQUIRE(mono.normal.size() == mono.vertex.size());
    for (int b : {8, 16, 17}) {
      INFO("mode " << int(cs.mode) << " stages " << cs.st.size() << " brick " << b);
      // reconstruct_keyed throws "seam normal differs" if two bricks disagree on a vertex.
      KeyedMesh br = reconstruct_keyed(w, r, dx, R, b, anchor, 2, false, cs.st, cs.mode);
      CHECK(br.bricks_with_triangles > 1);
      CHECK(br == mono);
    }
  }
  // Normals do not change the mesh.
  CHECK(reconstruct_keyed(w, r, dx, R, 16, anchor, 2, false, {}, NormalMode::grid).vertex ==
        reconstruct_keyed(w, r, dx, R, 16, anchor, 2).vertex);
}

TEST_CASE("normals: derive_halo adds one node for grid normals", "[normals]") {
  ZhuBridsonField f({0.5, 2.0, 0.0});
  PdeReinit pr({3, PdeReinitSettings::Sign::peng, true});
  BrickStages st;
  st.field = &f;
  st.node_stages = {&pr};
  CHECK(derive_halo(st).node_halo == 3);
  st.normals = NormalMode::field;
  CHECK(derive_halo(st).node_halo == 3);
  st.normals = NormalMode::grid;
  CHECK(derive_halo(st).node_halo == 4);
  CHECK(derive_halo(st).particle_reach == 2.0);
  // sph normals read the densities of the particles within h_c of a vertex: reach 2 h_c.
  st.normals = NormalMode::sph;
  st.normal_support = 2.0;
  CHECK(derive_halo(st).node_halo == 3);
  CHECK(derive_halo(st).particle_reach == 4.0);
  st.normal_support = 0.5;
  CHECK(derive_halo(st).particle_reach == 2.0);
}

TEST_CASE("normals: sph normals are the colour field's gradient direction", "[normals]") {
  // Two particles: c(x) = P(|x − a|/h)/ρ̂_a + P(|x − b|/h)/ρ̂_b with ρ̂ = P(0) + P(|a − b|/h);
  // a central difference of c agrees with −n.
  const double h = 1.0;
  LatticeParticles p;
  p.x = {0.0f, 0.6f};
  p.y = {0.0f, 0.1f};
  p.z = {0.0f, -0.05f};
  Lattice lat;
  const std::vector<float> x = {0.3f, 0.55f, 0.2f, -0.4f, 0.1f, 0.3f};
  std::vector<float> n(6);
  sph_gradient_normals(lat, p, h, x, n);
  const double d = std::hypot(0.6, 0.1, 0.05);
  const double rho = 1.0 + cubic_spline_shape(d / h);
  auto c = [&](double a, double b, double e) {
    double s = 0;
    for (int j = 0; j < 2; ++j)
      s += cubic_spline_shape(std::hypot(a - p.x[j], b - p.y[j], e - p.z[j]) / h) / rho;
    return s;
  };
  for (int v = 0; v < 2; ++v) {
    const double q[3] = {x[3 * v], x[3 * v + 1], x[3 * v + 2]}, eps = 1e-6;
    double g[3];
    for (int a = 0; a < 3; ++a) {
      double hi[3] = {q[0], q[1], q[2]}, lo[3] = {q[0], q[1], q[2]};
      hi[a] += eps;
      lo[a] -= eps;
      g[a] = (c(hi[0], hi[1], hi[2]) - c(lo[0], lo[1], lo[2])) / (2 * eps);
    }
    const double gl = std::hypot(g[0], g[1], g[2]);
    for (int a = 0; a < 3; ++a) CHECK(n[3 * v + a] == Approx(-g[a] / gl).margin(1e-5));
  }
}
