// timing.h — the job's wall clock: steady_clock seconds since a point, for the stats.
#pragma once
#include <chrono>

namespace surfstream {

using JobClock = std::chrono::steady_clock;

inline double seconds_since(JobClock::time_point t) {
  return std::chrono::duration<double>(JobClock::now() - t).count();
}

}  // namespace surfstream
