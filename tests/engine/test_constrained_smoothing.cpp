// Constrained smoothing (constrained_smoothing.h): every output vertex stays in the envelope
// band (checked against the particles by an independent grid search in this file), a jittered
// slab comes out flat at its top layer + half a spacing, features survive (a lone particle, a
// one-layer sheet, a gap, a torus), and bricked == monolithic bit for bit through both passes.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <map>
#include <unordered_map>

#include "engine/error.h"
#include "engine/fields/solenthaler.h"
#include "engine/mesh/constrained_smoothing.h"
#include "engine/mesh/mesh_smoothing.h"
#include "engine/pipeline/mesh_smoothing_pass.h"
#include "engine_helpers.h"
#include "smoothed_run.h"
#include "../nearest_particle.h"
#include "../slab_top.h"

using namespace surfstream;
using namespace surfstream::testing;

namespace {

constexpr double kR = 0.01;  // particle radius; lattice spacing 2r, Δx = r/2

struct Lcg {
  uint64_t s = 0x2545F4914F6CDD1Dull;
  double next(double a) {
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    return a * (2.0 * double(s >> 11) / double(1ull << 53) - 1.0);
  }
};

void jitter(World& w, double amount) {
  Lcg g;
  for (auto& p : w.p)
    for (double& x : p) x += g.next(amount);
}

MeshSmoothingSettings constrained(int iterations) {
  MeshSmoothingSettings s;
  s.iterations = iterations;
  s.method = MeshSmoothingMethod::laplacian;
  s.envelope_inner = 0.5 * kR;
  s.envelope_outer = 2.0 * kR;
  s.lambda = kEnvelopeLambda;
  s.max_displacement_cells = kEnvelopeDisplacementCells;
  return s;
}

// The twiced Chebyshev low-pass (mesh_smoothing.h, chebyshev) between the same envelopes.
MeshSmoothingSettings chebyshev(int iterations) {
  MeshSmoothingSettings s = constrained(iterations);
  s.method = MeshSmoothingMethod::chebyshev;
  return s;
}

// Both passes in core (smoothed_run.h), with zb05 or ssp07 (support 4 r).
KeyedMesh run_constrained(const World& w, int brick, const MeshSmoothingSettings& s,
                          bool ssp07 = false) {
  SolenthalerSettings ss;
  ss.particle_radius = kR;
  ss.support_radius = 4 * kR;
  SolenthalerField solenthaler(ss);
  return smoothed_keyed(w, kR, brick, s, nullptr, UINT64_MAX, nullptr, nullptr, NormalMode::none,
                        ssp07 ? &solenthaler : nullptr);
}

// Every vertex at least r_in from every particle and at most r_out from the nearest (a relative
// hair of float rounding allowed); returns the smallest and largest distance.
std::pair<double, double> require_in_band(const KeyedMesh& m, const World& w,
                                          const MeshSmoothingSettings& s) {
  NearestParticle np(w.p, 2 * kR);  // tests/nearest_particle.h
  double dmin = INFINITY, dmax = 0;
  size_t outside = 0;
  for (size_t v = 0; v < m.positions.size() / 3; ++v) {
    const double d = np.distance(
        {m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]});
    dmin = std::min(dmin, d);
    dmax = std::max(dmax, d);
    outside += d < s.envelope_inner * (1 - 1e-4) || d > s.envelope_outer * (1 + 1e-4);
  }
  INFO("nearest-particle distance in [" << dmin / kR << ", " << dmax / kR << "] r");
  CHECK(outside == 0);
  return {dmin, dmax};
}

// The vertices out of the band (same test and tolerance as require_in_band).
size_t out_of_band(const KeyedMesh& m, const World& w, const MeshSmoothingSettings& s) {
  NearestParticle np(w.p, 2 * kR);
  size_t outside = 0;
  for (size_t v = 0; v < m.positions.size() / 3; ++v) {
    const double d = np.distance(
        {m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]});
    outside += d < s.envelope_inner * (1 - 1e-4) || d > s.envelope_outer * (1 + 1e-4);
  }
  return outside;
}

