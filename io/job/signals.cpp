// Signals and crash points of a job. See signals.h.
#include "io/job/signals.h"

#include <unistd.h>

#include <cstdlib>
#include <cstring>

#include "engine/error.h"
#include "formats/upstream_call.h"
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

namespace {
extern "C" void on_fatal_signal(int sig) {
  // Async-signal-safe only: an atomic load, write(2), _exit(2); SA_RESETHAND restored the default
  // action, so returning re-runs the faulting instruction and the process dies by the signal.
  if (const char* line = upstream_call_report()) {
    (void)!::write(2, line, std::strlen(line));
    ::_exit(1);
  }
  const char* name = sig == SIGSEGV ? "SIGSEGV" : sig == SIGBUS ? "SIGBUS" : sig == SIGFPE ? "SIGFPE" : "SIGILL";
  const char* parts[] = {"surfstream: internal error: fatal signal ", name,
                         " (a bug in surfstream: please report it with the command line)\n"};
  for (const char* p : parts) (void)!::write(2, p, std::strlen(p));
  if (sig != SIGSEGV && sig != SIGBUS) ::raise(sig);  // SIGFPE/SIGILL may not re-fault on return
}
}  // namespace

void install_fatal_signal_report() {
  static char alt_stack[64 * 1024];  // a stack overflow still reports
  stack_t ss{};
  ss.ss_sp = alt_stack;
  ss.ss_size = sizeof alt_stack;
  (void)sigaltstack(&ss, nullptr);
  struct sigaction sa {};
  sa.sa_handler = on_fatal_signal;
  sa.sa_flags = SA_RESETHAND | SA_ONSTACK | SA_NODEFER;
  sigemptyset(&sa.sa_mask);
  for (int sig : {SIGSEGV, SIGBUS, SIGFPE, SIGILL}) sigaction(sig, &sa, nullptr);
}

bool stop_requested() { return g_signal.load() != 0; }

void interrupted(const std::string& where) {
  const int sig = g_signal.load() == SIGINT ? SIGINT : SIGTERM;
  throw Interrupted(sig, std::string("interrupted by ") + (sig == SIGINT ? "SIGINT" : "SIGTERM") +
                             " " + where + "; rerun with --resume to continue");
}

void CrashPoint::hit(const char* k) { crash_point(k); }

}  // namespace surfstream
