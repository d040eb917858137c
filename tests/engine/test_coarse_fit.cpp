// The two-level smoother's coarse stage (coarse_fit.h, --coarse-fit): bricked == monolithic bit
// for bit at brick sizes 8, 16, 17 (few steps; fits at every block level) and 64, a spilled
// store == in memory, a jittered slab stays flat at its top layer + half a spacing, and combined
// with constrained smoothing every vertex stays in the envelope band (independent search).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <unistd.h>

#include "engine/mesh/coarse_fit.h"
#include "engine/mesh/constrained_smoothing.h"
#include "engine/mesh/mesh_smoothing.h"
#include "engine/pipeline/mesh_smoothing_pass.h"
#include "engine_helpers.h"
#include "io/record_spill_file.h"
#include "smoothed_run.h"
#include "../nearest_particle.h"
#include "../slab_top.h"

using namespace surfstream;
using namespace surfstream::testing;

namespace {

constexpr double kR = 0.01;  // particle radius; lattice spacing 2r, Δx = r/2

// ±a, uniform; std::mt19937_64's sequence is fixed by the standard.
double jitter_of(std::mt19937_64& g, double a) {
  return a * (2.0 * double(g() >> 11) / double(1ull << 53) - 1.0);
}

World box_lattice(int nx, int ny, int nz, double jitter) {
  World w;
  std::mt19937_64 g(17);
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        std::array<double, 3> p{2 * kR * i, 2 * kR * j, 2 * kR * k};
        for (double& x : p) x += jitter_of(g, jitter);
        w.p.push_back(p);
      }
  return w;
}

// The job's coarse settings (settings.cpp) at Δx = r/2, largest radius rho_r (in r).
CoarseFitSettings coarse(double rho_r) {
  CoarseFitSettings c;
  const double per_r = 2.0;  // lattice cells per r
  c.cell = int(kCoarseFitCell * per_r);
  c.rho_max = rho_r * per_r;
  c.rho_min = std::min(c.rho_max, kCoarseFitRhoMin * per_r);
  c.rho0 = std::min(c.rho_max, kCoarseFitRho0 * per_r);
  c.layer = kCoarseFitLayer * per_r;
  c.misfit_lo = kCoarseFitMisfitLo;
  c.misfit_hi = kCoarseFitMisfitHi;
  return c;
}

MeshSmoothingSettings chebyshev(int n, double rho_r) {
  MeshSmoothingSettings s;
  s.iterations = n;
  s.method = MeshSmoothingMethod::chebyshev;
  if (rho_r > 0) s.coarse = coarse(rho_r);
  return s;
}

MeshSmoothingSettings constrained(int n, MeshSmoothingMethod method, double rho_r) {
  MeshSmoothingSettings s = chebyshev(n, rho_r);
  s.method = method;
  s.envelope_inner = 0.5 * kR;
  s.envelope_outer = 2.0 * kR;
  if (method != MeshSmoothingMethod::taubin) s.lambda = kEnvelopeLambda;
  s.max_displacement_cells = kEnvelopeDisplacementCells;
  return s;
}

KeyedMesh run(const World& w, int brick, const MeshSmoothingSettings& s) {
  return smoothed_keyed(w, kR, brick, s);
}

void check_bricked(const World& w, const MeshSmoothingSettings& s, std::initializer_list<int> bs,
                   const KeyedMesh& ref) {
  for (int b : bs) {
    INFO("brick " << b);
    const KeyedMesh m = run(w, b, s);
    CHECK(m.vertex == ref.vertex);
    CHECK(m.triangles == ref.triangles);
  }
}

// The vertices out of the band r_in ≤ distance ≤ r_out (a relative hair of float rounding).
size_t out_of_band(const KeyedMesh& m, const World& w, const MeshSmoothingSettings& s) {
  NearestParticle np(w.p, 2 * kR);
  size_t outside = 0;
  for (size_t v = 0; v < m.positions.size() / 3; ++v) {
    const double d =
        np.distance({m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]});
    outside += d < s.envelope_inner * (1 - 1e-4) || d > s.envelope_outer * (1 + 1e-4);
  }
  return outside;
}

double slab_top(const World& w) {
  double top = 0;
  size_t n = 0;
  for (auto& p : w.p)
    if (p[2] > 5 * kR) top += p[2], ++n;
  return top / double(n);
}

}  // namespace