World lattice_box(int nx, int ny, int nz, std::array<double, 3> o) {
  World w;
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i)
        w.p.push_back({o[0] + 2 * kR * i, o[1] + 2 * kR * j, o[2] + 2 * kR * k});
  return w;
}

// 24 × 24 × 4 particles, jitter ±0.3 r (the quality bench's); top = the top layer's mean height.
World jittered_slab(double& top) {
  World w = lattice_box(24, 24, 4, {0, 0, 0});
  jitter(w, 0.3 * kR);
  top = 0;
  size_t n_top = 0;
  for (auto& p : w.p)
    if (p[2] > 5 * kR) top += p[2], ++n_top;
  top /= double(n_top);
  return w;
}

// A jittered lattice ball (radius 0.09) and a lone particle beside it (its own closed droplet).
World jittered_ball_and_droplet() {
  World w = from_scene_lattice(2 * kR, 0.09, {0.0, 0.0, 0.0});
  jitter(w, 0.6 * kR);
  w.p.push_back({-0.16, 0.0, 0.03});
  return w;
}

// Bricked runs equal the monolithic `ref` bit for bit.
void check_bricked(const World& w, const MeshSmoothingSettings& s, const std::vector<int>& bricks,
                   const KeyedMesh& ref) {
  for (int b : bricks) {
    INFO("brick " << b);
    const KeyedMesh m = run_constrained(w, b, s);
    CHECK(m.vertex == ref.vertex);
    CHECK(m.triangles == ref.triangles);
  }
}

}  // namespace

TEST_CASE("constrained smoothing: a jittered slab is flat at its top layer + half a spacing",
          "[constrained]") {
  // 24 × 24 × 4 particles, jitter ±0.3 r (the quality bench's); top layer nominally at z = 6r.
  double top = 0;
  const World w = jittered_slab(top);
  const KeyedMesh raw = run_constrained(w, 1 << 12, constrained(0));
  const KeyedMesh m25 = run_constrained(w, 1 << 12, constrained(25));
  // Flat to 0.05 r takes ~100 steps (the bumps' wavelength is the kernel's, ~4 r: a diffusion
  // length of sqrt(λN) edges; docs/methods.md).
  const MeshSmoothingSettings s = constrained(100);
  const KeyedMesh m = run_constrained(w, 1 << 12, s);
  CHECK(analyze_mesh(m.positions, m.indices).closed_manifold);
  require_in_band(m, w, s);
  auto stats = [&](const KeyedMesh& k) { return testing::slab_top_stats(k.positions, top, kR); };
  const auto [raw_mean, raw_std] = stats(raw);
  const auto [mean25, std25] = stats(m25);
  const auto [mean, std] = stats(m);
  INFO("raw: mean " << raw_mean << " r, std " << raw_std << " r; 25 steps: mean " << mean25
                    << " r, std " << std25 << " r; 100 steps: mean " << mean << " r, std " << std
                    << " r");
  CHECK(std <= 0.05);
  CHECK(std::abs(mean) <= 0.15);
  CHECK(std25 < 0.7 * raw_std);
  CHECK(std::abs(mean25 - raw_mean) < 0.01);  // the flat surface neither sinks nor rises
}

TEST_CASE("constrained smoothing: a single particle gives one closed sphere inside the band",
          "[constrained]") {
  World w;
  w.p.push_back({0.0013, -0.0021, 0.0007});
  const MeshSmoothingSettings s = constrained(25);
  const KeyedMesh m = run_constrained(w, 1 << 12, s);
  const MeshReport rep = analyze_mesh(m.positions, m.indices);
  CHECK(rep.closed_manifold);
  CHECK(rep.components == 1);
  CHECK(rep.euler == 2);
  require_in_band(m, w, s);
}

