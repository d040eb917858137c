// Signals and crash points of a job. See signals.h.
#include "io/job/signals.h"

#include <cstdlib>

#include "engine/error.h"
#include "io/crash_point.h"

namespace surfstream {
namespace {
std::atomic<int> g_signal{0};
extern "C" void on_signal(int sig) { g_signal.store(sig); }
}  // namespace

SignalGuard::SignalGuard() {
  g_signal.store(0);
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, &old_int_);
  sigaction(SIGTERM, &sa, &old_term_);
}

SignalGuard::~SignalGuard() {
  sigaction(SIGINT, &old_int_, nullptr);
  sigaction(SIGTERM, &old_term_, nullptr);
}

bool stop_requested() { return g_signal.load() != 0; }

void interrupted(const std::string& where) {
  const int sig = g_signal.load() == SIGINT ? SIGINT : SIGTERM;
  throw Interrupted(sig, std::string("interrupted by ") + (sig == SIGINT ? "SIGINT" : "SIGTERM") +
                             " " + where + "; rerun with --resume to continue");
}

void CrashPoint::hit(const char* k) { crash_point(k); }

}  // namespace surfstream
