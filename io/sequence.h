// sequence.h — frame sequences: "A:B[:step]" frame ranges and "{}" / "{:0N}" frame-number placeholders in paths.
// Spec: placeholders follow std::format's integer subset: "{}" plain decimal, "{:0N}" zero-padded to width N (sign counts).
// Limits/cost: width N is 1..32; any other '{' or '}' is rejected (no escapes); ranges are inclusive, step > 0.
#pragma once
#include <cstdint>
#include <string>

namespace surfstream {

struct FrameRange {
  int64_t first = 0, last = 0, step = 1;  ///< inclusive: first, first+step, ... <= last
  bool operator==(const FrameRange&) const = default;
  /// Number of frames in the range.
  int64_t count() const { return (last - first) / step + 1; }
};

/// Parses "A:B" or "A:B:step" (integers, A may be negative; A <= B; step > 0).
/// Throws Error(Stage::settings, ...) naming the text on malformed input.
FrameRange parse_frame_range(const std::string& text);

/// True when `pattern` holds at least one "{}" or "{:0N}" placeholder.
bool is_frame_pattern(const std::string& pattern);

/// Replaces every placeholder with `frame` ("{}" → "36", "{:04}" → "0036", "{:04}" of -3 → "-003").
/// A pattern without placeholders comes back unchanged. Throws Error(Stage::settings, ...) for
/// malformed braces, e.g. "{", "}", "{:x}", "{:4}", "{:00}".
std::string expand_frame_pattern(const std::string& pattern, int64_t frame);

}  // namespace surfstream
