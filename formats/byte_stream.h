// byte_stream.h — bounded-buffer byte sources and column decoders shared by the particle readers.
// FileByteStream reads a plain file with std::fread; GzByteStream reads through zlib gzread (which
// passes plain files through). Limits: one fixed buffer (1 MiB default); no mmap, no whole-file loads.
#pragma once
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include "engine/error.h"

namespace surfstream::detail {

/// A forward-only byte stream over one bounded buffer. Offsets are absolute stream offsets
/// (decompressed offsets for gzip). I/O errors throw Error(Stage::input, "<prefix>: ...").
class ByteStream {
 public:
  explicit ByteStream(std::string error_prefix, size_t capacity = size_t(1) << 20);
  virtual ~ByteStream() = default;
  ByteStream(const ByteStream&) = delete;
  ByteStream& operator=(const ByteStream&) = delete;

  /// Makes at least n bytes (n <= capacity()) contiguous at data(). Returns false when the
  /// stream ends first; available() then tells how many bytes are left.
  bool ensure(size_t n) {
    if (end_ - pos_ >= n) return true;
    return refill(n);
  }
  const uint8_t* data() const { return buf_.data() + pos_; }
  size_t available() const { return end_ - pos_; }
  void advance(size_t n) { pos_ += n; }
  uint64_t offset() const { return base_ + pos_; }
  size_t capacity() const { return buf_.size(); }

  /// Copies n bytes out; returns false (having consumed what was there) at end of stream.
  bool read(void* dst, size_t n);
  /// Skips up to n bytes; returns how many were skipped (< n only at end of stream).
  uint64_t skip(uint64_t n);
  /// True when no byte is left.
  bool at_end() { return !ensure(1); }
  /// Moves to absolute offset `off` (at or past the current one) without reading what lies
  /// between, where the source can seek (plain files); false (nothing moved) otherwise.
  bool seek_forward(uint64_t off);

  enum class LineStatus { ok, eof, too_long };
  /// Reads the next line (without '\n' and a trailing '\r'). The view stays valid until the
  /// next call on this stream. A last line without '\n' is returned as ok.
  LineStatus read_line(std::string_view& line, size_t max_len = 65536);
  /// Whether the line last returned by read_line ended with '\n' (false: cut off by end of stream).
  bool line_terminated() const { return line_terminated_; }

  const std::string& error_prefix() const { return prefix_; }

 protected:
  /// Reads up to n bytes into dst; returns 0 only at end of stream; throws on I/O error.
  virtual size_t raw_read(uint8_t* dst, size_t n) = 0;
  /// Positions the source so that the next raw_read starts at `off`; false: cannot seek.
  virtual bool raw_seek(uint64_t /*off*/) { return false; }

 private:
  bool refill(size_t n);

  std::string prefix_;
  std::vector<uint8_t> buf_;
  size_t pos_ = 0, end_ = 0;
  uint64_t base_ = 0;  ///< stream offset of buf_[0]
  bool eof_ = false;
  bool line_terminated_ = true;
};

/// Plain file via std::FILE (unbuffered stdio: our buffer is the only one).
class FileByteStream final : public ByteStream {
 public:
  /// Throws Error(Stage::input, "<prefix>: cannot open: <reason>") when the file can't be opened.
  FileByteStream(const std::string& path, std::string error_prefix, size_t capacity = size_t(1) << 20);
  ~FileByteStream() override;

 protected:
  size_t raw_read(uint8_t* dst, size_t n) override;
  bool raw_seek(uint64_t off) override;

 private:
  std::FILE* f_ = nullptr;
};

/// gzip (or plain, transparently) file via zlib gzopen/gzread.
class GzByteStream final : public ByteStream {
 public:
  GzByteStream(const std::string& path, std::string error_prefix, size_t capacity = size_t(1) << 20);
  ~GzByteStream() override;
  /// True when the file is not gzip-compressed (valid after the first read).
  bool direct() const;

 protected:
  size_t raw_read(uint8_t* dst, size_t n) override;
  bool raw_seek(uint64_t off) override;  ///< plain (not gzip) files only

