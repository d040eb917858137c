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

namespace {

/// Heights above the slab of frame_at()'s particle k (the nearest slab particle at √(2 + y²)).
constexpr float kFar = 20.f;     // alone: spray at L = 4
constexpr float kBand = 3.f;     // 3.32 from the slab: linked at L = 4, not at L_in = 2.5
constexpr float kAttached = 1.5f;  // 2.06: linked at L_in too

LatticeParticles frame_at(const std::vector<float>& height) {
  LatticeParticles p = frame(std::vector<bool>(height.size(), false));
  for (size_t k = 0; k < height.size(); ++k) {  // x = 4k + 1: above the slab (x ≤ 38)
    p.x[400 + k] = float(4 * k + 1);
    p.y[400 + k] = height[k];
  }
  return p;
}

}  // namespace

TEST_CASE("spray hysteresis: spray rejoins only attached at the rejoin link", "[spray]") {
  constexpr size_t kFrames = 30;
  // Particle 0 oscillates across L (far / band), 1 across L_in (band / attached), 2 far /
  // attached every frame, 3 far / attached in runs of 3, 4..8 random among the three heights.
  const float heights[3] = {kFar, kBand, kAttached};
  std::mt19937 rng(5);
  std::vector<std::vector<float>> y(kFrames, std::vector<float>(9));
  for (size_t f = 0; f < kFrames; ++f) {
    y[f][0] = f % 2 ? kBand : kFar;
    y[f][1] = f % 2 ? kBand : kAttached;
    y[f][2] = f % 2 ? kFar : kAttached;
    y[f][3] = (f / 3) % 2 ? kFar : kAttached;
    for (size_t k = 4; k < 9; ++k) y[f][k] = heights[rng() % 3];
  }
  SpraySettings st, in;
  st.link_distance = 4;
  st.min_cluster = in.min_cluster = 8;
  in.link_distance = 2.5;
  for (uint32_t K : {1u, 2u, 3u}) {
    INFO("K = " << K);
    SprayHistory h;
    std::vector<std::vector<bool>> cls(kFrames, std::vector<bool>(9));
    std::vector<int> model(9), run(9, 0);
    for (size_t f = 0; f < kFrames; ++f) {
      InCoreBins bins(plan(), frame_at(y[f]));
      SprayClassification c = classify_spray(bins, st);
      const SprayClassification r = classify_spray(bins, in);
      REQUIRE(c.spray_particles == size_t(std::count(y[f].begin(), y[f].end(), kFar)));
      REQUIRE(r.spray_particles == size_t(9 - std::count(y[f].begin(), y[f].end(), kAttached)));
      if (f == 7) h = decode_spray_history(encode_spray_history(h));
      const HysteresisStats hs = apply_spray_hysteresis(bins, c, K, h, &r);
      for (size_t i = 0; i < bins.bin_keys().size(); ++i) {
        BinHold hold;
        const ParticleSpan s = bins.bin(i, hold);
        for (uint32_t k : c.spray[i]) {
          REQUIRE(s.id[k] < 9);
          cls[f][size_t(s.id[k])] = true;
        }
      }
      // The rule: fluid leaves when far for K frames, spray comes back when attached for K
      // frames, the band keeps either class (and restarts the count).
      uint64_t loose = 0;
      for (size_t k = 0; k < 9; ++k) {
        if (f == 0) {
          model[k] = y[f][k] == kFar;
        } else {
          const bool other = model[k] ? y[f][k] == kAttached : y[f][k] == kFar;
          loose += model[k] && y[f][k] == kBand;
          if (!other) run[k] = 0;
          else if (++run[k] >= int(K)) model[k] = !model[k], run[k] = 0;
        }
        CHECK(cls[f][k] == bool(model[k]));
      }
      if (f > 0) CHECK(hs.loose == loose);
    }
    // A particle oscillating across one threshold changes class once at most: 0 turns spray
    // and stays, 1 stays fluid; one crossing both changes once per K frames at most.
    for (size_t k = 0; k < 9; ++k) {
      size_t changes = 0, start = 0;
      for (size_t f = 1; f < kFrames; ++f)
        if (cls[f][k] != cls[f - 1][k]) {
          if (changes++ > 0) CHECK(f - start >= K);
          start = f;
        }
      if (k < 2) CHECK(changes <= 1);
      if (k == 0) CHECK(cls[kFrames - 1][0]);
      if (k == 1) CHECK(!cls[kFrames - 1][1]);
      if (k == 2 && K >= 2) CHECK(changes == 0);
    }
  }
}
