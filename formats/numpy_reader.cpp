#include "formats/numpy_reader.h"

#include <zlib.h>

#include <algorithm>
#include <bit>
#include <cstring>
#include <filesystem>
#include <functional>
#include <type_traits>
#include <vector>

#include "formats/region_stream.h"

namespace surfstream {
namespace {

using detail::VType;
using detail::fail;
using detail::shorten;

// Raw deflate (zip method 8) over a region of the file, decompressed into the ByteStream buffer.
class InflateStream final : public detail::ByteStream {
 public:
  InflateStream(const std::string& path, const std::string& prefix, uint64_t start, uint64_t end)
      : ByteStream(prefix, size_t(256) << 10), in_(path, prefix, start, end, size_t(64) << 10) {
    std::memset(&z_, 0, sizeof z_);
    if (inflateInit2(&z_, -15) != Z_OK) fail(prefix, "cannot initialise zlib");
  }
  ~InflateStream() override { inflateEnd(&z_); }

 protected:
  size_t raw_read(uint8_t* dst, size_t n) override {
    if (done_) return 0;
    z_.next_out = dst;
    z_.avail_out = uInt(std::min<size_t>(n, size_t(1) << 30));
    while (z_.avail_out == uInt(std::min<size_t>(n, size_t(1) << 30))) {
      if (z_.avail_in == 0) {
        if (!in_.ensure(1)) return 0;  // compressed data ends early: the reader reports it
        size_t k = std::min<size_t>(in_.available(), size_t(64) << 10);
        std::memcpy(ibuf_, in_.data(), k);
        in_.advance(k);
        z_.next_in = ibuf_;
        z_.avail_in = uInt(k);
      }
      int rc = inflate(&z_, Z_NO_FLUSH);
      if (rc == Z_STREAM_END) { done_ = true; break; }
      if (rc != Z_OK && rc != Z_BUF_ERROR)
        fail(error_prefix(), std::string("deflate data error (") + (z_.msg ? z_.msg : zError(rc)) + ") near byte " +
                                 std::to_string(in_.file_offset()));
    }
    return std::min<size_t>(n, size_t(1) << 30) - z_.avail_out;
  }

