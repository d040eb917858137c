// Crash points. See crash_point.h.
#include "io/crash_point.h"

#include <atomic>
#include <csignal>
#include <cstdlib>
#include <string>

namespace surfstream {
namespace {

struct Config {
  std::string kind;
  long after = -1;
  int signal = SIGKILL;
  std::atomic<long> count{0};
  Config() {
    const char* e = std::getenv("SURFSTREAM_CRASH_AFTER");
    if (!e) return;
    const std::string s(e);
    const size_t c = s.find(':');
    if (c == std::string::npos) return;
    kind = s.substr(0, c);
    after = std::atol(s.c_str() + c + 1);
    const size_t c2 = s.find(':', c + 1);
    if (c2 != std::string::npos) {
      const std::string sig = s.substr(c2 + 1);
      signal = sig == "TERM" ? SIGTERM : sig == "INT" ? SIGINT : SIGKILL;
    }
  }
};

Config& config() {
  static Config c;
  return c;
}

}  // namespace

void crash_point(const char* kind) {
  Config& c = config();
  if (c.after < 0 || c.kind != kind) return;
  if (++c.count == c.after) ::raise(c.signal);
}

}  // namespace surfstream
