// free_space.h — refuses a job up front when the disk clearly cannot hold its output: a low
// estimate of the cache (4 bytes per particle; real scenes take 10–40) and, when the frame will
// spill, of the spill files (6 bytes per particle, zstd of 20 raw; proportionally more with
// carried attributes). ENOSPC later still fails cleanly.
#pragma once
#include <cstdint>
#include <filesystem>

#include "io/spill_bins.h"

namespace surfstream {

/// Throws Error(Stage::output) naming the directory that lacks room. particles ≤ 0: unknown
/// count, nothing checked. bytes_per_particle: the binned particle's raw size.
/// state_bytes_per_particle: the carried cross-frame state's raw size (carried_state.h; 0 = none).
void check_free_space(int64_t particles, const std::filesystem::path& outdir,
                      const SpillSettings& spill, size_t bytes_per_particle,
                      uint64_t state_bytes_per_particle = 0);

}  // namespace surfstream
