// Yu & Turk anisotropic kernels (methods.md §9): the lattice interior matches isotropic SPH, a
// thin slab's smallest axis is its normal (clamped to σ1/k_r), a filament elongates by k_r, a
// single line and an isolated particle stay isotropic (k_n), the stretch clamp changes nothing
// where no particle reaches it, bricked == monolithic, and the per-frame halo is the largest
// kernel footprint (below the bound), bricked == monolithic with it.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <optional>
#include <random>

#include "engine/fields/anisotropic.h"
#include "engine/particle_bins.h"
#include "engine/pipeline/particle_pass.h"
#include "test_fields_harness.h"

using namespace surfstream;
using namespace surfstream::testing;

namespace {
std::unique_ptr<FieldMethod> aniso(double r, double K = 4.0, double max_stretch = 0.0) {
  FieldOptions o = field_options("anisotropic", r, K);
  o.aniso_max_stretch = max_stretch;
  return make_field(o);
}
const AnisotropicField& as_aniso(const FieldMethod& f) {
  return dynamic_cast<const AnisotropicField&>(f);
}
size_t nearest(const World& w, std::array<double, 3> c) {
  size_t best = 0;
  double bd = 1e30;
  for (size_t i = 0; i < w.p.size(); ++i) {
    const double d = std::pow(w.p[i][0] - c[0], 2) + std::pow(w.p[i][1] - c[1], 2) +
                     std::pow(w.p[i][2] - c[2], 2);
    if (d < bd) bd = d, best = i;
  }
  return best;
}
}  // namespace

TEST_CASE("anisotropic: halo is derived from the stretch bound", "[fields][anisotropic]") {
  const double r = 1.0;
  auto f = aniso(r);
  const auto& a = as_aniso(*f);
  // h = 2r, r_i = 4h = 8r, Σ̃max = κ = 1/0.15: reach = 2h κ + λ r_i (the kernel data's own
  // neighbourhood r_i is the per-particle pass's reach, not the brick halo's).
  CHECK(a.max_stretch_bound() == Approx(1.0 / 0.15));
  CHECK(a.pca_radius() == Approx(8.0));
  CHECK(f->halo().particle_reach == Approx(4.0 / 0.15 + 0.9 * 8.0));
  CHECK(f->particle_quantity()->reach() == Approx(8.0));
  auto g = aniso(r, 4.0, 1.5);
  CHECK(g->halo().particle_reach == Approx(4.0 * 1.5 + 0.9 * 8.0));
}

TEST_CASE("anisotropic: the lattice interior matches isotropic SPH", "[fields][anisotropic]") {
  const double r = 0.5, dp = 2 * r, dx = 0.5 * r;
  World w;
  for (int k = -6; k <= 6; ++k)
    for (int j = -6; j <= 6; ++j)
      for (int i = -6; i <= 6; ++i) w.p.push_back({i * dp, j * dp, k * dp});
  auto an = aniso(r);
  const AnisoParticle c = as_aniso(*an).particle(w.p, nearest(w, {0, 0, 0}));
  CHECK(c.anisotropic);
  CHECK(c.neighbors == 250);  // r_i = 4h = 4 spacings: lattice points with |v|² < 16
  for (double s : c.stretch) CHECK(std::abs(s - 1.0) < 0.05);  // Σ̃ ≈ I: G ≈ I/h
  auto sph = make_field(field_options("sph", r));
  NodeBox box{{-4, -4, -4}, {4, 4, 4}};
  std::vector<float> pa = evaluate_box(*an, w, dx, box), ps = evaluate_box(*sph, w, dx, box);
  double dev = 0;
  for (size_t t = 0; t < pa.size(); ++t)  // colours c = iso_c − φ
    dev = std::max(dev, double(std::abs((an->outside_value() - pa[t]) -
                                        (sph->outside_value() - ps[t]))));
  INFO("max |c_aniso − c_sph| = " << dev);
  CHECK(dev < 0.03);
}

