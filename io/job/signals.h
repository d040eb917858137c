// signals.h — stopping a job cleanly and crashing it on purpose. SIGINT/SIGTERM set a flag:
// the job stops feeding bricks, lets the bricks in flight finish and be journaled, and exits
// 128 + signal (interrupted()). Crash points (io/crash_point.h, SURFSTREAM_CRASH_AFTER) kill
// the process at a chosen write, for the crash-safety tests.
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

/// For the process's lifetime: a fatal signal (SIGSEGV, SIGBUS, SIGFPE, SIGILL) inside an
/// uninstrumented library parsing an input (formats/upstream_call.h) prints that span's one line
/// ("surfstream: input: FILE: libhdf5 crashed while parsing this file ...") and exits 1; anywhere
/// else it prints "surfstream: internal error: fatal signal …" and dies by the signal (a bug).
/// The cache stays as a crash leaves it: incomplete frames are not in the manifest.
void install_fatal_signal_report();

/// Whether SIGINT or SIGTERM arrived since the guard was installed.
bool stop_requested();

/// Throws Interrupted (an Error(Stage::output); the CLI exits 130 or 143) "interrupted by
/// SIG… <where>; rerun with --resume to continue".
[[noreturn]] void interrupted(const std::string& where);

/// The crash points of io/crash_point.h (SURFSTREAM_CRASH_AFTER=KIND:N[:SIG]).
class CrashPoint {
 public:
  /// Counts one event of kind `k` ("chunks", "journal", "pass1", ...); see crash_point().
  void hit(const char* k);
};

}  // namespace surfstream
