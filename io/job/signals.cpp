// Signals and crash points of a job. See signals.h.
#include "io/job/signals.h"

#include <cstdlib>

#include "engine/error.h"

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
  throw Error(Stage::output, std::string("interrupted by ") +
                                 (g_signal.load() == SIGINT ? "SIGINT" : "SIGTERM") + " " + where +
                                 "; rerun with --resume to continue");
}

CrashPoint::CrashPoint() {
  if (const char* e = std::getenv("SURFSTREAM_CRASH_AFTER")) {
    std::string s(e);
    size_t c = s.find(':');
    if (c != std::string::npos) {
      kind_ = s.substr(0, c);
      after_ = std::atol(s.c_str() + c + 1);
    }
  }
}

void CrashPoint::hit(const char* k) {
  if (after_ >= 0 && kind_ == k && ++count_ == after_) ::raise(SIGKILL);
}

}  // namespace surfstream