TEST_CASE("anisotropic: a thin slab's smallest axis is its normal, clamped to σ1/k_r",
          "[fields][anisotropic]") {
  const double r = 0.5, dp = 2 * r;
  World w;
  for (int l = 0; l < 2; ++l)
    for (int j = -8; j <= 8; ++j)
      for (int i = -8; i <= 8; ++i) w.p.push_back({i * dp, j * dp, l * dp});
  auto an = aniso(r, 6.0);  // r_i = 6 spacings: a surface particle has N > N_ε
  const AnisoParticle c = as_aniso(*an).particle(w.p, nearest(w, {0, 0, 0}));
  REQUIRE(c.anisotropic);
  CHECK(std::abs(c.axes[8]) > 0.999);                      // third axis (smallest) ∥ z
  CHECK(c.sigma[2] < c.sigma[0] / 4.0);                    // below the clamp …
  CHECK(c.stretch[2] == Approx(c.stretch[0] / 4.0).epsilon(1e-12));  // … so clamped
  CHECK(c.stretch[1] == Approx(c.stretch[0]).epsilon(0.05));
}

TEST_CASE("anisotropic: a 3x3 filament elongates by k_r, a single line stays isotropic",
          "[fields][anisotropic]") {
  const double r = 0.5, dp = 2 * r;
  World fil, line;
  for (int k = -12; k <= 12; ++k) {
    line.p.push_back({0, 0, k * dp});
    for (int j = -1; j <= 1; ++j)
      for (int i = -1; i <= 1; ++i) fil.p.push_back({i * dp, j * dp, k * dp});
  }
  auto an = aniso(r);  // r_i = 4h = 4 spacings along the filament: N = 62 > N_ε = 25
  const AnisoParticle c = as_aniso(*an).particle(fil.p, nearest(fil, {0, 0, 0}));
  REQUIRE(c.anisotropic);
  CHECK(std::abs(c.axes[6]) > 0.999);  // major axis ∥ z
  CHECK(c.stretch[0] / c.stretch[1] == Approx(4.0).epsilon(1e-12));
  CHECK(c.stretch[0] / c.stretch[2] == Approx(4.0).epsilon(1e-12));

  auto an4 = aniso(r);
  const AnisoParticle l = as_aniso(*an4).particle(line.p, nearest(line, {0, 0, 0}));
  CHECK(l.neighbors < 25);
  CHECK_FALSE(l.anisotropic);
  for (double s : l.stretch) CHECK(s == 0.5);
}

TEST_CASE("anisotropic: an isolated particle has support 2h k_n = h and peaks at 1/k_n^3",
          "[fields][anisotropic]") {
  const double r = 1.0, dx = r / 4, h = 2 * r;
  auto an = aniso(r);
  World w;
  w.p.push_back({0, 0, 0});
  NodeBox box{{-12, -12, -12}, {12, 12, 12}};
  std::vector<float> phi = evaluate_box(*an, w, dx, box);
  const size_t centre = size_t((12 * 25 + 12) * 25 + 12);
  CHECK(an->outside_value() - phi[centre] == Approx(8.0));
  for (int64_t k = 0; k < 25; ++k)
    for (int64_t j = 0; j < 25; ++j)
      for (int64_t i = 0; i < 25; ++i) {
        const double d = dx * std::sqrt(double((i - 12) * (i - 12) + (j - 12) * (j - 12) +
                                               (k - 12) * (k - 12)));
        const float c = an->outside_value() - phi[size_t((k * 25 + j) * 25 + i)];
        if (d >= h * 1.0001) CHECK(c == 0.0f);
        if (d <= h * 0.99) CHECK(c > 0.0f);
      }
}

