// thread_cpu_clock.h — CPU seconds used by the calling thread (CLOCK_THREAD_CPUTIME_ID), for
// the per-stage "*_cpu" stats of the brick pipelines: summed over threads they are the CPU a
// stage used, not its wall time (which also counts waiting for I/O and for a busy core).
// Cost: one clock_gettime per call (well under a microsecond). A timed span that waits inside
// a nested TBB loop also counts the tasks its thread runs meanwhile.
#pragma once
#include <time.h>

namespace surfstream {

inline double thread_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

}  // namespace surfstream