TEST_CASE("constrained smoothing: a jittered ball stays in the band, bricked == monolithic",
          "[constrained]") {
  const World w = jittered_ball_and_droplet();
  for (int n : {3, 25}) {
    INFO("iterations " << n);
    const MeshSmoothingSettings s = constrained(n);
    const KeyedMesh ref = run_constrained(w, 1 << 12, s);
    const MeshReport rep = analyze_mesh(ref.positions, ref.indices);
    CHECK(rep.closed_manifold);
    CHECK(rep.components == 2);
    require_in_band(ref, w, s);
    check_bricked(w, s, n == 3 ? std::vector<int>{8, 16, 17} : std::vector<int>{64}, ref);
  }
}

TEST_CASE("constrained smoothing: a one-layer sheet stays closed, a gap stays two components, "
          "a torus keeps genus 1",
          "[constrained]") {
  const MeshSmoothingSettings s = constrained(25);
  {
    World sheet = lattice_box(16, 16, 1, {0, 0, 0});
    jitter(sheet, 0.2 * kR);
    const KeyedMesh m = run_constrained(sheet, 1 << 12, s);
    const MeshReport rep = analyze_mesh(m.positions, m.indices);
    CHECK(rep.closed_manifold);
    CHECK(rep.components == 1);
    CHECK(rep.euler == 2);
    require_in_band(m, sheet, s);
  }
  {
    // Two 3-layer slabs whose facing layers lie 6 r apart (the outer envelopes leave 2 r).
    // ssp07: zb05 puts a spurious sheet into such a gap (methods.md §1), 3 r from every
    // particle, which no smoothing inside a displacement box can bring into the band.
    World gap = lattice_box(12, 12, 3, {0, 0, 0});
    World upper = lattice_box(12, 12, 3, {0, 0, 10 * kR});
    gap.p.insert(gap.p.end(), upper.p.begin(), upper.p.end());
    const KeyedMesh m = run_constrained(gap, 1 << 12, s, true);
    const MeshReport rep = analyze_mesh(m.positions, m.indices);
    CHECK(rep.closed_manifold);
    CHECK(rep.components == 2);
    // Not bridged: nothing of the surface within 1 r of the gap's mid-plane z = 7 r.
    size_t in_gap = 0;
    for (size_t v = 0; v < m.positions.size() / 3; ++v)
      in_gap += std::abs(m.positions[3 * v + 2] - 7 * kR) < kR;
    CHECK(in_gap == 0);
    require_in_band(m, gap, s);
  }
  {
    World torus;
    const double a = 10 * kR, b = 4 * kR;
    for (int k = -8; k <= 8; ++k)
      for (int j = -4; j <= 4; ++j)
        for (int i = -8; i <= 8; ++i) {
          const double x = 2 * kR * i, y = 2 * kR * j, z = 2 * kR * k;
          const double q = std::hypot(x, z) - a;
          if (q * q + y * y <= b * b) torus.p.push_back({x, y, z});
        }
    jitter(torus, 0.3 * kR);
    const KeyedMesh m = run_constrained(torus, 1 << 12, s);
    const MeshReport rep = analyze_mesh(m.positions, m.indices);
    CHECK(rep.closed_manifold);
    CHECK(rep.components == 1);
    CHECK(rep.euler == 0);
    require_in_band(m, torus, s);
  }
}

TEST_CASE("constrained smoothing: settings without particles are an error", "[constrained]") {
  // The pass needs the particles: smooth_one_brick without a source refuses instead of
  // smoothing unconstrained.
  World w = from_scene_lattice(2 * kR, 0.03, {0.0, 0.0, 0.0});
  BrickPlan plan;
  plan.lattice.dx = 0.5 * kR;
  plan.brick_cells = 16;
  ZhuBridsonField field({kR, 4 * kR, 0.0});
  BrickStages stages;
  stages.field = &field;
  plan.halo = derive_halo(stages);
  InCoreBins bins(plan, to_lattice(w, plan.lattice));
  RawMeshStore store(plan.lattice, bins.bricks().size());
  for (size_t i = 0; i < bins.bricks().size(); ++i) {
    LatticeParticles g;
    bins.gather(i, g);
    BrickMesh mesh;
    mesh_one_brick(plan, stages, g, bins.bricks()[i], mesh);
    store.put(i, mesh, {});
  }
  const Quantization q = make_quantization(plan.lattice, {-1, -1, -1}, {1, 1, 1});
  size_t some = 0;
  while (some < bins.bricks().size() && store.empty(some)) ++some;
  REQUIRE(some < bins.bricks().size());
  BrickMesh out;
  CHECK_THROWS_AS(
      smooth_one_brick(plan, constrained(3), q, bins.bricks(), store, some, out), Error);
  CHECK_NOTHROW(
      smooth_one_brick(plan, constrained(3), q, bins.bricks(), store, some, out, nullptr, &bins));
  CHECK(out.vertex_count() > 0);
}

