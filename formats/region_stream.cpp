#include "formats/region_stream.h"

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <system_error>
#include <utility>

namespace surfstream::detail {

RegionStream::RegionStream(const std::string& path, std::string error_prefix, uint64_t start, uint64_t end,
                           size_t capacity)
    : ByteStream(std::move(error_prefix), capacity), start_(start), end_(end), next_(start) {
  f_ = std::fopen(path.c_str(), "rb");
  if (!f_) fail(this->error_prefix(), std::string("cannot open: ") + std::strerror(errno));
  std::setvbuf(f_, nullptr, _IONBF, 0);
  if (start > uint64_t(INT64_MAX) || fseeko(f_, off_t(start), SEEK_SET) != 0)
    fail(this->error_prefix(), "cannot seek to byte " + std::to_string(start));
}

RegionStream::~RegionStream() {
  if (f_) std::fclose(f_);
}

size_t RegionStream::raw_read(uint8_t* dst, size_t n) {
  if (next_ >= end_) return 0;
  if (uint64_t(n) > end_ - next_) n = size_t(end_ - next_);
  size_t got = std::fread(dst, 1, n, f_);
  if (got == 0 && std::ferror(f_))
    fail(error_prefix(), "read error at byte " + std::to_string(next_) + ": " + std::strerror(errno));
  next_ += got;
  return got;
}

bool RegionStream::raw_seek(uint64_t off) {
  const uint64_t at = detail::add_sat(start_, off);
  if (at > end_ || at > uint64_t(INT64_MAX) || fseeko(f_, off_t(at), SEEK_SET) != 0) return false;
  next_ = at;
  return true;
}

const char* vtype_name(VType t) {
  switch (t) {
    case VType::i8: return "int8";
    case VType::u8: return "uint8";
    case VType::i16: return "int16";
    case VType::u16: return "uint16";
    case VType::i32: return "int32";
    case VType::u32: return "uint32";
    case VType::i64: return "int64";
    case VType::u64: return "uint64";
    case VType::f32: return "float32";
    case VType::f64: return "float64";
  }
  return "?";
}

bool parse_double_tok(std::string_view tok, double& v) {
  const char* b = tok.data();
  const char* e = b + tok.size();
  if (b < e && *b == '+') ++b;
  auto r = std::from_chars(b, e, v);
  return r.ec == std::errc() && r.ptr == e && b < e;
}

bool parse_int_tok(std::string_view tok, int64_t& v) {
  const char* b = tok.data();
  const char* e = b + tok.size();
  if (b < e && *b == '+') ++b;
  auto r = std::from_chars(b, e, v);
  if (r.ec == std::errc() && r.ptr == e && b < e) return true;
  uint64_t u;
  r = std::from_chars(b, e, u);
  if (r.ec == std::errc() && r.ptr == e && b < e) {  // uint64 ids above INT64_MAX wrap like binary ones
    v = int64_t(u);
    return true;
  }
  double d;
  if (parse_double_tok(tok, d) && std::isfinite(d) && d == std::floor(d) && std::fabs(d) < 9.2e18) {
    v = int64_t(d);
    return true;
  }
  return false;
}

std::string shorten(std::string_view s) {
  std::string out;
  for (char c : s.substr(0, 40)) out += (static_cast<unsigned char>(c) < 32 || c == 127) ? '?' : c;
  if (s.size() > 40) out += "...";
  return out;
}

bool read_token(ByteStream& s, std::string_view& tok, uint64_t& line, uint64_t byte_base, size_t max_len) {
  for (;;) {
    if (!s.ensure(1)) return false;
    const uint8_t* p = s.data();
    size_t avail = s.available(), i = 0;
    while (i < avail && is_space(p[i])) {
      if (p[i] == '\n') ++line;
      ++i;
    }
    s.advance(i);
    if (i < avail) break;
  }
  size_t len = 0;
  for (;;) {
    if (len == s.available() && !s.ensure(len + 1)) break;
    const uint8_t* p = s.data();
    size_t avail = s.available();
    while (len < avail && !is_space(p[len])) ++len;
    if (len > max_len)
      fail(s.error_prefix(), "token longer than " + std::to_string(max_len) + " bytes (garbage?) at byte " +
                                 std::to_string(byte_base + s.offset()) + ", line " + std::to_string(line + 1));
    if (len < avail) break;
  }
  tok = std::string_view(reinterpret_cast<const char*>(s.data()), len);
  s.advance(len);
  return true;
}

}  // namespace surfstream::detail
