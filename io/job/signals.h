// signals.h — stopping a job cleanly and crashing it on purpose. SIGINT/SIGTERM set a flag:
// the job stops feeding bricks, lets the bricks in flight finish and be journaled, and exits
// non-zero (interrupted()). Crash points (SURFSTREAM_CRASH_AFTER=chunks:N or journal:N) kill the
// process with SIGKILL right after the N-th chunk (journal) write, for the crash-safety tests.
#pragma once
#include <atomic>
#include <csignal>
#include <string>

namespace surfstream {

/// Installs the SIGINT/SIGTERM handlers for its lifetime (restoring the old ones after) and
/// clears the flag.
class SignalGuard {
 public:
  SignalGuard();
  ~SignalGuard();
  SignalGuard(const SignalGuard&) = delete;
  SignalGuard& operator=(const SignalGuard&) = delete;

 private:
  struct sigaction old_int_ {
  }, old_term_{};
};

/// Whether SIGINT or SIGTERM arrived since the guard was installed.
bool stop_requested();

/// Throws Error(Stage::output) "interrupted by SIG… <where>; rerun with --resume to continue".
[[noreturn]] void interrupted(const std::string& where);

/// The crash point named by SURFSTREAM_CRASH_AFTER (none when unset).
class CrashPoint {
 public:
  CrashPoint();
  /// Counts one write of kind `k` ("chunks" or "journal"); raises SIGKILL at the N-th.
  void hit(const char* k);

 private:
  std::string kind_;
  long after_ = -1;
  std::atomic<long> count_{0};
};

}  // namespace surfstream
