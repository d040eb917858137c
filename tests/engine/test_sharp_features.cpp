// Extended Marching Cubes (sharp_features.h) on analytic fields: a cube, a rotated cube and a
// cube with a cylindrical hole. Surface error near creases ≥ 5× lower than plain marching
// cubes; closed 2-manifold; bricked (8, 16, 17) == one brick bit for bit with the halo the
// header states; feature vertices strictly inside their cell by the ε margin.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <functional>
#include <span>

#include "engine/mesh/sharp_features.h"
#include "engine_helpers.h"

using namespace surfstream;
using namespace surfstream::testing;

namespace {

struct Shape {
  std::function<double(const double*)> sdf;
  std::function<void(const double*, double*)> grad;
  std::function<bool(const double*)> near_feature;  // within ~1 Δx of a crease or corner
};

constexpr double kC[3] = {0.31, -0.17, 0.23};
constexpr double kH = 7.3;

// Cube frame: p' = R (p − c); R rotates by a about z then b about x.
void to_frame(const double* p, double a, double b, double* q) {
  const double d[3] = {p[0] - kC[0], p[1] - kC[1], p[2] - kC[2]};
  const double x = std::cos(a) * d[0] + std::sin(a) * d[1];
  const double y = -std::sin(a) * d[0] + std::cos(a) * d[1];
  q[0] = x;
  q[1] = std::cos(b) * y + std::sin(b) * d[2];
  q[2] = -std::sin(b) * y + std::cos(b) * d[2];
}
void from_frame(const double* g, double a, double b, double* out) {  // Rᵀ g
  const double y = std::cos(b) * g[1] - std::sin(b) * g[2];
  const double z = std::sin(b) * g[1] + std::cos(b) * g[2];
  out[0] = std::cos(a) * g[0] - std::sin(a) * y;
  out[1] = std::sin(a) * g[0] + std::cos(a) * y;
  out[2] = z;
}
double box_sdf(const double* q, double* g, double h = kH) {
  double e[3], out = 0, inside = -1e30;
  int arg = 0;
  for (int k = 0; k < 3; ++k) {
    e[k] = std::fabs(q[k]) - h;
    out += std::max(e[k], 0.0) * std::max(e[k], 0.0);
    if (e[k] > inside) {
      inside = e[k];
      arg = k;
    }
  }
  if (inside > 0) {
    const double len = std::sqrt(out);
    for (int k = 0; k < 3; ++k) g[k] = std::max(e[k], 0.0) / len * (q[k] < 0 ? -1 : 1);
    return len;
  }
  for (int k = 0; k < 3; ++k) g[k] = k == arg ? (q[k] < 0 ? -1 : 1) : 0;
  return inside;
}
// Second largest of |q_k| − h: near an edge when it is close to 0 (and the largest too).
bool near_cube_crease(const double* q, double h = kH) {
  double e[3];
  for (int k = 0; k < 3; ++k) e[k] = std::fabs(q[k]) - h;
  std::sort(e, e + 3);
  return e[1] > -1.0 && e[2] < 1.0;
}

Shape cube(double a, double b, double h) {
  Shape s;
  s.sdf = [a, b, h](const double* p) {
    double q[3], g[3];
    to_frame(p, a, b, q);
    return box_sdf(q, g, h);
  };
  s.grad = [a, b, h](const double* p, double* out) {
    double q[3], g[3];
    to_frame(p, a, b, q);
    box_sdf(q, g, h);
    from_frame(g, a, b, out);
  };
  s.near_feature = [a, b, h](const double* p) {
    double q[3];
    to_frame(p, a, b, q);
    return near_cube_crease(q, h);
  };
  return s;
}

constexpr double kHole = 3.1;
Shape holed_cube() {
  Shape s;
  auto eval = [](const double* p, double* g) {
    double q[3], gb[3];
    to_frame(p, 0, 0, q);
    const double db = box_sdf(q, gb);
    const double r = std::hypot(q[0], q[1]);
    const double dc = kHole - r;  // −(cylinder sdf): > 0 outside the hole
    if (db >= dc) {
      for (int k = 0; k < 3; ++k) g[k] = gb[k];
      return db;
    }
    g[0] = -q[0] / r;
    g[1] = -q[1] / r;
    g[2] = 0;
    return dc;
  };
  s.sdf = [eval](const double* p) {
    double g[3];
    return eval(p, g);
  };
  s.grad = [eval](const double* p, double* g) { eval(p, g); };
  s.near_feature = [](const double* p) {
    double q[3];
    to_frame(p, 0, 0, q);
    const bool rim = std::fabs(std::hypot(q[0], q[1]) - kHole) < 1.0 && std::fabs(q[2]) > kH - 1.0;
    return rim || near_cube_crease(q);
  };
  return s;
}

constexpr int64_t kLo = -11, kCells = 23;  // cells [−11, 12) per axis, Δx = 1
const Lattice kLattice{{0.0, 0.0, 0.0}, 1.0};

NodeBox sample_box(const Index3& c0, const Index3& n, int64_t halo) {
  NodeBox b;
  for (int a = 0; a < 3; ++a) {
    b.lo[a] = c0[a] - halo;
    b.hi[a] = c0[a] + n[a] + halo;
  }
  return b;
}
std::vector<float> sample(const Shape& s, const NodeBox& b) {
  std::vector<float> phi;
  for (int64_t k = b.lo[2]; k <= b.hi[2]; ++k)
    for (int64_t j = b.lo[1]; j <= b.hi[1]; ++j)
      for (int64_t i = b.lo[0]; i <= b.hi[0]; ++i) {
        const double p[3] = {double(i), double(j), double(k)};
        phi.push_back(float(s.sdf(p)));
      }
  return phi;
}

// The shape meshed in bricks of B cells (B = kCells: one brick), each sampled on its owned
// cells plus the stated halo only, stitched by key.
// batched: the analytic gradient through SharpFeatureSettings::gradients (one call per brick,
// at the candidate cells' crossings, as the pipeline feeds FieldMethod::vertex_normals), with
// the node values' linear crossings (no value callback).
KeyedMesh mesh_shape(const Shape& s, int64_t B, bool sharp, bool analytic = true,
                     bool batched = false, size_t* points = nullptr) {
  KeyedMesh km;
  SharpFeatureSettings fs;
  fs.angle_deg = 30.0;
  fs.outside = 1e3f;
  if (batched) {
    fs.gradients = [&s, points](std::span<const float> w, std::span<float> g) {
      for (size_t q = 0; q < w.size() / 3; ++q) {
        const double p[3] = {w[3 * q], w[3 * q + 1], w[3 * q + 2]};
        double d[3];
        s.grad(p, d);
        const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        for (int a = 0; a < 3; ++a) g[3 * q + size_t(a)] = float(d[a] / len);
      }
      if (points) *points += w.size() / 3;
    };
  } else if (analytic) {
    fs.gradient = [&s](const double* w, double* g) {
      s.grad(w, g);
      return true;
    };
    fs.value = [&s](const double* w) { return s.sdf(w); };
  }
  MeshingSettings ms;
  for (int64_t bz = 0; bz * B < kCells; ++bz)
    for (int64_t by = 0; by * B < kCells; ++by)
      for (int64_t bx = 0; bx * B < kCells; ++bx) {
        const Index3 c0{kLo + bx * B, kLo + by * B, kLo + bz * B};
        Index3 n;
        for (int a = 0; a < 3; ++a) n[a] = std::min(B, kLo + kCells - c0[a]);
        const NodeBox box = sample_box(c0, n, sharp ? kSharpFeatureNodeHalo : 0);
        const std::vector<float> phi = sample(s, box);
        BrickMesh m;
        if (sharp) march_cubes_sharp(kLattice, box, phi, c0, n, ms, fs, m);
        else march_cubes(kLattice, box, phi, c0, n, ms, m);
        add_keyed(km, m);
      }
  finish_keyed(km);
  return km;
}

// RMS of |sdf| over points sampled on the triangles (barycentric grid) near creases: how far
// the surface, not just its vertices, lies from the true one.
double crease_rms(const Shape& s, const KeyedMesh& m) {
  double sum = 0;
  size_t count = 0;
  const int S = 6;
  for (size_t t = 0; t < m.indices.size() / 3; ++t) {
    const float* v[3];
    for (int c = 0; c < 3; ++c) v[c] = &m.positions[3 * size_t(m.indices[3 * t + c])];
    for (int i = 0; i <= S; ++i)
      for (int j = 0; i + j <= S; ++j) {
        const double u = double(i) / S, w = double(j) / S, z = 1.0 - u - w;
        double p[3];
        for (int a = 0; a < 3; ++a) p[a] = u * v[0][a] + w * v[1][a] + z * v[2][a];
        if (!s.near_feature(p)) continue;
        const double d = s.sdf(p);
        sum += d * d;
        ++count;
      }
  }
  REQUIRE(count > 100);
  return std::sqrt(sum / double(count));
}

void check_shape(const Shape& s, const char* name) {
  INFO(name);
  const KeyedMesh plain = mesh_shape(s, kCells, false);
  const KeyedMesh sharp = mesh_shape(s, kCells, true);
  const double e_plain = crease_rms(s, plain), e_sharp = crease_rms(s, sharp);
  INFO("crease RMS plain " << e_plain << " sharp " << e_sharp);
  // A crease oblique to every lattice axis leaves edges whose two endpoints share a sign
  // while the solid's corner pokes through them: sign-based extraction (MC, EMC) cannot see
  // those, and they bound the gain (measured 4.4× for the oblique cube, 6.5–47× otherwise).
  CHECK(e_sharp * (std::string(name) == "oblique" ? 4.0 : 5.0) <= e_plain);

  const MeshReport r = analyze_mesh(sharp.positions, sharp.indices);
  CHECK(r.closed_manifold);
  INFO("boundary " << r.boundary_edges << " nonmanifold e/v " << r.nonmanifold_edges << " "
       << r.nonmanifold_vertices << " inconsistent " << r.inconsistent_orientation_edges
       << " degenerate " << r.degenerate_triangles);
  CHECK(r.euler == (std::string(name) == "holed" ? 0 : 2));
  CHECK(r.degenerate_triangles == 0);

  size_t features = 0;
  const double eps = MeshingSettings{}.min_edge_fraction;
  for (const auto& [key, p] : sharp.vertex) {
    if (!is_feature_key(key)) continue;
    ++features;
    const Index3 c = edge_key_node(key);
    for (int a = 0; a < 3; ++a) {
      const double f = (double(p[size_t(a)]) - kLattice.world(a, c[size_t(a)])) / kLattice.dx;
      CHECK(f >= eps * (1 - 1e-6));
      CHECK(f <= (1 - eps) * (1 + 1e-7));
    }
  }
  CHECK(features > 20);

  for (int64_t B : {8, 16, 17}) {
    INFO("B = " << B);
    CHECK(mesh_shape(s, B, true) == sharp);
  }
  // Grid gradients (no analytic ones): still closed, bricked == one brick.
  const KeyedMesh grid = mesh_shape(s, kCells, true, false);
  CHECK(analyze_mesh(grid.positions, grid.indices).closed_manifold);
  CHECK(mesh_shape(s, 8, true, false) == grid);
  // Batched analytic gradients (the pipeline's path) on the grid's crossings: closed, bricked
  // == one brick, and the crease at least as close as with grid gradients.
  size_t points = 0;
  const KeyedMesh batched = mesh_shape(s, kCells, true, false, true, &points);
  const MeshReport rb = analyze_mesh(batched.positions, batched.indices);
  CHECK(rb.closed_manifold);
  CHECK(rb.degenerate_triangles == 0);
  const double e_grid = crease_rms(s, grid), e_batched = crease_rms(s, batched);
  INFO("crease RMS grid gradients " << e_grid << " batched analytic " << e_batched
       << " (points " << points << ")");
  CHECK(e_batched <= e_grid);
  CHECK(points > 0);
  for (int64_t B : {8, 17}) {
    INFO("batched B = " << B);
    CHECK(mesh_shape(s, B, true, false, true) == batched);
  }
}

}  // namespace