 private:
  detail::RegionStream in_;
  z_stream z_;
  uint8_t ibuf_[size_t(64) << 10];
  bool done_ = false;
};

using StreamFactory = std::function<std::unique_ptr<detail::ByteStream>(uint64_t skip)>;

// One .npy array: its header, and cursors over its data.
struct NpyArray {
  std::string name;  // npz member name (without .npy)
  VType type = VType::f32;
  bool swap = false, fortran = false;
  uint64_t rows = 0, cols = 0;  // shape (rows,) has cols 1 and `vector` set
  bool vector = false;
  uint64_t data_size = 0;       // bytes after the header in the member (for truncation checks)
  StreamFactory open;           // stream positioned `skip` bytes into the data
};

// Parses the .npy header at the start of `s` (consumed); throws naming `where`.
void parse_npy_header(detail::ByteStream& s, const std::string& prefix, const std::string& where, NpyArray& a) {
  auto bad = [&](const std::string& w) { fail(prefix, where + w); };
  if (!s.ensure(10)) bad("file too short for a .npy header");
  const uint8_t* p = s.data();
  if (std::memcmp(p, "\x93NUMPY", 6) != 0) bad("missing the \\x93NUMPY magic");
  const int major = p[6];
  size_t hlen = 0, pre = 0;
  if (major == 1) { hlen = size_t(p[8]) | size_t(p[9]) << 8; pre = 10; }
  else if (major == 2 || major == 3) {
    if (!s.ensure(12)) bad("file too short for a .npy header");
    p = s.data();
    hlen = size_t(p[8]) | size_t(p[9]) << 8 | size_t(p[10]) << 16 | size_t(p[11]) << 24;
    pre = 12;
  } else bad("unsupported .npy version " + std::to_string(major));
  if (hlen > 65536) bad("header of " + std::to_string(hlen) + " bytes (more than 64 KiB)");
  if (!s.ensure(pre + hlen)) bad("truncated header (" + std::to_string(hlen) + " bytes declared)");
  std::string h(reinterpret_cast<const char*>(s.data()) + pre, hlen);
  s.advance(pre + hlen);
  // The header is a Python dict literal: {'descr': '<f8', 'fortran_order': False, 'shape': (10, 3), }
  auto value_of = [&](const char* key) -> std::string {
    std::string k1 = std::string("'") + key + "'", k2 = std::string("\"") + key + "\"";
    size_t at = h.find(k1);
    if (at == std::string::npos) at = h.find(k2);
    if (at == std::string::npos) bad(std::string("header without '") + key + "'");
    at = h.find(':', at + k1.size());
    if (at == std::string::npos) bad(std::string("header without a value for '") + key + "'");
    ++at;
    while (at < h.size() && h[at] == ' ') ++at;
    size_t end = at;
    if (at < h.size() && h[at] == '(') end = h.find(')', at) + 1;
    else if (at < h.size() && (h[at] == '\'' || h[at] == '"')) end = h.find(h[at], at + 1) + 1;
    else end = h.find_first_of(",}", at);
    if (end == std::string::npos || end == 0 || end > h.size()) bad(std::string("malformed value of '") + key + "'");
    return h.substr(at, end - at);
  };
  std::string descr = value_of("descr");
  if (descr.size() < 4) bad("unsupported dtype " + shorten(descr));
  descr = descr.substr(1, descr.size() - 2);
  char order = descr[0];
  std::string code = descr.substr(1);
  if (code == "f4") a.type = VType::f32;
  else if (code == "f8") a.type = VType::f64;
  else if (code == "i1") a.type = VType::i8;
  else if (code == "u1") a.type = VType::u8;
  else if (code == "i2") a.type = VType::i16;
  else if (code == "u2") a.type = VType::u16;
  else if (code == "i4") a.type = VType::i32;
  else if (code == "u4") a.type = VType::u32;
  else if (code == "i8") a.type = VType::i64;
  else if (code == "u8") a.type = VType::u64;
  else bad("unsupported dtype '" + shorten(descr) + "' (supported: float32/64, integers)");
  if (order == '>') a.swap = std::endian::native == std::endian::little;
  else if (order == '<' || order == '|' || order == '=') a.swap = order == '<' && std::endian::native == std::endian::big;
  else bad("unsupported dtype '" + shorten(descr) + "'");
  std::string fo = value_of("fortran_order");
  if (fo == "True") a.fortran = true;
  else if (fo != "False") bad("fortran_order is '" + shorten(fo) + "'");
  std::string shape = value_of("shape");
  std::vector<uint64_t> dims;
  for (size_t i = 1; i + 1 < shape.size();) {
    while (i + 1 < shape.size() && (shape[i] == ' ' || shape[i] == ',')) ++i;
    if (i + 1 >= shape.size()) break;
    uint64_t v = 0;
    size_t j = i;
    while (j + 1 < shape.size() && shape[j] >= '0' && shape[j] <= '9') {
      if (v > (uint64_t(1) << 50)) bad("absurd shape " + shorten(shape));
      v = v * 10 + uint64_t(shape[j] - '0');
      ++j;
    }
    if (j == i) bad("malformed shape " + shorten(shape));
    dims.push_back(v);
    i = j;
  }
  if (dims.size() == 1) { a.rows = dims[0]; a.cols = 1; a.vector = true; }
  else if (dims.size() == 2) { a.rows = dims[0]; a.cols = dims[1]; }
  else bad("array of shape " + shorten(shape) + " (expected (N, 3) or (N,))");
  if (a.cols == 0 || a.cols > 1024) bad("array of shape " + shorten(shape));
}

// Streams the rows of one array: C order through one cursor, Fortran order one cursor per column.
class ArrayCursor {
 public:
  ArrayCursor(const NpyArray& a, const std::string& prefix) : a_(a), prefix_(prefix) {
    const uint64_t vs = detail::vtype_size(a.type);
    const uint64_t need = detail::mul_sat(detail::mul_sat(a.rows, a.cols), vs);
    if (need > a.data_size)
      fail(prefix, "array '" + a.name + "' needs " + std::to_string(need) + " bytes of data but has " +
                       std::to_string(a.data_size) + " (truncated)");
    if (!a.fortran || a.cols == 1) {
      s_.push_back(a.open(0));
    } else {
      for (uint64_t j = 0; j < a.cols; ++j) s_.push_back(a.open(j * a.rows * vs));
    }
  }
  /// Reads the next k rows into out[j][i] for the first `used` columns.
  template <class Out>
  void read(size_t k, Out* const* out, size_t used) {
    const size_t vs = detail::vtype_size(a_.type);
    const size_t row = size_t(a_.cols) * vs;
    size_t n = 0;
    while (n < k) {
      if (s_.size() == 1) {
        size_t want = std::min<size_t>(k - n, std::max<size_t>(1, (size_t(64) << 10) / row));
        scratch_.resize(want * row);
        take(*s_[0], scratch_.data(), want * row);
        for (size_t j = 0; j < used; ++j)
          detail::decode_values(a_.type, a_.swap, scratch_.data() + j * vs, row, want, out[j] + n);
        n += want;
      } else {
        size_t want = std::min<size_t>(k - n, (size_t(64) << 10) / vs);
        scratch_.resize(want * vs);
        for (size_t j = 0; j < used; ++j) {
          take(*s_[j], scratch_.data(), want * vs);
          detail::decode_values(a_.type, a_.swap, scratch_.data(), vs, want, out[j] + n);
        }
        n += want;
      }
    }
  }

