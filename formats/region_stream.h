// region_stream.h — helpers shared by the VTK (legacy and XML) and CSV readers: a ByteStream over one
// region of a file (its own FILE*, so several cursors can stream different arrays of one file at once),
// 8-byte-aware value types, and whitespace tokenising with line counting.
// Limits/cost: one bounded buffer per stream (256 KiB default); no mmap, no whole-file loads.
#pragma once
#include <cstdint>
#include <cstdio>
#include <string>
#include <string_view>

#include "formats/byte_stream.h"

namespace surfstream::detail {

/// Streams bytes [start, end) of a file (end == UINT64_MAX: to the end of the file).
/// offset() counts from `start`; file_offset() is the absolute byte offset in the file.
class RegionStream final : public ByteStream {
 public:
  RegionStream(const std::string& path, std::string error_prefix, uint64_t start, uint64_t end = UINT64_MAX,
               size_t capacity = size_t(256) << 10);
  ~RegionStream() override;
  uint64_t file_offset() const { return start_ + offset(); }
  uint64_t start() const { return start_; }

 protected:
  size_t raw_read(uint8_t* dst, size_t n) override;
  bool raw_seek(uint64_t off) override;  ///< `off` counts from `start` (seek_forward)

 private:
  std::FILE* f_ = nullptr;
  uint64_t start_ = 0, end_ = 0, next_ = 0;  // next_: file offset of the next raw read
};

/// Value types including 64-bit integers (VTK arrays may hold them).
enum class VType : uint8_t { i8, u8, i16, u16, i32, u32, i64, u64, f32, f64 };

inline size_t vtype_size(VType t) {
  switch (t) {
    case VType::i8: case VType::u8: return 1;
    case VType::i16: case VType::u16: return 2;
    case VType::i32: case VType::u32: case VType::f32: return 4;
    case VType::i64: case VType::u64: case VType::f64: return 8;
  }
  return 0;
}
inline bool vtype_is_integer(VType t) { return t != VType::f32 && t != VType::f64; }
const char* vtype_name(VType t);

/// dst[i] = Out(value of type t at base + i*stride) for i < n; `swap` byte-swaps each value.
template <class Out>
inline void decode_values(VType t, bool swap, const uint8_t* base, size_t stride, size_t n, Out* dst) {
  switch (t) {
    case VType::i8: decode_column_s<int8_t>(swap, base, stride, n, dst); break;
    case VType::u8: decode_column_s<uint8_t>(swap, base, stride, n, dst); break;
    case VType::i16: decode_column_s<int16_t>(swap, base, stride, n, dst); break;
    case VType::u16: decode_column_s<uint16_t>(swap, base, stride, n, dst); break;
    case VType::i32: decode_column_s<int32_t>(swap, base, stride, n, dst); break;
    case VType::u32: decode_column_s<uint32_t>(swap, base, stride, n, dst); break;
    case VType::i64: decode_column_s<int64_t>(swap, base, stride, n, dst); break;
    case VType::u64: decode_column_s<uint64_t>(swap, base, stride, n, dst); break;
    case VType::f32: decode_column_s<float>(swap, base, stride, n, dst); break;
    case VType::f64: decode_column_s<double>(swap, base, stride, n, dst); break;
  }
}

/// Full-token number parsing (leading '+' allowed; nan/inf accepted for doubles).
bool parse_double_tok(std::string_view tok, double& v);
/// Integers; also accepts integral floating-point spellings such as "12.0" or "1e3".
bool parse_int_tok(std::string_view tok, int64_t& v);
/// At most 40 printable characters of `s` for messages.
std::string shorten(std::string_view s);
inline bool is_space(uint8_t c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\f' || c == '\v'; }

/// Skips whitespace (counting '\n' into `line`) and returns the next token; false at end of stream.
/// The view stays valid until the next call on `s`. A token longer than max_len throws
/// Error(prefix + ": token longer than ... at byte N").
bool read_token(ByteStream& s, std::string_view& tok, uint64_t& line, uint64_t byte_base = 0,
                size_t max_len = 512);

}  // namespace surfstream::detail
