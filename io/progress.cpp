// Terminal progress line. See progress.h.
#include "io/progress.h"

#include <cstdio>
#include <unistd.h>

namespace surfstream {

ProgressLine::ProgressLine(bool quiet)
    : enabled_(!quiet && isatty(STDERR_FILENO)),
      start_(std::chrono::steady_clock::now()),
      last_(start_ - std::chrono::seconds(1)) {}

ProgressLine::~ProgressLine() { clear(); }

void ProgressLine::update(const std::string& label, size_t done, size_t total,
                          uint64_t particles) {
  if (!enabled_) return;
  auto now = std::chrono::steady_clock::now();
  if (done < total && now - last_ < std::chrono::milliseconds(100)) return;
  last_ = now;
  double el = std::chrono::duration<double>(now - start_).count();
  double rate = el > 0 ? double(particles) / el : 0.0;
  double eta = (done > 0 && done < total) ? el * double(total - done) / double(done) : 0.0;
  std::fprintf(stderr, "\r\033[K%s bricks %zu/%zu (%.0f%%)  %.2fM particles/s  ETA %.0fs",
               label.c_str(), done, total, total ? 100.0 * double(done) / double(total) : 100.0,
               rate / 1e6, eta);
  std::fflush(stderr);
  drawn_ = true;
}

void ProgressLine::clear() {
  if (enabled_ && drawn_) {
    std::fprintf(stderr, "\r\033[K");
    std::fflush(stderr);
    drawn_ = false;
  }
}

}  // namespace surfstream