TEST_CASE("constrained chebyshev: a jittered slab's top stays at its top layer + half a spacing",
          "[constrained][chebyshev]") {
  // The slab of the Laplacian case above. Known limit (docs/methods.md): the twiced pass reaches
  // ~N/2 rings and 2x − p(x) carries the rims' rounding into the top, so it is NOT flat to
  // 0.05 r (std 0.124 → 0.141 r at 48 steps); its mean lies at the top layer + half a spacing.
  double top = 0;
  const World w = jittered_slab(top);
  auto stats = [&](const KeyedMesh& k) { return testing::slab_top_stats(k.positions, top, kR); };
  const MeshSmoothingSettings s = chebyshev(48);
  const KeyedMesh m = run_constrained(w, 1 << 12, s);
  CHECK(analyze_mesh(m.positions, m.indices).closed_manifold);
  const auto [raw_mean, raw_std] = stats(run_constrained(w, 1 << 12, chebyshev(0)));
  const auto [mean, std] = stats(m);
  INFO("raw: mean " << raw_mean << " r, std " << raw_std << " r; 48 steps: mean " << mean
                    << " r, std " << std << " r");
  CHECK(std::abs(mean) <= 0.15);
  CHECK(std::abs(mean) < std::abs(raw_mean));
}

TEST_CASE("constrained chebyshev: a single particle stays one closed droplet of its raw size",
          "[constrained][chebyshev]") {
  World w;
  w.p.push_back({0.0013, -0.0021, 0.0007});
  const MeshSmoothingSettings s = chebyshev(48);
  const KeyedMesh raw = run_constrained(w, 1 << 12, chebyshev(0));
  const KeyedMesh m = run_constrained(w, 1 << 12, s);
  const MeshReport rep = analyze_mesh(m.positions, m.indices);
  CHECK(rep.closed_manifold);
  CHECK(rep.components == 1);
  CHECK(rep.euler == 2);
  const auto [dmin, dmax] = require_in_band(m, w, s);
  // The Laplacian flow shrinks a droplet onto the inner envelope; the neighbour-count weight
  // keeps this one where marching cubes put it (~0.94 r).
  const auto [rmin, rmax] = require_in_band(raw, w, s);
  CHECK(dmin >= 0.99 * rmin);
  CHECK(dmax <= 1.01 * rmax);
}

TEST_CASE("constrained chebyshev: a jittered ball stays in the band, bricked == monolithic",
          "[constrained][chebyshev]") {
  const World w = jittered_ball_and_droplet();
  for (int n : {4, 48}) {
    INFO("iterations " << n);
    const MeshSmoothingSettings s = chebyshev(n);
    const KeyedMesh ref = run_constrained(w, 1 << 12, s);
    const MeshReport rep = analyze_mesh(ref.positions, ref.indices);
    CHECK(rep.closed_manifold);
    CHECK(rep.components == 2);
    // One projection after the last step, within the displacement box, a vertex it cannot bring
    // in going back to its raw position: no more vertices out of the band than marching cubes
    // left there (the Laplacian form brings them all in over its steps).
    const size_t raw_out = out_of_band(run_constrained(w, 1 << 12, chebyshev(0)), w, s);
    const size_t out = out_of_band(ref, w, s);
    INFO("out of the band: raw " << raw_out << ", smoothed " << out);
    CHECK(out <= raw_out);
    check_bricked(w, s, n == 4 ? std::vector<int>{8, 16, 17} : std::vector<int>{64}, ref);
  }
}