 private:
  void* gz_ = nullptr;  // gzFile
};

// ---------------------------------------------------------------------------------------------
// Scalar types and column decoding (memcpy + byteswap, dispatch hoisted out of the inner loop).
// ---------------------------------------------------------------------------------------------
enum class ScalarType : uint8_t { i8, u8, i16, u16, i32, u32, f32, f64 };

inline size_t scalar_size(ScalarType t) {
  switch (t) {
    case ScalarType::i8: case ScalarType::u8: return 1;
    case ScalarType::i16: case ScalarType::u16: return 2;
    case ScalarType::i32: case ScalarType::u32: case ScalarType::f32: return 4;
    case ScalarType::f64: return 8;
  }
  return 0;
}
inline bool scalar_is_integer(ScalarType t) { return t != ScalarType::f32 && t != ScalarType::f64; }

template <class T>
inline T load_raw(const uint8_t* p, bool swap) {
  if constexpr (sizeof(T) == 1) {
    T v; std::memcpy(&v, p, 1); return v;
  } else if constexpr (sizeof(T) == 2) {
    uint16_t u; std::memcpy(&u, p, 2); if (swap) u = __builtin_bswap16(u);
    T v; std::memcpy(&v, &u, 2); return v;
  } else if constexpr (sizeof(T) == 4) {
    uint32_t u; std::memcpy(&u, p, 4); if (swap) u = __builtin_bswap32(u);
    T v; std::memcpy(&v, &u, 4); return v;
  } else {
    uint64_t u; std::memcpy(&u, p, 8); if (swap) u = __builtin_bswap64(u);
    T v; std::memcpy(&v, &u, 8); return v;
  }
}

template <class T, bool Swap, class Out>
inline void decode_column_t(const uint8_t* base, size_t stride, size_t n, Out* dst) {
  for (size_t i = 0; i < n; ++i) dst[i] = static_cast<Out>(load_raw<T>(base + i * stride, Swap));
}

template <class T, class Out>
inline void decode_column_s(bool swap, const uint8_t* base, size_t stride, size_t n, Out* dst) {
  if (swap) decode_column_t<T, true>(base, stride, n, dst);
  else decode_column_t<T, false>(base, stride, n, dst);
}

/// dst[i] = Out(value of type t at base + i*stride), for i < n.
template <class Out>
inline void decode_column(ScalarType t, bool swap, const uint8_t* base, size_t stride, size_t n, Out* dst) {
  switch (t) {
    case ScalarType::i8: decode_column_s<int8_t>(swap, base, stride, n, dst); break;
    case ScalarType::u8: decode_column_s<uint8_t>(swap, base, stride, n, dst); break;
    case ScalarType::i16: decode_column_s<int16_t>(swap, base, stride, n, dst); break;
    case ScalarType::u16: decode_column_s<uint16_t>(swap, base, stride, n, dst); break;
    case ScalarType::i32: decode_column_s<int32_t>(swap, base, stride, n, dst); break;
    case ScalarType::u32: decode_column_s<uint32_t>(swap, base, stride, n, dst); break;
    case ScalarType::f32: decode_column_s<float>(swap, base, stride, n, dst); break;
    case ScalarType::f64: decode_column_s<double>(swap, base, stride, n, dst); break;
  }
}

/// One scalar as double (for the slow paths).
double load_as_double(ScalarType t, bool swap, const uint8_t* p);
/// One integer scalar as int64 (float types are truncated; callers pass integer types).
int64_t load_as_int(ScalarType t, bool swap, const uint8_t* p);

/// a*b, saturating at UINT64_MAX.
inline uint64_t mul_sat(uint64_t a, uint64_t b) {
  uint64_t r;
  if (__builtin_mul_overflow(a, b, &r)) return UINT64_MAX;
  return r;
}
inline uint64_t add_sat(uint64_t a, uint64_t b) {
  uint64_t r;
  if (__builtin_add_overflow(a, b, &r)) return UINT64_MAX;
  return r;
}

/// Throws Error(Stage::input, prefix + ": " + what).
[[noreturn]] void fail(const std::string& prefix, const std::string& what);

}  // namespace surfstream::detail
