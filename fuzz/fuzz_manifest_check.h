// fuzz_manifest_check.h — the round-trip invariant of an accepted manifest (fuzz_manifest,
// fuzz_cache_state): to_json -> from_json -> to_json gives the same serialisation (what
// write_manifest_atomic relies on when a cache is resumed).
#pragma once
#include <cstdio>
#include <cstdlib>

#include "io/manifest.h"

namespace surfstream::fuzz {

inline void check_manifest_round_trip(const Manifest& m) {
  nlohmann::json a;
  to_json(a, m);
  Manifest m2;
  try {
    from_json(a, m2);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "accepted manifest does not re-parse after to_json: %s\n", e.what());
    std::abort();
  }
  nlohmann::json b;
  to_json(b, m2);
  if (a.dump() != b.dump()) {
    std::fprintf(stderr, "manifest round trip changed:\n%s\n%s\n", a.dump().c_str(),
                 b.dump().c_str());
    std::abort();
  }
}

}  // namespace surfstream::fuzz