TEST_CASE("coarse fit: the per-brick sums add up to the whole mesh's, exactly", "[coarsefit]") {
  // Fixed point: the sums of two halves of a mesh are the sums of the whole, in any order.
  const World w = box_lattice(6, 6, 3, 0.3 * kR);
  const KeyedMesh m = run(w, 1 << 12, chebyshev(0, 0));
  BrickMesh all, a, b;
  all.positions = m.positions;
  for (size_t i = 0; i < m.positions.size() / 3; ++i) all.keys.push_back(i);
  all.triangles = m.indices;
  a = all, b = all;
  const size_t half = 3 * (m.indices.size() / 6);
  a.triangles.assign(m.indices.begin(), m.indices.begin() + long(half));
  b.triangles.assign(m.indices.begin() + long(half), m.indices.end());
  Lattice lat;
  lat.anchor = {-0.0371, 0.0113, -0.0052};
  lat.dx = 0.5 * kR;
  std::vector<CoarseCell> sa, sb, sall;
  coarse_cell_sums(lat, all, 4, sall);
  coarse_cell_sums(lat, a, 4, sa);
  coarse_cell_sums(lat, b, 4, sb);
  REQUIRE(sall.size() > 10);
  for (const CoarseCell& c : sall) {
    int64_t sum[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
    for (const auto* part : {&sb, &sa})
      for (const CoarseCell& d : *part)
        if (d.key == c.key)
          for (int i = 0; i < 9; ++i) sum[i] += d.m[i];
    for (int i = 0; i < 9; ++i) CHECK(sum[i] == c.m[i]);
  }
}

TEST_CASE("coarse fit: bricked == monolithic on a jittered slab and ball", "[coarsefit]") {
  // The slab is flat: its fits run at the largest radius (block levels 1 and 2); the ball's are
  // curvature-limited (level 0); a lone particle beside it keeps one closed droplet.
  World slab = box_lattice(24, 24, 4, 0.3 * kR);
  World ball = from_scene_lattice(2 * kR, 0.09, {0.0, 0.0, 0.0});
  {
    std::mt19937_64 g(17);
    for (auto& p : ball.p)
      for (double& x : p) x += jitter_of(g, 0.4 * kR);
    ball.p.push_back({-0.16, 0.0, 0.03});
  }
  for (double rho : {16.0, 32.0}) {
    INFO("rho " << rho << " r");
    const MeshSmoothingSettings s = chebyshev(4, rho);
    const KeyedMesh ref = run(slab, 1 << 12, s);
    CHECK(ref.vertex != run(slab, 1 << 12, chebyshev(4, 0)).vertex);  // the stage does move it
    check_bricked(slab, s, {8, 17}, ref);
  }
  const MeshSmoothingSettings s = chebyshev(4, 32);
  const KeyedMesh ref = run(ball, 1 << 12, s);
  const MeshReport rep = analyze_mesh(ref.positions, ref.indices);
  CHECK(rep.closed_manifold);
  CHECK(rep.components == 2);
  check_bricked(ball, s, {8, 16, 17}, ref);
  const MeshSmoothingSettings s24 = chebyshev(24, 32);
  check_bricked(ball, s24, {64}, run(ball, 1 << 12, s24));
}

TEST_CASE("coarse fit: a spilled raw mesh store gives the in-memory output bit for bit",
          "[coarsefit]") {
  World w = from_scene_lattice(2 * kR, 0.09, {0.0, 0.0, 0.0});
  const MeshSmoothingSettings s = chebyshev(4, 32);
  SmoothedRunStats all;
  const KeyedMesh ref = smoothed_keyed(w, kR, 8, s);
  const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                    ("surfstream_coarsespill_" + std::to_string(getpid()));
  {
    RecordSpillFile spill(dir, 1 << 16);
    const KeyedMesh m = smoothed_keyed(w, kR, 8, s, nullptr, 0, &spill, &all);
    CHECK(all.store_spilled_records > 0);
    CHECK(m.vertex == ref.vertex);
    CHECK(m.triangles == ref.triangles);
  }
  CHECK(!std::filesystem::exists(dir));
}

TEST_CASE("coarse fit: a jittered slab stays flat at its top layer + half a spacing",
          "[coarsefit]") {
  const World w = box_lattice(24, 24, 4, 0.3 * kR);
  const double top = slab_top(w);
  auto stats = [&](const KeyedMesh& k) { return slab_top_stats(k.positions, top, kR); };
  const auto [raw_mean, raw_std] = stats(run(w, 1 << 12, chebyshev(0, 0)));
  const auto [base_mean, base_std] = stats(run(w, 1 << 12, chebyshev(24, 0)));
  const auto [mean, std] = stats(run(w, 1 << 12, chebyshev(24, 32)));
  INFO("raw " << raw_mean << " / " << raw_std << " r; chebyshev24 " << base_mean << " / "
              << base_std << " r; + coarse fit " << mean << " / " << std << " r");
  CHECK(std::abs(mean) <= 0.15);
  CHECK(std <= base_std);
  CHECK(std < 0.6 * raw_std);
}

TEST_CASE("coarse fit: with constrained smoothing every vertex stays in the envelope band",
          "[coarsefit][constrained]") {
  World w = from_scene_lattice(2 * kR, 0.09, {0.0, 0.0, 0.0});
  {
    std::mt19937_64 g(17);
    for (auto& p : w.p)
      for (double& x : p) x += jitter_of(g, 0.6 * kR);
  }
  // The Laplacian form projects every step: no vertex out of the band (at 12 steps one vertex,
  // 0.28 r inside r_in raw, ends 0.002 r short of it; the projection is 4 rounds per step).
  const MeshSmoothingSettings lap = constrained(25, MeshSmoothingMethod::laplacian, 32);
  const KeyedMesh m = run(w, 1 << 12, lap);
  CHECK(analyze_mesh(m.positions, m.indices).closed_manifold);
  CHECK(out_of_band(m, w, lap) == 0);
  check_bricked(w, lap, {16}, m);
  // Chebyshev projects after its last step, a vertex it cannot bring in going back to raw: no
  // more out of the band than marching cubes left there.
  const MeshSmoothingSettings cheb = constrained(24, MeshSmoothingMethod::chebyshev, 32);
  const KeyedMesh c = run(w, 1 << 12, cheb);
  const size_t raw_out = out_of_band(run(w, 1 << 12, chebyshev(0, 0)), w, cheb);
  const size_t out = out_of_band(c, w, cheb);
  INFO("out of the band: raw " << raw_out << ", smoothed " << out);
  CHECK(out <= raw_out);
}

TEST_CASE("coarse fit: where a sphere does not fit (a box's edges) the vertices stay nearer raw",
          "[coarsefit]") {
  // The misfit weight holds back the offset and the fine steps at the edges and corners of a
  // jittered box; its faces are still smoothed; bricked == monolithic with the weights.
  const World w = box_lattice(12, 12, 12, 0.3 * kR);
  const KeyedMesh raw = run(w, 1 << 12, chebyshev(0, 0));
  MeshSmoothingSettings on = chebyshev(24, 32), off = on;
  off.coarse.misfit_lo = off.coarse.misfit_hi = 0.0;
  const KeyedMesh a = run(w, 1 << 12, on), b = run(w, 1 << 12, off);
  REQUIRE(a.triangles == raw.triangles);  // the same vertices, in key order
  REQUIRE(b.triangles == raw.triangles);
  double lo[3] = {1e9, 1e9, 1e9}, hi[3] = {-1e9, -1e9, -1e9};
  const size_t nv = raw.positions.size() / 3;
  for (size_t v = 0; v < nv; ++v)
    for (int c = 0; c < 3; ++c) {
      lo[c] = std::min(lo[c], double(raw.positions[3 * v + c]));
      hi[c] = std::max(hi[c], double(raw.positions[3 * v + c]));
    }
  // Mean displacement from raw of the vertices within 2 r of two faces (edges) and of none
  // (faces' interiors, 4 r in).
  double edge[2] = {0, 0}, face[2] = {0, 0};
  size_t ne = 0, nf = 0;
  for (size_t v = 0; v < nv; ++v) {
    int near = 0, inner = 0;
    for (int c = 0; c < 3; ++c) {
      const double x = raw.positions[3 * v + c];
      near += std::min(x - lo[c], hi[c] - x) < 2 * kR;
      inner += std::min(x - lo[c], hi[c] - x) > 4 * kR;
    }
    if (near < 2 && inner < 2) continue;
    const KeyedMesh* m[2] = {&a, &b};
    for (int i = 0; i < 2; ++i) {
      double d2 = 0;
      for (int c = 0; c < 3; ++c) {
        const double d = double(m[i]->positions[3 * v + c]) - raw.positions[3 * v + c];
        d2 += d * d;
      }
      (near >= 2 ? edge : face)[i] += std::sqrt(d2);
    }
    ++(near >= 2 ? ne : nf);
  }
  REQUIRE(ne > 100);
  REQUIRE(nf > 100);
  INFO("edges: " << edge[0] / ne / kR << " r with the weight, " << edge[1] / ne / kR
                 << " r without; faces " << face[0] / nf / kR << " / " << face[1] / nf / kR);
  CHECK(edge[0] < 0.5 * edge[1]);
  CHECK(face[0] > 0.5 * face[1]);
  check_bricked(w, on, {8, 17}, a);
}
