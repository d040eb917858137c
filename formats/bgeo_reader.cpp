#include "formats/bgeo_reader.h"

#include <algorithm>
#include <bit>
#include <filesystem>
#include <system_error>
#include <vector>

#include "formats/byte_stream.h"

namespace surfstream {
namespace {

using detail::ScalarType;

constexpr bool kSwap = std::endian::native != std::endian::big;  // BGEO is big-endian

struct Column {
  size_t offset;
  ScalarType type;
  int target;  // 0..2 xyz, 3 id, 4..6 v, 7 density
};

std::string hex4(const uint8_t* m, size_t n) {
  static const char* d = "0123456789abcdef";
  std::string s;
  for (size_t i = 0; i < n; ++i) {
    if (i) s += ' ';
    s += d[m[i] >> 4];
    s += d[m[i] & 15];
  }
  return s;
}

class BgeoReader final : public ParticleReader {
 public:
  explicit BgeoReader(const std::string& path) : prefix_(path + ": bgeo"), stream_(path, prefix_) {
    uint8_t magic[4] = {};
    if (!stream_.ensure(4))
      fail("file too short for a BGEO header (" + std::to_string(stream_.available()) + " bytes)");
    std::memcpy(magic, stream_.data(), 4);
    gz_ = !stream_.direct();
    if (magic[0] == 0x7f && magic[1] == 'N' && magic[2] == 'S' && magic[3] == 'J')
      fail("unsupported BGEO variant (binary JSON / .bgeo.sc): magic 7f 4e 53 4a at byte 0");
    if (std::memcmp(magic, "Bgeo", 4) != 0)
      fail("unsupported BGEO variant (binary JSON / .bgeo.sc) or not a BGEO file: magic " + hex4(magic, 4) +
           " at byte 0, expected 42 67 65 6f (\"Bgeo\")");
    stream_.advance(4);
    uint8_t vchar = 0;
    if (!stream_.read(&vchar, 1)) fail_short("version marker");
    if (vchar != 'V') fail("expected version marker 'V' at byte 4, found byte " + hex4(&vchar, 1));
    int32_t version = read_i32("version");
    if (version != 5)
      fail("unsupported BGEO version " + std::to_string(version) + " at byte 5 (only version 5 is supported)");
    int32_t counts[8];
    static const char* names[8] = {"nPoints", "nPrims", "nPointGroups", "nPrimGroups",
                                   "nPointAttrib", "nVertexAttrib", "nPrimAttrib", "nAttrib"};
    for (int i = 0; i < 8; ++i) {
      uint64_t at = stream_.offset();
      counts[i] = read_i32(names[i]);
      if (counts[i] < 0)
        fail("negative " + std::string(names[i]) + " " + std::to_string(counts[i]) + " at byte " + std::to_string(at));
    }
    n_points_ = uint64_t(counts[0]);
    int32_t n_attr = counts[4];
    if (n_attr > 65535) fail("absurd nPointAttrib " + std::to_string(n_attr) + " at byte 25");

    std::vector<Column> cols = {{0, ScalarType::f32, 0}, {4, ScalarType::f32, 1}, {8, ScalarType::f32, 2}};
    size_t rec = 16;  // x y z w
    for (int32_t a = 0; a < n_attr; ++a) {
      uint64_t at = stream_.offset();
      uint16_t len = read_u16("attribute name length");
      if (len == 0) fail("empty point attribute name at byte " + std::to_string(at));
      std::string name(len, '\0');
      if (!stream_.read(name.data(), len)) fail_short("attribute name");
      for (char& c : name)
        if (static_cast<unsigned char>(c) < 32 || c == 127) c = '?';
      uint16_t comps = read_u16("attribute size");
      uint64_t type_at = stream_.offset();
      int32_t type = read_i32("attribute type");
      if (type == 4)
        fail("point attribute '" + name + "' has type 4 (index/string) at byte " + std::to_string(type_at) +
             ", which is unsupported");
      if (type != 0 && type != 1 && type != 5)
        fail("unknown type " + std::to_string(type) + " for point attribute '" + name + "' at byte " +
             std::to_string(type_at) + " (supported: 0 float, 1 int, 5 vector)");
      if (stream_.skip(uint64_t(comps) * 4) != uint64_t(comps) * 4) fail_short("attribute defaults");
      bool is_float = type == 0 || type == 5;
      ScalarType st = is_float ? ScalarType::f32 : ScalarType::i32;
      if (name == "id" && type == 1 && comps == 1 && !attrs_.id) {
        attrs_.id = true;
        cols.push_back({rec, st, 3});
      } else if ((name == "v" || name == "velocity") && is_float && comps == 3 && !attrs_.velocity) {
        attrs_.velocity = true;
        for (int c = 0; c < 3; ++c) cols.push_back({rec + 4 * size_t(c), st, 4 + c});
      } else if (name == "density" && is_float && comps == 1 && !attrs_.density) {
        attrs_.density = true;
        cols.push_back({rec, st, 7});
      }
      rec += 4 * size_t(comps);
    }
    cols_ = std::move(cols);
    stride_ = rec;
    points_at_ = stream_.offset();

    // Impossible counts are rejected up front: exactly for plain files, by deflate's maximum
    // ratio (1032:1) for gzip files (an exact check happens at end of data).
    std::error_code ec;
    uint64_t file_size = std::filesystem::file_size(path, ec);
    if (!ec) {
      uint64_t need = detail::add_sat(points_at_, detail::mul_sat(n_points_, stride_));
      if (!gz_ && need > file_size)
        fail("header declares " + std::to_string(n_points_) + " points of " + std::to_string(stride_) +
             " bytes from byte " + std::to_string(points_at_) + " (" + std::to_string(need) +
             " bytes) but the file has only " + std::to_string(file_size) + " bytes");
      uint64_t bound = detail::add_sat(detail::mul_sat(file_size, 1032), 1 << 16);
      if (gz_ && need > bound)
        fail("header declares " + std::to_string(n_points_) + " points (" + std::to_string(need) +
             " decompressed bytes), impossible for a gzip file of " + std::to_string(file_size) + " bytes");
    }
    info_.format = "bgeo";
    info_.declared_count = int64_t(n_points_);
    info_.attributes = attrs_;
  }