TEST_CASE("anisotropic: bricked output equals monolithic output bit for bit",
          "[fields][anisotropic][bricks]") {
  const double r = 0.05, dx = r;
  World w = bricks_scene(r, dx, 0.35, 13);
  for (double ms : {0.0, 1.5}) {
    auto field = aniso(r, 4.0, ms);
    INFO("max stretch " << ms);
    std::mt19937_64 rng(5);
    const std::array<double, 3> anchor{0.3711, -1.25, 5.1};
    KeyedMesh mono = reconstruct_field(w, *field, dx, 4096, anchor, 1);
    REQUIRE(mono.bricks_with_triangles == 1);
    REQUIRE(mono.triangles.size() > 1000);
    CHECK(analyze_mesh(mono.positions, mono.indices).closed_manifold);
    for (int b : {8, 16, 17}) {
      INFO("brick " << b);
      KeyedMesh br = reconstruct_field(w, *field, dx, b, anchor, 2);
      CHECK(br.bricks_with_triangles > 1);
      CHECK(br == mono);
    }
    if (ms == 0.0) {
      World sh = w;
      std::shuffle(sh.p.begin(), sh.p.end(), rng);
      CHECK(reconstruct_field(sh, *field, dx, 16, anchor, 1) == mono);
    } else {
      // The clamp is never reached in this scene: same mesh as without it.
      auto free_field = aniso(r, 4.0, 0.0);
      CHECK(reconstruct_field(w, *free_field, dx, 16, anchor, 2) == mono);
    }
  }
}

TEST_CASE("anisotropic: node values equal the brute-force sum over every particle",
          "[fields][anisotropic]") {
  // A jittered slab, a 5x5 filament leaving it (stretched supports reaching far) and stray
  // droplets; the node box sits off to one side, so whole tiles are skipped and stretched
  // kernels from beyond the box must still arrive.
  const double r = 0.05, dp = 2 * r, dx = 0.5 * r;
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  World w;
  for (int k = 0; k < 3; ++k)
    for (int j = -8; j <= 8; ++j)
      for (int i = -8; i <= 8; ++i)
        w.p.push_back({i * dp + 0.1 * r * u(rng), j * dp + 0.1 * r * u(rng), k * dp});
  for (int t = 0; t < 14; ++t)
    for (int a = -2; a <= 2; ++a)
      for (int b = -2; b <= 2; ++b) w.p.push_back({a * 0.5 * dp, b * 0.5 * dp, (3 + t) * dp});
  for (int i = 0; i < 6; ++i) w.p.push_back({2.0 + 0.3 * u(rng), 0.3 * u(rng), 0.5 + 0.3 * u(rng)});
  auto field = aniso(r);
  const AnisotropicField& an = as_aniso(*field);
  const NodeBox box{{-6, -10, 4}, {18, 14, 40}};
  const std::vector<float> phi = evaluate_box(*field, w, dx, box);
  const std::vector<AnisoParticle> kp = an.particles(w.p);
  auto P = [](double q) {
    if (q >= 1.0) return 0.0;
    return q <= 0.5 ? 6.0 * q * q * (q - 1.0) + 1.0 : 2.0 * (1.0 - q) * (1.0 - q) * (1.0 - q);
  };
  double worst = 0.0;
  size_t touched = 0;
  for (int64_t k = box.lo[2]; k <= box.hi[2]; ++k)
    for (int64_t j = box.lo[1]; j <= box.hi[1]; ++j)
      for (int64_t i = box.lo[0]; i <= box.hi[0]; ++i) {
        const double X[3] = {double(i) * dx, double(j) * dx, double(k) * dx};
        double c = 0.0;
        for (const AnisoParticle& a : kp) {
          double d[3], v[3] = {0, 0, 0};
          for (int t = 0; t < 3; ++t) d[t] = a.centre[size_t(t)] - X[t];
          for (int s = 0; s < 3; ++s)
            for (int t = 0; t < 3; ++t) v[s] += 0.5 * a.G[size_t(3 * s + t)] * d[t];
          const double q = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
          c += P(q) / (a.rho_hat * a.stretch[0] * a.stretch[1] * a.stretch[2]);
        }
        const size_t at = size_t(((k - box.lo[2]) * box.size(1) + (j - box.lo[1])) * box.size(0) +
                                 (i - box.lo[0]));
        const double got = double(field->outside_value()) - double(phi[at]);
        if (c > 0.0) ++touched;
        worst = std::max(worst, std::abs(got - c));
      }
  INFO("max |c − c_brute| = " << worst << " over " << touched << " touched nodes");
  CHECK(touched > 1000);
  CHECK(worst < 2e-4);
}

