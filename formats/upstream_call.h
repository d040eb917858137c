// upstream_call.h — marks the spans in which a reader hands file bytes to an uninstrumented
// library that trusts them (libhdf5, OpenVDB), so that a fatal signal there is reported as "this
// input crashed <library>" (the CLI's handler: one line, exit 1) rather than as a surfstream bug.
// Cost: two atomic operations per span (the reader builds its line once). Spans nest; the
// innermost one is reported.
#pragma once
#include <atomic>
#include <string>

namespace surfstream {

/// The report line of the innermost active span ("surfstream: input: FILE: LIBRARY crashed while
/// parsing this file ...\n"), or nullptr. Async-signal-safe (one atomic load).
const char* upstream_call_report() noexcept;

/// The line a span of `library` reading `file` reports (keep it alive while spans use it).
std::string upstream_call_line(const char* library, const std::string& file);

class UpstreamCall {
 public:
  explicit UpstreamCall(const std::string& line);  // from upstream_call_line; must outlive the span
  ~UpstreamCall();
  UpstreamCall(const UpstreamCall&) = delete;
  UpstreamCall& operator=(const UpstreamCall&) = delete;

 private:
  const char* line_;
  const char* outer_;
};

}  // namespace surfstream
