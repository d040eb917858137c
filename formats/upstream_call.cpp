// upstream_call.cpp — see upstream_call.h.
#include "formats/upstream_call.h"

namespace surfstream {
namespace {
std::atomic<const char*> g_report{nullptr};
}  // namespace

const char* upstream_call_report() noexcept { return g_report.load(std::memory_order_acquire); }

std::string upstream_call_line(const char* library, const std::string& file) {
  return "surfstream: input: " + file + ": " + library +
         " crashed while parsing this file (it is damaged, or not a file " + library + " reads)\n";
}

UpstreamCall::UpstreamCall(const std::string& line)
    : line_(line.c_str()), outer_(g_report.exchange(line_, std::memory_order_acq_rel)) {}

UpstreamCall::~UpstreamCall() {
  // Restores the outer span only if this one is still the innermost (another thread's span may
  // have replaced it; then that one stays).
  const char* mine = line_;
  g_report.compare_exchange_strong(mine, outer_, std::memory_order_acq_rel);
}

}  // namespace surfstream