TEST_CASE("anisotropic: kernel data from the per-particle pass, bricked == monolithic",
          "[fields][anisotropic][bricks]") {
  const double r = 0.05, dx = r;
  World w = bricks_scene(r, dx, 0.35, 13);
  auto field = aniso(r);
  const AnisotropicField& an = as_aniso(*field);
  // The halo is the kernel's own reach: the PCA neighbourhood is the pass's.
  CHECK(field->halo().particle_reach == Approx(an.kernel_reach()));
  REQUIRE(field->particle_quantity() != nullptr);
  CHECK(field->particle_quantity()->reach() == Approx(an.pca_radius()));
  CHECK(field->particle_quantity()->channels() == kKernelChannels);
  const std::array<double, 3> anchor{0.3711, -1.25, 5.1};
  const KeyedMesh mono = reconstruct_field(w, *field, dx, 4096, anchor, 1);
  REQUIRE(mono.triangles.size() > 1000);
  CHECK(analyze_mesh(mono.positions, mono.indices).closed_manifold);
  for (int b : {8, 17}) {
    INFO("brick " << b);
    CHECK(reconstruct_field(w, *field, dx, b, anchor, 2) == mono);
  }
}

// Issue #4: the PCA radius was r_i = 2h, equal to our kernel's support (methods.md: r_i = 2h_m,
// twice theirs). A full neighbourhood then held only 26 (lattice) to ~34 neighbours: N_ε = 25
// made every surface particle and, with jitter, random interior ones "sparse" (k_n kernels),
// and the noisy ~30-sample covariances dug interior voids. Now r_i = 4h (268 neighbours at
// K = 4) and N_ε is scale-free, ⌊(3/32)·N_full⌋ = 25 at K = 4.
TEST_CASE("anisotropic: r_i is twice the kernel support and N_ε is scale-free",
          "[fields][anisotropic]") {
  const double r = 0.5;
  CHECK(as_aniso(*aniso(r, 4.0)).neighbor_threshold() == 25);  // N_full = 268.1
  CHECK(as_aniso(*aniso(r, 6.0)).neighbor_threshold() == 84);  // N_full = 904.8
  {
    FieldOptions o = field_options("anisotropic", r);
    o.aniso_neighbors = 7;
    CHECK(as_aniso(*make_field(o)).neighbor_threshold() == 7);  // explicit values are kept
  }
  // A jittered lattice ball (±0.3 r per axis, as scene:ball:N:jitter=0.3): no particle, not
  // even in the outer layer, falls back to the sparse kernel.
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  World w = from_scene_lattice(2 * r, 7 * 2 * r, {0, 0, 0});
  for (auto& p : w.p)
    for (double& c : p) c += 0.3 * r * u(rng);
  auto an = aniso(r);
  size_t sparse = 0, surface = 0;
  for (size_t i = 0; i < w.p.size(); ++i) {
    const AnisoParticle a = as_aniso(*an).particle(w.p, i);
    const double R = std::sqrt(w.p[i][0] * w.p[i][0] + w.p[i][1] * w.p[i][1] + w.p[i][2] * w.p[i][2]);
    surface += R > (7 - 1) * 2 * r;
    sparse += !a.anisotropic;
  }
  INFO(sparse << " sparse of " << w.p.size() << ", " << surface << " in the outer layer");
  CHECK(surface > 300);
  CHECK(sparse == 0);  // r_i = 2h: ~600 (the whole outer layer and part of the next)
}