 private:
  void take(detail::ByteStream& s, uint8_t* dst, size_t n) {
    if (!s.read(dst, n)) fail(prefix_, "array '" + a_.name + "' ends early (truncated data)");
  }
  const NpyArray& a_;
  std::string prefix_;
  std::vector<std::unique_ptr<detail::ByteStream>> s_;
  std::vector<uint8_t> scratch_;
};

class NumpyReader final : public ParticleReader {
 public:
  NumpyReader(std::string prefix, std::vector<NpyArray> arrays, int pos, int id, int vel, int den)
      : prefix_(std::move(prefix)), arrays_(std::move(arrays)) {
    const NpyArray& p = arrays_[size_t(pos)];
    info_.declared_count = int64_t(p.rows);
    info_.attributes = {id >= 0, vel >= 0, den >= 0};
    pos_ = std::make_unique<ArrayCursor>(p, prefix_);
    if (id >= 0) id_ = std::make_unique<ArrayCursor>(arrays_[size_t(id)], prefix_);
    if (vel >= 0) vel_ = std::make_unique<ArrayCursor>(arrays_[size_t(vel)], prefix_);
    if (den >= 0) den_ = std::make_unique<ArrayCursor>(arrays_[size_t(den)], prefix_);
    rows_ = p.rows;
  }
  ParticleFileInfo& info_mut() { return info_; }
  const ParticleFileInfo& info() const override { return info_; }
  size_t read(ParticleBlock& b, size_t max_count) override {
    b.clear();
    size_t k = size_t(std::min<uint64_t>(max_count, rows_ - done_));
    if (k == 0) return 0;
    b.x.resize(k); b.y.resize(k); b.z.resize(k);
    double* p[3] = {b.x.data(), b.y.data(), b.z.data()};
    pos_->read(k, p, 3);
    if (id_) { b.id.resize(k); int64_t* o[1] = {b.id.data()}; id_->read(k, o, 1); }
    if (vel_) {
      b.vx.resize(k); b.vy.resize(k); b.vz.resize(k);
      float* o[3] = {b.vx.data(), b.vy.data(), b.vz.data()};
      vel_->read(k, o, 3);
    }
    if (den_) { b.density.resize(k); float* o[1] = {b.density.data()}; den_->read(k, o, 1); }
    done_ += k;
    return k;
  }