  const ParticleFileInfo& info() const override { return info_; }

  /// Uncompressed files only: the point records have a fixed stride from points_at_.
  bool select_range(uint64_t first, uint64_t count) override {
    if (gz_ || done_ != 0 || first > n_points_ || count > n_points_ - first ||
        !stream_.seek_forward(points_at_ + first * stride_))
      return false;
    done_ = first;
    end_ = first + count;
    return true;
  }

  size_t read(ParticleBlock& b, size_t max_count) override {
    b.clear();
    uint64_t left = std::min(n_points_, end_) - done_;
    size_t goal = size_t(left < max_count ? left : max_count);
    if (goal == 0) return 0;
    b.x.resize(goal); b.y.resize(goal); b.z.resize(goal);
    if (attrs_.id) b.id.resize(goal);
    if (attrs_.velocity) { b.vx.resize(goal); b.vy.resize(goal); b.vz.resize(goal); }
    if (attrs_.density) b.density.resize(goal);
    size_t n = 0;
    while (n < goal) {
      if (!stream_.ensure(stride_))
        fail(std::string("truncated point data at ") + (gz_ ? "decompressed byte " : "byte ") +
             std::to_string(stream_.offset()) + " (expected " + std::to_string(n_points_) + " points, got " +
             std::to_string(done_ + n) + ")");
      size_t k = stream_.available() / stride_;
      if (k > goal - n) k = goal - n;
      // Decode ~64 KiB of records at a time: every column pass then reads cache-resident bytes.
      const size_t piece = std::max<size_t>(1, (size_t(64) << 10) / stride_);
      if (k > piece) k = piece;
      const uint8_t* base = stream_.data();
      for (const Column& c : cols_) {
        const uint8_t* p = base + c.offset;
        switch (c.target) {
          case 0: decode(c, p, k, b.x.data() + n); break;
          case 1: decode(c, p, k, b.y.data() + n); break;
          case 2: decode(c, p, k, b.z.data() + n); break;
          case 3: decode(c, p, k, b.id.data() + n); break;
          case 4: decode(c, p, k, b.vx.data() + n); break;
          case 5: decode(c, p, k, b.vy.data() + n); break;
          case 6: decode(c, p, k, b.vz.data() + n); break;
          case 7: decode(c, p, k, b.density.data() + n); break;
        }
      }
      stream_.advance(k * stride_);
      n += k;
    }
    done_ += goal;
    return goal;
  }

 private:
  template <class Out>
  void decode(const Column& c, const uint8_t* p, size_t k, Out* dst) const {
    if (c.type == ScalarType::f32) detail::decode_column_t<float, kSwap>(p, stride_, k, dst);
    else detail::decode_column_t<int32_t, kSwap>(p, stride_, k, dst);
  }

  [[noreturn]] void fail(const std::string& what) const { detail::fail(prefix_, what); }
  [[noreturn]] void fail_short(const char* what) const {
    fail(std::string("truncated header: ") + what + " at " + (gz_ ? "decompressed byte " : "byte ") +
         std::to_string(stream_.offset()));
  }
  int32_t read_i32(const char* what) {
    if (!stream_.ensure(4)) fail_short(what);
    int32_t v = detail::load_raw<int32_t>(stream_.data(), kSwap);
    stream_.advance(4);
    return v;
  }
  uint16_t read_u16(const char* what) {
    if (!stream_.ensure(2)) fail_short(what);
    uint16_t v = detail::load_raw<uint16_t>(stream_.data(), kSwap);
    stream_.advance(2);
    return v;
  }

  std::string prefix_;
  detail::GzByteStream stream_;
  bool gz_ = false;
  uint64_t n_points_ = 0, done_ = 0;
  uint64_t end_ = UINT64_MAX;  // select_range: the point after the last one read
  uint64_t points_at_ = 0;
  size_t stride_ = 16;
  std::vector<Column> cols_;
  AttributeSet attrs_;
  ParticleFileInfo info_;
};

}  // namespace

std::unique_ptr<ParticleReader> open_bgeo_reader(const std::string& path) {
  return std::make_unique<BgeoReader>(path);
}

}  // namespace surfstream