namespace {
size_t mesh_components(const KeyedMesh& m) {
  std::vector<uint32_t> parent(m.positions.size() / 3);
  for (uint32_t v = 0; v < parent.size(); ++v) parent[v] = v;
  auto find = [&](uint32_t v) {
    while (parent[v] != v) v = parent[v] = parent[parent[v]];
    return v;
  };
  for (size_t t = 0; t + 2 < m.indices.size(); t += 3)
    for (int e = 1; e < 3; ++e) parent[find(m.indices[t + size_t(e)])] = find(m.indices[t]);
  size_t n = 0;
  for (uint32_t v = 0; v < parent.size(); ++v) n += find(v) == v;
  return n;
}
}  // namespace

TEST_CASE("anisotropic: a jittered ball is one smooth component", "[fields][anisotropic]") {
  // scene:ball:N:jitter=0.3 in miniature. With r_i = 2h (the bug) the noisy covariances dug
  // interior voids (extra components) and the sparse outer layer made the surface bumpy.
  const double r = 0.5, dx = 0.5 * r, R = 9 * 2 * r;
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  World w = from_scene_lattice(2 * r, R, {0.03, -0.02, 0.01});
  for (auto& p : w.p)
    for (double& c : p) c += 0.3 * r * u(rng);
  auto run = [&](double ri_over_h, size_t& comps) {
    AnisotropicSettings s;
    s.particle_radius = r;
    s.h = 2 * r;
    s.ri_over_h = ri_over_h;
    s.n_eps = 25;
    const AnisotropicField f(s);
    const KeyedMesh m = reconstruct_field(w, f, dx, 4096);
    comps = mesh_components(m);
    double mean = 0, var = 0;
    const size_t nv = m.positions.size() / 3;
    std::vector<double> rad(nv);
    for (size_t v = 0; v < nv; ++v) {
      const double x = m.positions[3 * v] - 0.03, y = m.positions[3 * v + 1] + 0.02,
                   z = m.positions[3 * v + 2] - 0.01;
      rad[v] = std::sqrt(x * x + y * y + z * z);
      mean += rad[v] / double(nv);
    }
    double outer_var = 0;
    size_t outer = 0;
    for (double q : rad)
      if (q > 0.5 * R) outer_var += (q - mean) * (q - mean), ++outer;
    (void)var;
    return std::sqrt(outer_var / double(std::max<size_t>(outer, 1))) / r;
  };
  size_t c_now = 0, c_old = 0;
  const double s_now = run(4.0, c_now), s_old = run(2.0, c_old);
  INFO("components " << c_now << " (r_i = 2h: " << c_old << "), outer radial spread / r "
                     << s_now << " (r_i = 2h: " << s_old << ")");
  CHECK(c_now == 1);
  CHECK(s_now < 0.5 * s_old);
}

