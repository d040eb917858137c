#include "io/sequence.h"

#include <charconv>
#include <string_view>
#include <system_error>

#include "engine/error.h"

namespace surfstream {
namespace {

bool parse_i64(std::string_view s, int64_t& v) {
  if (s.empty()) return false;
  const char* b = s.data();
  const char* e = b + s.size();
  if (*b == '+') ++b;
  auto r = std::from_chars(b, e, v);
  return r.ec == std::errc() && r.ptr == e && b < e;
}

[[noreturn]] void bad_range(const std::string& text, const std::string& why) {
  throw Error(Stage::settings, "invalid frame range '" + text + "': " + why + " (expected A:B or A:B:step)");
}

[[noreturn]] void bad_pattern(const std::string& p, size_t at, const std::string& why) {
  throw Error(Stage::settings, "invalid frame pattern '" + p + "' at character " + std::to_string(at) + ": " + why +
                                   " (use {} or {:0N})");
}

// Parses a placeholder at p[i] == '{'. On success sets width (0 for "{}") and end (one past '}').
// Returns false when p[i] does not start a valid placeholder; `why` tells why.
bool parse_placeholder(const std::string& p, size_t i, int& width, size_t& end, std::string& why) {
  size_t close = p.find('}', i + 1);
  if (close == std::string::npos) { why = "unmatched '{'"; return false; }
  std::string_view inner(p.data() + i + 1, close - i - 1);
  if (inner.empty()) { width = 0; end = close + 1; return true; }
  if (inner.size() < 3 || inner[0] != ':' || inner[1] != '0') {
    why = "unsupported placeholder '{" + std::string(inner) + "}'";
    return false;
  }
  std::string_view digits = inner.substr(2);
  int w = 0;
  for (char c : digits) {
    if (c < '0' || c > '9') { why = "unsupported placeholder '{" + std::string(inner) + "}'"; return false; }
    w = w * 10 + (c - '0');
    if (w > 32) { why = "width larger than 32"; return false; }
  }
  if (w < 1) { why = "zero width"; return false; }
  width = w;
  end = close + 1;
  return true;
}

}  // namespace

FrameRange parse_frame_range(const std::string& text) {
  std::string_view s(text);
  size_t c1 = s.find(':');
  if (c1 == std::string_view::npos) bad_range(text, "missing ':'");
  size_t c2 = s.find(':', c1 + 1);
  std::string_view a = s.substr(0, c1);
  std::string_view b = c2 == std::string_view::npos ? s.substr(c1 + 1) : s.substr(c1 + 1, c2 - c1 - 1);
  FrameRange r;
  if (!parse_i64(a, r.first)) bad_range(text, "first frame '" + std::string(a) + "' is not an integer");
  if (!parse_i64(b, r.last)) bad_range(text, "last frame '" + std::string(b) + "' is not an integer");
  if (c2 != std::string_view::npos) {
    std::string_view st = s.substr(c2 + 1);
    if (st.find(':') != std::string_view::npos) bad_range(text, "too many ':'");
    if (!parse_i64(st, r.step)) bad_range(text, "step '" + std::string(st) + "' is not an integer");
    if (r.step <= 0) bad_range(text, "step must be > 0");
  }
  if (r.first > r.last) bad_range(text, "first frame is after last frame");
  if (r.first < -(int64_t(1) << 53) || r.last > (int64_t(1) << 53)) bad_range(text, "frame number out of range");
  return r;
}

bool is_frame_pattern(const std::string& pattern) {
  for (size_t i = 0; i < pattern.size(); ++i) {
    if (pattern[i] != '{') continue;
    int w; size_t end; std::string why;
    if (parse_placeholder(pattern, i, w, end, why)) return true;
  }
  return false;
}

std::string expand_frame_pattern(const std::string& pattern, int64_t frame) {
  std::string out;
  for (size_t i = 0; i < pattern.size();) {
    char c = pattern[i];
    if (c == '}') bad_pattern(pattern, i, "unmatched '}'");
    if (c != '{') { out += c; ++i; continue; }
    int width = 0; size_t end = 0; std::string why;
    if (!parse_placeholder(pattern, i, width, end, why)) bad_pattern(pattern, i, why);
    std::string digits = std::to_string(frame < 0 ? -(frame + 1) + uint64_t(1) : uint64_t(frame));
    std::string sign = frame < 0 ? "-" : "";
    while (int(sign.size() + digits.size()) < width) digits.insert(digits.begin(), '0');
    out += sign + digits;
    i = end;
  }
  return out;
}

}  // namespace surfstream
