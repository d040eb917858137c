// spray_hysteresis.h — spray classes stabilised over frames by particle id (issue #19): a
// Schmitt trigger in space and time. Fluid turns spray after K consecutive frames in a cluster
// < N at link L; spray rejoins after K consecutive frames firmly attached: in a cluster >= N at
// a shorter link L_in (classes of `rejoin`; without it the same test at L). The history keeps
// one byte per id that is spray or on its way to switching (class bit + frames of the other
// class), nothing for settled fluid; sorted by id (9 bytes per entry). Cost: one hash lookup per
// particle per frame. With no history (first frame, a gap) the raw classes at L are taken.
#pragma once
#include <cstdint>
#include <span>
#include <unordered_map>
#include <vector>

#include "engine/spray_classification.h"

namespace surfstream {

struct SprayHistory {
  bool valid = false;  ///< false: no previous frame (raw classes are used)
  std::unordered_map<int64_t, uint8_t> state;  ///< bit 0: spray; bits 1-7: other-class frames
};

struct HysteresisStats {
  uint64_t held_fluid = 0;  ///< raw spray kept as fluid (not yet K frames)
  uint64_t held_spray = 0;  ///< raw fluid kept as spray
  uint64_t switched = 0;    ///< particles whose class changed this frame
  uint64_t loose = 0;       ///< spray kept as spray: linked at L but not attached at L_in
};

/// Replaces c.spray (and c.spray_particles) by the hysteresis classes of `source`'s particles
/// (which must carry ids) and advances `h` to this frame. k ≥ 1 (1: no hysteresis). `rejoin`
/// (optional): the classification of the same source at L_in ≤ L (its spray ⊇ c's): a spray
/// particle counts as attached only outside its spray. `record` (optional, per bin of
/// `source`): only those bins' particles enter the advanced history (a distributed run: the
/// bins a process owns; its halo bins' classes serve the gathers only).
HysteresisStats apply_spray_hysteresis(const BrickSource& source, SprayClassification& c,
                                       uint32_t k, SprayHistory& h,
                                       const SprayClassification* rejoin = nullptr,
                                       const std::vector<bool>* record = nullptr);

/// The history's heap bytes (hash nodes and buckets), for the memory plan.
uint64_t spray_history_bytes(const SprayHistory& h);

std::vector<uint8_t> encode_spray_history(const SprayHistory& h);
/// Error(Stage::resume) for bytes that are not an encoded history.
SprayHistory decode_spray_history(std::span<const uint8_t> bytes);

}  // namespace surfstream