// Issue #4: the bricks are gathered with the frame's own reach, the largest kernel box of any
// particle (max_a |x̄_a − x_a| + e_a), derived from the kernel records after the pass, instead of
// the worst-case bound 2h·Σ̃max + λ·r_i. It must cover every particle's footprint (recomputed
// here from the double kernel data), lie below the bound, and keep bricked == monolithic.
TEST_CASE("anisotropic: the per-frame halo is the largest kernel footprint, bricked == "
          "monolithic", "[fields][anisotropic][bricks]") {
  const double r = 0.05, dx = 0.5 * r;
  World w = bricks_scene(r, dx, 0.35, 13);
  // A 3×3 filament leaving the ball (stretched kernels reaching far) and a stray pair.
  for (int t = 0; t < 12; ++t)
    for (int a = -1; a <= 1; ++a)
      for (int b = -1; b <= 1; ++b) w.p.push_back({a * 2 * r, b * 2 * r, 0.4 + t * 2 * r});
  w.p.push_back({-0.7, 0.0, 0.0});
  w.p.push_back({-0.7, 0.05, 0.0});
  auto field = aniso(r);
  const AnisotropicField& an = as_aniso(*field);
  const double h = an.settings().h;
  double footprint = 0.0;
  const std::vector<AnisoParticle> all = an.particles(w.p);
  for (size_t i = 0; i < w.p.size(); ++i) {
    const AnisoParticle& a = all[i];
    for (int ax = 0; ax < 3; ++ax) {
      double s2 = 0.0;
      for (int k = 0; k < 3; ++k)
        s2 += std::pow(a.axes[size_t(3 * ax + k)] * a.stretch[size_t(k)], 2);
      footprint = std::max(footprint, std::abs(a.centre[size_t(ax)] - w.p[i][size_t(ax)]) +
                                          2.0 * h * std::sqrt(s2));
    }
  }
  const std::array<double, 3> anchor{0.3711, -1.25, 5.1};
  PipelineStats mono_stats;
  const KeyedMesh mono = reconstruct_field(w, *field, dx, 4096, anchor, 1, false, &mono_stats);
  REQUIRE(mono.triangles.size() > 1000);
  CHECK(analyze_mesh(mono.positions, mono.indices).closed_manifold);
  INFO("footprint " << footprint / r << " r, bound " << an.kernel_reach() / r << " r");
  // Positions are floats in the pass (lattice-relative), doubles here: equal to rounding.
  CHECK(mono_stats.particle_pass.node_reach >= footprint * (1 - 1e-5));
  CHECK(mono_stats.particle_pass.node_reach <= footprint * (1 + 2e-4));
  CHECK(mono_stats.particle_reach == mono_stats.particle_pass.node_reach);
  CHECK(footprint > 4.0 * r);                       // the filament's kernels are stretched
  CHECK(footprint < 0.5 * an.kernel_reach());       // far below the bound
  for (int b : {8, 16, 17}) {
    INFO("brick " << b);
    PipelineStats st;
    CHECK(reconstruct_field(w, *field, dx, b, anchor, 2, false, &st) == mono);
    CHECK(st.particle_reach == mono_stats.particle_reach);  // the same for every brick size
  }
  // Hooks that query the gathered particles keep it from narrowing below their radius.
  BrickStages stages;
  stages.field = field.get();
  BrickPlan plan;
  plan.halo = derive_halo(stages);
  ParticlePassStats pass;
  pass.node_reach = 3.0 * r;
  CHECK(frame_halo(plan, stages, pass).particle_reach == Approx(3.0 * r));
  stages.min_particle_reach = 5.0 * r;
  CHECK(frame_halo(plan, stages, pass).particle_reach == Approx(5.0 * r));
  stages.normals = NormalMode::sph;
  stages.normal_support = 4.0 * r;
  CHECK(frame_halo(plan, stages, pass).particle_reach == Approx(8.0 * r));
  pass.node_reach = -1.0;  // no bound from the pass: the method's
  CHECK(frame_halo(plan, stages, pass).particle_reach == plan.halo.particle_reach);
}