 private:
  std::string prefix_;
  std::vector<NpyArray> arrays_;
  std::unique_ptr<ArrayCursor> pos_, id_, vel_, den_;
  uint64_t rows_ = 0, done_ = 0;
  ParticleFileInfo info_;
};

uint64_t file_size_of(const std::string& path, const std::string& prefix) {
  std::error_code ec;
  uint64_t n = std::filesystem::file_size(path, ec);
  if (ec) fail(prefix, "cannot stat: " + ec.message());
  return n;
}

bool is_positions(const NpyArray& a) { return !a.vector && a.cols == 3 && !detail::vtype_is_integer(a.type); }

uint32_t le32(const uint8_t* p) { return detail::load_raw<uint32_t>(p, std::endian::native == std::endian::big); }
uint16_t le16(const uint8_t* p) { return detail::load_raw<uint16_t>(p, std::endian::native == std::endian::big); }
uint64_t le64(const uint8_t* p) { return detail::load_raw<uint64_t>(p, std::endian::native == std::endian::big); }

}  // namespace

std::unique_ptr<ParticleReader> open_npy_reader(const std::string& path) {
  const std::string prefix = path + ": npy";
  const uint64_t size = file_size_of(path, prefix);
  NpyArray a;
  a.name = "array";
  uint64_t data_at = 0;
  {
    detail::RegionStream s(path, prefix, 0, UINT64_MAX, size_t(80) << 10);
    parse_npy_header(s, prefix, "", a);
    data_at = s.file_offset();
  }
  if (!is_positions(a))
    fail(prefix, "expected an N×3 float32/float64 array of positions, not " + std::string(detail::vtype_name(a.type)) +
                     " of shape (" + std::to_string(a.rows) + (a.vector ? "," : ", " + std::to_string(a.cols)) + ")");
  a.data_size = size - data_at;
  a.open = [path, prefix, data_at](uint64_t skip) {
    return std::make_unique<detail::RegionStream>(path, prefix, data_at + skip, UINT64_MAX, size_t(128) << 10);
  };
  std::vector<NpyArray> v{std::move(a)};
  auto r = std::make_unique<NumpyReader>(prefix, std::move(v), 0, -1, -1, -1);
  r->info_mut().format = "npy";
  return r;
}

std::unique_ptr<ParticleReader> open_npz_reader(const std::string& path, const std::string& key) {
  const std::string prefix = path + ": npz";
  const uint64_t size = file_size_of(path, prefix);
  // End of central directory: in the last 64 KiB + 22 bytes.
  const uint64_t tail = std::min<uint64_t>(size, 65536 + 22);
  std::vector<uint8_t> t(static_cast<size_t>(tail));
  {
    detail::RegionStream s(path, prefix, size - tail, size, size_t(80) << 10);
    if (!s.read(t.data(), t.size())) fail(prefix, "cannot read the zip directory");
  }
  size_t e = SIZE_MAX;
  for (size_t i = t.size() >= 22 ? t.size() - 22 + 1 : 0; i-- > 0;)
    if (std::memcmp(&t[i], "PK\x05\x06", 4) == 0) { e = i; break; }
  if (e == SIZE_MAX) fail(prefix, "no zip end-of-central-directory record (truncated or not a zip file)");
  uint64_t count = le16(&t[e + 10]), cd_size = le32(&t[e + 12]), cd_off = le32(&t[e + 16]);
  if (count == 0xFFFF || cd_size == 0xFFFFFFFF || cd_off == 0xFFFFFFFF) {
    if (e < 20 || std::memcmp(&t[e - 20], "PK\x06\x07", 4) != 0) fail(prefix, "zip64 locator missing");
    uint64_t z = le64(&t[e - 20 + 8]);
    if (z + 56 > size) fail(prefix, "zip64 end record out of range");
    uint8_t r[56];
    detail::RegionStream s(path, prefix, z, z + 56, 4096);
    if (!s.read(r, 56) || std::memcmp(r, "PK\x06\x06", 4) != 0) fail(prefix, "bad zip64 end record");
    count = le64(r + 32); cd_size = le64(r + 40); cd_off = le64(r + 48);
  }
  if (count > 100000) fail(prefix, "zip with " + std::to_string(count) + " members");
  if (cd_off > size || cd_size > size - cd_off) fail(prefix, "zip central directory out of range (truncated file?)");
  std::vector<NpyArray> arrays;
  detail::RegionStream cd(path, prefix, cd_off, cd_off + cd_size, size_t(64) << 10);
  for (uint64_t i = 0; i < count; ++i) {
    if (!cd.ensure(46) || std::memcmp(cd.data(), "PK\x01\x02", 4) != 0)
      fail(prefix, "bad zip central directory entry " + std::to_string(i) + " at byte " + std::to_string(cd.file_offset()));
    const uint8_t* h = cd.data();
    const uint16_t flags = le16(h + 8), method = le16(h + 10);
    uint64_t csize = le32(h + 20), usize = le32(h + 24), loff = le32(h + 42);
    const size_t nlen = le16(h + 28), xlen = le16(h + 30), clen = le16(h + 32);
    if (!cd.ensure(46 + nlen + xlen)) fail(prefix, "truncated zip central directory");
    h = cd.data();
    std::string name(reinterpret_cast<const char*>(h + 46), nlen);
    for (size_t x = 0; x + 4 <= xlen;) {  // zip64 extended information
      const uint8_t* f = h + 46 + nlen + x;
      const size_t id = le16(f), len = le16(f + 2);
      if (x + 4 + len > xlen) break;
      if (id == 1) {
        size_t at = 4;
        if (usize == 0xFFFFFFFF && at + 8 <= 4 + len) { usize = le64(f + at); at += 8; }
        if (csize == 0xFFFFFFFF && at + 8 <= 4 + len) { csize = le64(f + at); at += 8; }
        if (loff == 0xFFFFFFFF && at + 8 <= 4 + len) { loff = le64(f + at); at += 8; }
      }
      x += 4 + len;
    }
    cd.advance(46 + nlen + xlen);
    if (cd.skip(clen) != clen) fail(prefix, "truncated zip central directory");
    if (name.size() < 4 || name.substr(name.size() - 4) != ".npy") continue;
    if (flags & 1) fail(prefix, "member '" + shorten(name) + "' is encrypted");
    if (method != 0 && method != 8)
      fail(prefix, "member '" + shorten(name) + "' uses zip method " + std::to_string(method) +
                       " (supported: stored, deflated)");
    if (loff > size || size - loff < 30) fail(prefix, "member '" + shorten(name) + "' out of range (truncated file?)");
    uint8_t lh[30];
    {
      detail::RegionStream s(path, prefix, loff, loff + 30, 4096);
      if (!s.read(lh, 30) || std::memcmp(lh, "PK\x03\x04", 4) != 0)
        fail(prefix, "bad zip local header of '" + shorten(name) + "' at byte " + std::to_string(loff));
    }
    const uint64_t data = loff + 30 + le16(lh + 26) + le16(lh + 28);
    if (data > size || csize > size - data)
      fail(prefix, "member '" + shorten(name) + "' needs bytes past the end of the file (truncated)");
    NpyArray a;
    a.name = name.substr(0, name.size() - 4);
    const std::string where = "member '" + shorten(name) + "': ";
    const bool deflated = method == 8;
    auto open_raw = [path, prefix, data, csize, deflated](uint64_t skip) -> std::unique_ptr<detail::ByteStream> {
      if (!deflated)
        return std::make_unique<detail::RegionStream>(path, prefix, data + skip, data + csize, size_t(128) << 10);
      auto s = std::make_unique<InflateStream>(path, prefix, data, data + csize);
      if (s->skip(skip) != skip) fail(prefix, "deflated member ends early (truncated)");
      return s;
    };
    uint64_t header_bytes = 0;
    {
      auto s = open_raw(0);
      parse_npy_header(*s, prefix, where, a);
      header_bytes = s->offset();
    }
    if (usize < header_bytes) fail(prefix, where + "smaller than its header");
    a.data_size = usize - header_bytes;
    a.open = [open_raw, header_bytes](uint64_t skip) { return open_raw(header_bytes + skip); };
    arrays.push_back(std::move(a));
  }
  if (arrays.empty()) fail(prefix, "no .npy members");
  auto find = [&](std::initializer_list<const char*> names, auto ok) -> int {
    for (const char* n : names)
      for (size_t i = 0; i < arrays.size(); ++i)
        if (arrays[i].name == n && ok(arrays[i])) return int(i);
    return -1;
  };
  auto list = [&] {
    std::string s;
    for (const NpyArray& a : arrays) s += (s.empty() ? "" : ", ") + shorten(a.name);
    return s;
  };
  int pos = -1;
  if (!key.empty()) {
    for (size_t i = 0; i < arrays.size(); ++i)
      if (arrays[i].name == key) pos = int(i);
    if (pos < 0) fail(prefix, "no member '" + shorten(key) + "' (--npz-key); members: " + list());
    if (!is_positions(arrays[size_t(pos)]))
      fail(prefix, "member '" + shorten(key) + "' is not an N×3 float32/float64 array");
  } else {
    pos = find({"pos", "positions", "position", "points", "xyz", "x"}, is_positions);
    if (pos < 0) {
      for (size_t i = 0; i < arrays.size(); ++i)
        if (is_positions(arrays[i])) {
          if (pos >= 0) fail(prefix, "several N×3 arrays (" + list() + "): choose one with --npz-key");
          pos = int(i);
        }
    }
    if (pos < 0) fail(prefix, "no N×3 float array of positions among the members (" + list() + ")");
  }
  const uint64_t n = arrays[size_t(pos)].rows;
  int id = find({"id", "ids"}, [&](const NpyArray& a) { return a.cols == 1 && a.rows == n && detail::vtype_is_integer(a.type); });
  int vel = find({"velocity", "velocities", "vel", "v"},
                 [&](const NpyArray& a) { return !a.vector && a.cols == 3 && a.rows == n && int(&a - arrays.data()) != pos; });
  int den = find({"density", "densities", "rho"}, [&](const NpyArray& a) { return a.cols == 1 && a.rows == n; });
  auto r = std::make_unique<NumpyReader>(prefix, std::move(arrays), pos, id, vel, den);
  r->info_mut().format = "npz";
  return r;
}

}  // namespace surfstream
