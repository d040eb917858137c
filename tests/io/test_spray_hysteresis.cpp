// Spray hysteresis by id: particles whose raw class follows given patterns (attached to a slab
// or isolated above it, frame by frame) change class only after the other class held K frames:
// every class run after the first lasts at least K frames, the classes equal a direct model of
// the rule, and the history's bytes round-trip.
#include <catch2/catch.hpp>

#include <map>
#include <random>

#include "engine/error.h"
#include "engine/particle_bins.h"
#include "engine/spray_hysteresis.h"

using namespace surfstream;

namespace {

BrickPlan plan() { return BrickPlan{.lattice = {{0, 0, 0}, 0.5}, .brick_cells = 8, .halo = {0, 4.0}}; }

/// A 20 × 20 slab (ids 1000+) and particle k (id k) at x = 5k + 1, either just above the slab
/// (linked: fluid) or 20 above it (alone: spray).
LatticeParticles frame(const std::vector<bool>& isolated) {
  LatticeParticles p;
  int64_t id = 1000;
  for (int i = 0; i < 20; ++i)
    for (int k = 0; k < 20; ++k) {
      p.x.push_back(float(2 * i));
      p.y.push_back(0.f);
      p.z.push_back(float(2 * k));
      p.id.push_back(id++);
    }
  for (size_t k = 0; k < isolated.size(); ++k) {
    p.x.push_back(float(5 * k + 1));
    p.y.push_back(isolated[k] ? 20.f : 2.f);
    p.z.push_back(5.f);
    p.id.push_back(int64_t(k));
  }
  return p;
}

}  // namespace

TEST_CASE("spray hysteresis: a class changes only after the other held K frames", "[spray]") {
  constexpr size_t kParticles = 9, kFrames = 24;
  std::mt19937 rng(11);
  // Raw patterns: alternating, pairs, triples, random.
  std::vector<std::vector<bool>> raw(kFrames, std::vector<bool>(kParticles));
  for (size_t f = 0; f < kFrames; ++f)
    for (size_t k = 0; k < kParticles; ++k)
      raw[f][k] = k < 3 ? (f / (k + 1)) % 2 == 1 : (rng() % 3 == 0);
  SpraySettings st;
  st.link_distance = 4;
  st.min_cluster = 8;
  for (uint32_t K : {1u, 2u, 3u}) {
    INFO("K = " << K);
    SprayHistory h;
    std::vector<std::vector<bool>> cls(kFrames, std::vector<bool>(kParticles));
    std::vector<int> model_class(kParticles), model_run(kParticles, 0);
    for (size_t f = 0; f < kFrames; ++f) {
      InCoreBins bins(plan(), frame(raw[f]));
      SprayClassification c = classify_spray(bins, st);
      REQUIRE(c.spray_particles == size_t(std::count(raw[f].begin(), raw[f].end(), true)));
      if (f == 5) h = decode_spray_history(encode_spray_history(h));  // as a resume would
      apply_spray_hysteresis(bins, c, K, h);
      for (size_t i = 0; i < bins.bin_keys().size(); ++i) {
        BinHold hold;
        const ParticleSpan s = bins.bin(i, hold);
        for (uint32_t k : c.spray[i]) {
          REQUIRE(s.id[k] < int64_t(kParticles));  // the slab is never spray
          cls[f][size_t(s.id[k])] = true;
        }
      }
      // The rule, directly: the first frame takes the raw class.
      for (size_t k = 0; k < kParticles; ++k) {
        if (f == 0) {
          model_class[k] = raw[f][k];
        } else if (int(raw[f][k]) != model_class[k]) {
          if (++model_run[k] >= int(K)) model_class[k] = raw[f][k], model_run[k] = 0;
        } else {
          model_run[k] = 0;
        }
        CHECK(cls[f][k] == bool(model_class[k]));
      }
    }
    // Every class run after the first lasts at least K frames (the last may be cut short).
    for (size_t k = 0; k < kParticles; ++k) {
      size_t start = 0;
      bool first = true;
      for (size_t f = 1; f <= kFrames; ++f)
        if (f == kFrames || cls[f][k] != cls[f - 1][k]) {
          if (!first && f < kFrames) CHECK(f - start >= K);
          first = false;
          start = f;
        }
    }
    if (K == 2)  // particle 0 alternates every frame: with K = 2 it never changes class
      for (size_t f = 0; f < kFrames; ++f) CHECK(cls[f][0] == cls[0][0]);
  }
  CHECK_THROWS_AS(decode_spray_history(std::vector<uint8_t>{1, 2, 3}), Error);
}