// The pass finds each target's neighbours from a superset shared by the targets of one group
// (AnisotropicKernels::compute). A target computed alone is a group of one, whose superset is
// its own neighbourhood (radius r_i + a hair), so the records of every particle computed in
// one call over all of them (groups of tens, cut by the scene's gaps and edges) must equal,
// bit for bit, those computed one target per call, in any order of the targets.
TEST_CASE("anisotropic: grouped neighbour search gives the per-target kernel records",
          "[fields][anisotropic]") {
  const double r = 0.05, dp = 2 * r;
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  LatticeParticles p;
  auto add = [&](double x, double y, double z) {
    p.x.push_back(float(x));
    p.y.push_back(float(y));
    p.z.push_back(float(z));
  };
  for (int k = 0; k < 9; ++k)  // a jittered block
    for (int j = 0; j < 12; ++j)
      for (int i = 0; i < 12; ++i)
        add(i * dp + 0.3 * dp * u(rng), j * dp + 0.3 * dp * u(rng), k * dp + 0.3 * dp * u(rng));
  for (int t = 0; t < 12; ++t) add(0.6, 0.6, 1.0 + t * 0.5 * dp);  // a line leaving it
  for (int i = 0; i < 40; ++i)  // droplets, some in pairs
    add(2.0 + 0.8 * u(rng), 0.6 + 0.8 * u(rng), 0.4 + 0.8 * u(rng));
  add(2.9, 0.1, 0.1);
  add(2.9, 0.1, 0.1);  // a duplicate
  Lattice lat;
  lat.dx = 0.5 * r;
  sort_global_order(lat, p);
  auto field = aniso(r);
  const ParticleQuantity& q = *field->particle_quantity();
  const size_t n = p.size(), ch = q.channels();
  std::vector<uint32_t> all(n);
  for (size_t i = 0; i < n; ++i) all[i] = uint32_t(i);
  std::vector<float> grouped(n * ch);
  q.compute(0, lat, p, all, grouped);
  // Reversed order, every third particle: other groups (other members, bounding boxes).
  std::vector<uint32_t> some;
  for (size_t i = n; i-- > 0;)
    if (i % 3 == 1) some.push_back(uint32_t(i));
  std::vector<float> subset(some.size() * ch);
  q.compute(0, lat, p, some, subset);
  size_t mismatched = 0, alone_checked = 0;
  for (size_t t = 0; t < some.size(); ++t)
    mismatched += std::memcmp(&subset[t * ch], &grouped[size_t(some[t]) * ch], ch * 4) != 0;
  for (size_t i = 0; i < n; i += 5) {
    std::vector<float> one(ch);
    const uint32_t target = uint32_t(i);
    q.compute(0, lat, p, std::span<const uint32_t>(&target, 1), one);
    mismatched += std::memcmp(one.data(), &grouped[i * ch], ch * 4) != 0;
    ++alone_checked;
  }
  INFO(mismatched << " records differ (" << some.size() << " in the subset, " << alone_checked
                  << " alone)");
  CHECK(mismatched == 0);
  CHECK(alone_checked > 250);
}

namespace {
// Mean and spread of the heights of a mesh's vertices above z0 inside |x|, |y| ≤ half.
std::pair<double, double> top_face(const KeyedMesh& m, double half, double z0) {
  double s = 0.0, s2 = 0.0;
  size_t n = 0;
  for (size_t v = 0; v < m.positions.size() / 3; ++v) {
    const double x = m.positions[3 * v], y = m.positions[3 * v + 1], z = m.positions[3 * v + 2];
    if (std::abs(x) > half || std::abs(y) > half || z < z0) continue;
    s += z, s2 += z * z, ++n;
  }
  const double mean = s / double(std::max<size_t>(n, 1));
  return {mean, std::sqrt(std::max(0.0, s2 / double(std::max<size_t>(n, 1)) - mean * mean))};
}
}  // namespace

