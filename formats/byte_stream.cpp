#include "formats/byte_stream.h"

#include <zlib.h>

#include <cerrno>
#include <climits>
#include <utility>

namespace surfstream::detail {

void fail(const std::string& prefix, const std::string& what) {
  throw Error(Stage::input, prefix + ": " + what);
}

ByteStream::ByteStream(std::string error_prefix, size_t capacity)
    : prefix_(std::move(error_prefix)), buf_(capacity < 64 ? 64 : capacity) {}

bool ByteStream::refill(size_t n) {
  // Move the unread tail to the front, then read as much as fits.
  if (pos_ > 0) {
    size_t left = end_ - pos_;
    if (left) std::memmove(buf_.data(), buf_.data() + pos_, left);
    base_ += pos_;
    pos_ = 0;
    end_ = left;
  }
  if (n > buf_.size()) buf_.resize(n);  // callers bound n; never the whole file
  while (end_ < n && !eof_) {
    size_t got = raw_read(buf_.data() + end_, buf_.size() - end_);
    if (got == 0) eof_ = true;
    end_ += got;
  }
  return end_ >= n;
}

bool ByteStream::read(void* dst, size_t n) {
  auto* out = static_cast<uint8_t*>(dst);
  while (n > 0) {
    if (!ensure(1)) return false;
    size_t k = available() < n ? available() : n;
    std::memcpy(out, data(), k);
    advance(k);
    out += k;
    n -= k;
  }
  return true;
}

uint64_t ByteStream::skip(uint64_t n) {
  uint64_t done = 0;
  while (done < n) {
    if (!ensure(1)) break;
    uint64_t k = available();
    if (k > n - done) k = n - done;
    advance(size_t(k));
    done += k;
  }
  return done;
}

bool ByteStream::seek_forward(uint64_t off) {
  if (off < offset()) return false;
  if (off <= base_ + end_) {  // inside the buffer
    pos_ = size_t(off - base_);
    return true;
  }
  if (!raw_seek(off)) return false;
  base_ = off;
  pos_ = end_ = 0;
  eof_ = false;
  return true;
}

ByteStream::LineStatus ByteStream::read_line(std::string_view& line, size_t max_len) {
  size_t scanned = 0;
  for (;;) {
    const uint8_t* p = data();
    size_t avail = available();
    const void* nl = avail > scanned ? std::memchr(p + scanned, '\n', avail - scanned) : nullptr;
    if (nl) {
      size_t len = size_t(static_cast<const uint8_t*>(nl) - p);
      if (len > max_len) return LineStatus::too_long;
      advance(len + 1);
      line_terminated_ = true;
      if (len && p[len - 1] == '\r') --len;
      line = std::string_view(reinterpret_cast<const char*>(p), len);
      return LineStatus::ok;
    }
    scanned = avail;
    if (avail > max_len) return LineStatus::too_long;
    if (!ensure(avail + 1)) {
      // End of stream: a last line without '\n'.
      avail = available();
      if (avail == 0) return LineStatus::eof;
      if (avail > max_len) return LineStatus::too_long;
      p = data();
      advance(avail);
      line_terminated_ = false;
      size_t len = avail;
      if (p[len - 1] == '\r') --len;
      line = std::string_view(reinterpret_cast<const char*>(p), len);
      return LineStatus::ok;
    }
  }
}

// ---------------------------------------------------------------------------------------------
FileByteStream::FileByteStream(const std::string& path, std::string error_prefix, size_t capacity)
    : ByteStream(std::move(error_prefix), capacity) {
  f_ = std::fopen(path.c_str(), "rb");
  if (!f_) fail(this->error_prefix(), std::string("cannot open: ") + std::strerror(errno));
  std::setvbuf(f_, nullptr, _IONBF, 0);
}

FileByteStream::~FileByteStream() {
  if (f_) std::fclose(f_);
}

size_t FileByteStream::raw_read(uint8_t* dst, size_t n) {
  size_t got = std::fread(dst, 1, n, f_);
  if (got == 0 && std::ferror(f_))
    fail(error_prefix(), "read error at byte " + std::to_string(offset() + available()) + ": " +
                             std::strerror(errno));
  return got;
}

bool FileByteStream::raw_seek(uint64_t off) {
  return off <= uint64_t(INT64_MAX) && fseeko(f_, off_t(off), SEEK_SET) == 0;
}

// ---------------------------------------------------------------------------------------------
GzByteStream::GzByteStream(const std::string& path, std::string error_prefix, size_t capacity)
    : ByteStream(std::move(error_prefix), capacity) {
  errno = 0;
  gzFile gz = gzopen(path.c_str(), "rb");
  if (!gz)
    fail(this->error_prefix(),
         std::string("cannot open: ") + (errno ? std::strerror(errno) : "out of memory"));
  gzbuffer(gz, 256 * 1024);
  gz_ = gz;
}

GzByteStream::~GzByteStream() {
  if (gz_) gzclose_r(static_cast<gzFile>(gz_));
}

bool GzByteStream::direct() const { return gzdirect(static_cast<gzFile>(gz_)) != 0; }

bool GzByteStream::raw_seek(uint64_t off) {
  // zlib seeks a file it passes through (gzdirect) with lseek; a compressed one it would
  // decompress up to `off`: declined.
  if (!direct() || off > uint64_t(INT64_MAX)) return false;
  return gzseek(static_cast<gzFile>(gz_), z_off_t(off), SEEK_SET) == z_off_t(off);
}

size_t GzByteStream::raw_read(uint8_t* dst, size_t n) {
  unsigned want = n > (size_t(1) << 30) ? (1u << 30) : unsigned(n);
  int got = gzread(static_cast<gzFile>(gz_), dst, want);
  if (got < 0) {
    int code = 0;
    const char* msg = gzerror(static_cast<gzFile>(gz_), &code);
    fail(error_prefix(), "gzip error after decompressed byte " +
                             std::to_string(offset() + available()) + ": " +
                             (msg && *msg ? msg : "unknown"));
  }
  return size_t(got);
}

// ---------------------------------------------------------------------------------------------
double load_as_double(ScalarType t, bool swap, const uint8_t* p) {
  switch (t) {
    case ScalarType::i8: return load_raw<int8_t>(p, swap);
    case ScalarType::u8: return load_raw<uint8_t>(p, swap);
    case ScalarType::i16: return load_raw<int16_t>(p, swap);
    case ScalarType::u16: return load_raw<uint16_t>(p, swap);
    case ScalarType::i32: return load_raw<int32_t>(p, swap);
    case ScalarType::u32: return load_raw<uint32_t>(p, swap);
    case ScalarType::f32: return load_raw<float>(p, swap);
    case ScalarType::f64: return load_raw<double>(p, swap);
  }
  return 0;
}

int64_t load_as_int(ScalarType t, bool swap, const uint8_t* p) {
  switch (t) {
    case ScalarType::i8: return load_raw<int8_t>(p, swap);
    case ScalarType::u8: return load_raw<uint8_t>(p, swap);
    case ScalarType::i16: return load_raw<int16_t>(p, swap);
    case ScalarType::u16: return load_raw<uint16_t>(p, swap);
    case ScalarType::i32: return load_raw<int32_t>(p, swap);
    case ScalarType::u32: return load_raw<uint32_t>(p, swap);
    case ScalarType::f32: return int64_t(load_raw<float>(p, swap));
    case ScalarType::f64: return int64_t(load_raw<double>(p, swap));
  }
  return 0;
}

}  // namespace surfstream::detail