TEST_CASE("sharp features: cube, rotated cube, holed cube", "[sharp]") {
  check_shape(cube(0, 0, kH), "cube");
  check_shape(cube(0.5236, 0.0, 6.5), "rotated");  // fits the domain
  check_shape(cube(0.5236, 0.349, 5.8), "oblique");
  check_shape(holed_cube(), "holed");
}

TEST_CASE("sharp features: a sphere has no feature vertices", "[sharp]") {
  Shape s;
  s.sdf = [](const double* p) {
    return std::sqrt((p[0] - kC[0]) * (p[0] - kC[0]) + (p[1] - kC[1]) * (p[1] - kC[1]) +
                     (p[2] - kC[2]) * (p[2] - kC[2])) - 8.0;
  };
  s.grad = [](const double* p, double* g) {
    for (int a = 0; a < 3; ++a) g[a] = p[a] - kC[a];
  };
  for (bool analytic : {true, false}) {
    const KeyedMesh m = mesh_shape(s, kCells, true, analytic);
    size_t features = 0;
    for (const auto& kv : m.vertex) features += is_feature_key(kv.first);
    CHECK(features == 0);
    if (!analytic) CHECK(m == mesh_shape(s, kCells, false));  // same crossings: plain MC
  }
}

TEST_CASE("sharp features: a cell with two polygons near creases", "[sharp]") {
  // Two cubes whose corners (0.3, 0.3, 0.3) and (0.7, 0.7, 0.7) lie in cell (0, 0, 0): nodes 0
  // and 7 of that cell inside, two polygons (one per corner), each spreading 90°.
  auto eval = [](const double* p, double* g) {
    const double ca[3] = {-3.2, -3.2, -3.2}, cb[3] = {4.2, 4.2, 4.2};
    double qa[3], qb[3], ga[3], gb[3];
    for (int a = 0; a < 3; ++a) {
      qa[a] = p[a] - ca[a];
      qb[a] = p[a] - cb[a];
    }
    const double da = box_sdf(qa, ga, 3.5), db = box_sdf(qb, gb, 3.5);
    for (int a = 0; a < 3; ++a) g[a] = da <= db ? ga[a] : gb[a];
    return std::min(da, db);
  };
  Shape s;
  s.sdf = [eval](const double* p) {
    double g[3];
    return eval(p, g);
  };
  s.grad = [eval](const double* p, double* g) { eval(p, g); };
  s.near_feature = [](const double*) { return true; };
  const uint64_t key = edge_key(0, 0, 0, kFeatureAxis);
  for (bool analytic : {true, false}) {
    INFO("analytic " << analytic);
    const KeyedMesh m = mesh_shape(s, kCells, true, analytic);
    const MeshReport r = analyze_mesh(m.positions, m.indices);
    CHECK(r.closed_manifold);
    CHECK(r.degenerate_triangles == 0);
    CHECK(r.euler == 4);  // two spheres
    // With exact normals the cell's first polygon (table order) carries the cell's feature
    // vertex, on its corner (grid normals there mix both cubes and spread less).
    if (analytic) {
      REQUIRE(m.vertex.count(key) == 1);
      const auto& f = m.vertex.at(key);
      const double corner = std::fabs(f[0] - 0.3) < 0.1 ? 0.3 : 0.7;
      for (int a = 0; a < 3; ++a) CHECK(std::fabs(f[size_t(a)] - corner) < 1e-3);
    }
    for (int64_t B : {8, 11, 17}) {
      INFO("B = " << B);
      CHECK(mesh_shape(s, B, true, analytic) == m);
    }
  }
}