// Issue #17: Yu & Turk's centre smoothing pulls a surface in by ≈ λ·0.26 r_i (≈ 2 r); the
// boundary compensation keeps a flat lattice's top layer in place, so its surface lies at the
// top layer + half a spacing, and the smoothing still flattens the jitter (the spread of the
// top face stays far below that of no centre smoothing, λ = 0).
TEST_CASE("anisotropic: a jittered slab's surface lies at its top layer + half a spacing",
          "[fields][anisotropic]") {
  const double r = 0.05, dp = 2 * r, dx = 0.5 * r;
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  World w;
  const int layers = 8;
  for (int k = 0; k < layers; ++k)
    for (int j = -12; j <= 12; ++j)
      for (int i = -12; i <= 12; ++i)
        w.p.push_back({(i + 0.2 * u(rng)) * dp, (j + 0.2 * u(rng)) * dp, (k + 0.2 * u(rng)) * dp});
  const double top = (layers - 1) * dp + r;  // the top layer + half a spacing
  auto run = [&](bool compensate, double lambda = 0.9) {
    FieldOptions o = field_options("anisotropic", r);
    o.aniso_compensate = compensate;
    o.aniso_lambda = lambda;
    const KeyedMesh m = reconstruct_field(w, *make_field(o), dx, 4096);
    CHECK(analyze_mesh(m.positions, m.indices).closed_manifold);
    return top_face(m, 5 * dp, 0.5 * layers * dp);
  };
  const auto [mean, spread] = run(true);
  const auto [mean_old, spread_old] = run(false);
  const auto [mean_raw, spread_raw] = run(true, 0.0);
  INFO("top face − (top layer + r): " << (mean - top) / r << " r (plain Yu & Turk "
       << (mean_old - top) / r << " r, λ = 0 " << (mean_raw - top) / r << " r); spread "
       << spread / r << " r (" << spread_old / r << " r, " << spread_raw / r << " r)");
  CHECK(std::abs(mean - top) <= 0.3 * r);
  CHECK(mean_old - top < -1.5 * r);  // what the compensation removes
  CHECK(spread < 0.5 * spread_raw);
}

// The same on a jittered lattice ball against the volume-equivalent sphere (radius
// ∛(3N/4π)·2r), one closed component; with --aniso-compensation-cap 1.15 nearer still.
TEST_CASE("anisotropic: a jittered ball keeps the volume-equivalent radius",
          "[fields][anisotropic]") {
  const double r = 0.05, dp = 2 * r, dx = 0.5 * r, R = 15 * dp;
  std::mt19937_64 rng(19);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  World w = from_scene_lattice(dp, R, {0.01, 0.02, -0.03});
  for (auto& p : w.p)
    for (double& c : p) c += 0.2 * dp * u(rng);
  const double RV = dp * std::cbrt(3.0 * double(w.p.size()) / (4.0 * M_PI));
  auto bias = [&](bool compensate, size_t& comps, double cap = 1.0,
                  std::optional<double> iso = std::nullopt) {
    FieldOptions o = field_options("anisotropic", r);
    o.aniso_compensate = compensate;
    o.aniso_compensation_cap = cap;
    o.iso = iso;
    const KeyedMesh m = reconstruct_field(w, *make_field(o), dx, 4096);
    comps = mesh_components(m);
    double s = 0.0;
    const size_t nv = m.positions.size() / 3;
    for (size_t v = 0; v < nv; ++v) {
      const double x = m.positions[3 * v] - 0.01, y = m.positions[3 * v + 1] - 0.02,
                   z = m.positions[3 * v + 2] + 0.03;
      s += std::sqrt(x * x + y * y + z * z);
    }
    return (s / double(nv) - RV) / r;
  };
  size_t c_new = 0, c_old = 0;
  const double b_new = bias(true, c_new), b_old = bias(false, c_old);
  INFO("bias " << b_new << " r (plain Yu & Turk " << b_old << " r), components " << c_new
       << " (" << c_old << "), " << w.p.size() << " particles");
  CHECK(std::abs(b_new) <= 0.4);
  CHECK(b_old < -1.5);
  CHECK(c_new == 1);
  // --aniso-compensation-cap: the cap at the flat lattice's shift f₀ keeps the curvature part
  // of the centre smoothing (the ball sits inside); 1.15 f₀ (iso 0.4) takes it back.
  size_t c_cap = 0;
  const double b_cap = bias(true, c_cap, 1.15, 0.4);
  INFO("cap 1.15, iso 0.4: bias " << b_cap << " r, components " << c_cap);
  CHECK(b_new < -0.2);
  CHECK(std::abs(b_cap) <= 0.15);
  CHECK(c_cap == 1);
  FieldOptions bad = field_options("anisotropic", r);
  bad.aniso_compensation_cap = 0.9;
  CHECK_THROWS(make_field(bad));
}
