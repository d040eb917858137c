#include "formats/ply_reader.h"

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <system_error>
#include <vector>

#include "formats/byte_stream.h"

namespace surfstream {
namespace {

using detail::ScalarType;
using detail::scalar_size;

enum class PlyFormat { ascii, binary_le, binary_be };

struct Prop {
  std::string name;
  bool list = false;
  ScalarType type = ScalarType::f32;        // item type for lists
  ScalarType count_type = ScalarType::u8;   // lists only
  size_t offset = 0;                        // byte offset in a fixed-size record
  int target = -1;                          // Target slot, vertex element only
};

struct Element {
  std::string name;
  uint64_t count = 0;
  std::vector<Prop> props;
  bool fixed = true;       // no list properties
  size_t stride = 0;       // record size when fixed
  uint64_t min_size = 0;   // lower bound of one record's size (binary) or text (ascii)
};

enum Target { T_X, T_Y, T_Z, T_ID, T_VX, T_VY, T_VZ, T_DEN, T_COUNT };

bool parse_type(std::string_view s, ScalarType& t) {
  if (s == "char" || s == "int8") t = ScalarType::i8;
  else if (s == "uchar" || s == "uint8") t = ScalarType::u8;
  else if (s == "short" || s == "int16") t = ScalarType::i16;
  else if (s == "ushort" || s == "uint16") t = ScalarType::u16;
  else if (s == "int" || s == "int32") t = ScalarType::i32;
  else if (s == "uint" || s == "uint32") t = ScalarType::u32;
  else if (s == "float" || s == "float32") t = ScalarType::f32;
  else if (s == "double" || s == "float64") t = ScalarType::f64;
  else return false;
  return true;
}

std::vector<std::string_view> split_ws(std::string_view s) {
  std::vector<std::string_view> out;
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && (s[i] == ' ' || s[i] == '\t' || s[i] == '\r')) ++i;
    size_t b = i;
    while (i < s.size() && !(s[i] == ' ' || s[i] == '\t' || s[i] == '\r')) ++i;
    if (i > b) out.push_back(s.substr(b, i - b));
  }
  return out;
}

// Next whitespace-separated token of `s` starting at `pos`; empty at end of line.
inline std::string_view next_token(std::string_view s, size_t& pos) {
  size_t n = s.size(), i = pos;
  while (i < n && (s[i] == ' ' || s[i] == '\t')) ++i;
  size_t b = i;
  while (i < n && s[i] != ' ' && s[i] != '\t') ++i;
  pos = i;
  return s.substr(b, i - b);
}

inline bool parse_double(std::string_view tok, double& v) {
  const char* b = tok.data();
  const char* e = b + tok.size();
  if (b < e && *b == '+') ++b;
  auto r = std::from_chars(b, e, v);
  return r.ec == std::errc() && r.ptr == e && b < e;
}

inline bool parse_int(std::string_view tok, int64_t& v) {
  const char* b = tok.data();
  const char* e = b + tok.size();
  if (b < e && *b == '+') ++b;
  auto r = std::from_chars(b, e, v);
  if (r.ec == std::errc() && r.ptr == e && b < e) return true;
  double d;
  if (parse_double(tok, d) && std::isfinite(d) && d == std::floor(d) && std::fabs(d) < 9.2e18) {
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

class PlyReader final : public ParticleReader {
 public:
  explicit PlyReader(const std::string& path) : prefix_(path + ": ply"), stream_(path, prefix_) {
    parse_header();
    std::error_code ec;
    uint64_t file_size = std::filesystem::file_size(path, ec);
    if (!ec) check_size(file_size);
    for (size_t e = 0; e < vertex_index_; ++e) skip_element(elements_[e]);
  }

  const ParticleFileInfo& info() const override { return info_; }

  bool select_range(uint64_t first, uint64_t count) override {
    const Element& v = elements_[vertex_index_];
    if (format_ == PlyFormat::ascii || !v.fixed || done_ != 0 || first > v.count ||
        count > v.count - first || !stream_.seek_forward(stream_.offset() + first * v.stride))
      return false;
    done_ = first;
    end_ = first + count;
    return true;
  }

  size_t read(ParticleBlock& block, size_t max_count) override {
    block.clear();
    const Element& v = elements_[vertex_index_];
    uint64_t left = std::min(v.count, end_) - done_;
    size_t goal = size_t(left < max_count ? left : max_count);
    if (goal == 0) return 0;
    const AttributeSet& a = info_.attributes;
    block.x.resize(goal); block.y.resize(goal); block.z.resize(goal);
    if (a.id) block.id.resize(goal);
    if (a.velocity) { block.vx.resize(goal); block.vy.resize(goal); block.vz.resize(goal); }
    if (a.density) block.density.resize(goal);
    if (format_ == PlyFormat::ascii) read_ascii(block, goal);
    else if (v.fixed) read_binary_fixed(block, goal);
    else read_binary_records(block, goal);
    done_ += goal;
    return goal;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { detail::fail(prefix_, what); }
  [[noreturn]] void fail_header(const std::string& what) const {
    fail(what + " in header line " + std::to_string(line_));
  }

  // ---------------------------------------------------------------------------- header
  void parse_header() {
    std::string_view line;
    auto st = stream_.read_line(line, 4096);
    line_ = 1;
    if (st != detail::ByteStream::LineStatus::ok || line != "ply")
      fail("not a PLY file (missing 'ply' magic at byte 0)");
    bool have_format = false;
    for (;;) {
      st = stream_.read_line(line, 65536);
      ++line_;
      if (st == detail::ByteStream::LineStatus::eof) fail("header ends without 'end_header' at line " + std::to_string(line_));
      if (st == detail::ByteStream::LineStatus::too_long) fail_header("line longer than 64 KiB (garbage header?)");
      if (line_ > 100000) fail_header("more than 100000 lines (garbage header?)");
      auto tok = split_ws(line);
      if (tok.empty()) continue;
      if (tok[0] != "end_header" && !stream_.line_terminated())
        fail("header ends without 'end_header' at line " + std::to_string(line_) + " (truncated file?)");
      std::string_view kw = tok[0];
      if (kw == "comment" || kw == "obj_info") continue;
      if (kw == "end_header") break;
      if (kw == "format") {
        if (tok.size() != 3) fail_header("malformed 'format' line");
        if (tok[1] == "ascii") format_ = PlyFormat::ascii;
        else if (tok[1] == "binary_little_endian") format_ = PlyFormat::binary_le;
        else if (tok[1] == "binary_big_endian") format_ = PlyFormat::binary_be;
        else fail_header("unknown format '" + shorten(tok[1]) + "'");
        have_format = true;
      } else if (kw == "element") {
        if (tok.size() != 3) fail_header("malformed 'element' line");
        Element e;
        e.name = std::string(tok[1]);
        int64_t c = 0;
        const char* b = tok[2].data();
        auto r = std::from_chars(b, b + tok[2].size(), c);
        if (r.ec != std::errc() || r.ptr != b + tok[2].size() || c < 0)
          fail_header("invalid count '" + shorten(tok[2]) + "' for element '" + e.name + "'");
        e.count = uint64_t(c);
        elements_.push_back(std::move(e));
      } else if (kw == "property") {
        if (elements_.empty()) fail_header("'property' before any 'element'");
        Prop p;
        if (tok.size() == 3) {
          if (!parse_type(tok[1], p.type)) fail_header("unknown property type '" + shorten(tok[1]) + "'");
          p.name = std::string(tok[2]);
        } else if (tok.size() == 5 && tok[1] == "list") {
          p.list = true;
          if (!parse_type(tok[2], p.count_type) || !detail::scalar_is_integer(p.count_type))
            fail_header("invalid list count type '" + shorten(tok[2]) + "'");
          if (!parse_type(tok[3], p.type)) fail_header("unknown list item type '" + shorten(tok[3]) + "'");
          p.name = std::string(tok[4]);
        } else {
          fail_header("malformed 'property' line");
        }
        elements_.back().props.push_back(std::move(p));
      } else {
        fail_header("unknown keyword '" + shorten(kw) + "' (garbage header?)");
      }
    }
    header_end_ = stream_.offset();
    if (!have_format) fail("header has no 'format' line");
    const char* fname = format_ == PlyFormat::ascii       ? "ascii"
                        : format_ == PlyFormat::binary_le ? "binary_little_endian"
                                                          : "binary_big_endian";
    swap_ = (format_ == PlyFormat::binary_le) != (std::endian::native == std::endian::little);
    if (format_ == PlyFormat::ascii) swap_ = false;

    vertex_index_ = elements_.size();
    for (size_t i = 0; i < elements_.size(); ++i) {
      Element& e = elements_[i];
      size_t off = 0;
      e.min_size = 0;
      for (Prop& p : e.props) {
        if (p.list) e.fixed = false;
        p.offset = off;
        size_t sz = scalar_size(p.list ? p.count_type : p.type);
        off += sz;
        e.min_size += format_ == PlyFormat::ascii ? 2 : sz;
      }
      e.stride = off;
      if (e.name == "vertex" && vertex_index_ == elements_.size()) vertex_index_ = i;
    }
    if (vertex_index_ == elements_.size()) fail("header has no 'vertex' element");
    Element& v = elements_[vertex_index_];
    auto bind = [&](const char* name, int target) {
      for (Prop& p : v.props)
        if (p.name == name) {
          if (p.target >= 0) continue;
          if (p.list) fail(std::string("vertex property '") + name + "' is a list, expected a scalar");
          for (Prop& q : v.props)  // first binding wins
            if (q.target == target) return;
          p.target = target;
          return;
        }
    };
    bind("x", T_X); bind("y", T_Y); bind("z", T_Z);
    for (int t : {T_X, T_Y, T_Z})
      if (!has_target(t))
        fail(std::string("vertex element has no '") + "xyz"[t] + "' property (format " + fname + ")");
    for (Prop& p : v.props)
      if (!p.list && p.name == "id" && detail::scalar_is_integer(p.type)) { p.target = T_ID; break; }
    bind("vx", T_VX); bind("vy", T_VY); bind("vz", T_VZ);
    if (!(has_target(T_VX) && has_target(T_VY) && has_target(T_VZ))) {
      unbind(T_VX); unbind(T_VY); unbind(T_VZ);
      bind("velocity_x", T_VX); bind("velocity_y", T_VY); bind("velocity_z", T_VZ);
      if (!(has_target(T_VX) && has_target(T_VY) && has_target(T_VZ))) {
        unbind(T_VX); unbind(T_VY); unbind(T_VZ);
      }
    }
    bind("density", T_DEN);
    if (!has_target(T_DEN)) bind("rho", T_DEN);

    info_.format = "ply";
    info_.declared_count = int64_t(v.count);
    info_.attributes.id = has_target(T_ID);
    info_.attributes.velocity = has_target(T_VX);
    info_.attributes.density = has_target(T_DEN);
    for (const Prop& p : v.props)
      if (p.target >= 0) bound_.push_back(&p - v.props.data());
  }

  bool has_target(int t) const {
    for (const Prop& p : elements_[vertex_index_].props)
      if (p.target == t) return true;
    return false;
  }
  void unbind(int t) {
    for (Prop& p : elements_[vertex_index_].props)
      if (p.target == t) p.target = -1;
  }

  void check_size(uint64_t file_size) const {
    uint64_t avail = file_size > header_end_ ? file_size - header_end_ : 0;
    uint64_t need = 0;
    for (size_t i = 0; i <= vertex_index_; ++i) {
      const Element& e = elements_[i];
      need = detail::add_sat(need, detail::mul_sat(e.count, e.min_size));
    }
    // ascii: the very last value needs no separator.
    if (format_ == PlyFormat::ascii && need > 0) need -= 1;
    if (need > avail) {
      const Element& v = elements_[vertex_index_];
      fail("header declares " + std::to_string(v.count) + " vertices needing at least " +
           (need == UINT64_MAX ? std::string("2^64") : std::to_string(need)) +
           " bytes through element 'vertex', but only " + std::to_string(avail) +
           " bytes follow the header at byte " + std::to_string(header_end_) + " (file size " +
           std::to_string(file_size) + ")");
    }
  }

  // ---------------------------------------------------------------------------- skipping
  void skip_element(const Element& e) {
    if (format_ == PlyFormat::ascii) {
      for (uint64_t i = 0; i < e.count; ++i) {
        std::string_view line;
        if (!next_data_line(line))
          fail("truncated '" + e.name + "' element data at line " + std::to_string(line_ + 1) + " (expected " +
               std::to_string(e.count) + " items, got " + std::to_string(i) + ")");
      }
      return;
    }
    if (e.fixed) {
      uint64_t bytes = detail::mul_sat(e.count, e.stride);
      uint64_t start = stream_.offset();
      uint64_t got = stream_.skip(bytes);
      if (got != bytes)
        fail("truncated '" + e.name + "' element data at byte " + std::to_string(start + got) + " (expected " +
             std::to_string(e.count) + " items, got " + std::to_string(e.stride ? got / e.stride : 0) + ")");
      return;
    }
    for (uint64_t i = 0; i < e.count; ++i)
      if (!walk_record(e, nullptr, nullptr))
        fail("truncated '" + e.name + "' element data at byte " + std::to_string(stream_.offset()) +
             " (expected " + std::to_string(e.count) + " items, got " + std::to_string(i) + ")");
  }

  // One binary record with list properties; stores bound targets into vals/id when given.
  // Returns false at end of stream.
  bool walk_record(const Element& e, double* vals, int64_t* id) {
    for (const Prop& p : e.props) {
      if (p.list) {
        size_t cs = scalar_size(p.count_type);
        if (!stream_.ensure(cs)) return false;
        int64_t n = detail::load_as_int(p.count_type, swap_, stream_.data());
        if (n < 0)
          fail("negative list count " + std::to_string(n) + " for property '" + p.name + "' at byte " +
               std::to_string(stream_.offset()));
        stream_.advance(cs);
        uint64_t bytes = uint64_t(n) * scalar_size(p.type);
        if (stream_.skip(bytes) != bytes) return false;
      } else {
        size_t sz = scalar_size(p.type);
        if (!stream_.ensure(sz)) return false;
        if (p.target >= 0 && vals) {
          if (p.target == T_ID) *id = detail::load_as_int(p.type, swap_, stream_.data());
          else vals[p.target] = detail::load_as_double(p.type, swap_, stream_.data());
        }
        stream_.advance(sz);
      }
    }
    return true;
  }

  // ---------------------------------------------------------------------------- vertex data
  [[noreturn]] void fail_truncated_binary(uint64_t got) const {
    fail("truncated vertex data at byte " + std::to_string(stream_.offset()) + " (expected " +
         std::to_string(elements_[vertex_index_].count) + " vertices, got " + std::to_string(got) + ")");
  }

  static void store(ParticleBlock& b, size_t i, const double* vals, int64_t id, const AttributeSet& a) {
    b.x[i] = vals[T_X]; b.y[i] = vals[T_Y]; b.z[i] = vals[T_Z];
    if (a.id) b.id[i] = id;
    if (a.velocity) { b.vx[i] = float(vals[T_VX]); b.vy[i] = float(vals[T_VY]); b.vz[i] = float(vals[T_VZ]); }
    if (a.density) b.density[i] = float(vals[T_DEN]);
  }

  void read_binary_fixed(ParticleBlock& b, size_t goal) {
    const Element& v = elements_[vertex_index_];
    const size_t stride = v.stride;
    size_t n = 0;
    while (n < goal) {
      if (!stream_.ensure(stride)) fail_truncated_binary(done_ + n);
      size_t k = stream_.available() / stride;
      if (k > goal - n) k = goal - n;
      // Decode ~64 KiB of records at a time: every column pass then reads cache-resident bytes.
      const size_t piece = std::max<size_t>(1, (size_t(64) << 10) / stride);
      if (k > piece) k = piece;
      const uint8_t* base = stream_.data();
      for (size_t pi : bound_) {
        const Prop& p = v.props[pi];
        const uint8_t* col = base + p.offset;
        switch (p.target) {
          case T_X: detail::decode_column(p.type, swap_, col, stride, k, b.x.data() + n); break;
          case T_Y: detail::decode_column(p.type, swap_, col, stride, k, b.y.data() + n); break;
          case T_Z: detail::decode_column(p.type, swap_, col, stride, k, b.z.data() + n); break;
          case T_ID: detail::decode_column(p.type, swap_, col, stride, k, b.id.data() + n); break;
          case T_VX: detail::decode_column(p.type, swap_, col, stride, k, b.vx.data() + n); break;
          case T_VY: detail::decode_column(p.type, swap_, col, stride, k, b.vy.data() + n); break;
          case T_VZ: detail::decode_column(p.type, swap_, col, stride, k, b.vz.data() + n); break;
          case T_DEN: detail::decode_column(p.type, swap_, col, stride, k, b.density.data() + n); break;
          default: break;
        }
      }
      stream_.advance(k * stride);
      n += k;
    }
  }

  void read_binary_records(ParticleBlock& b, size_t goal) {
    const Element& v = elements_[vertex_index_];
    const AttributeSet& a = info_.attributes;
    double vals[T_COUNT] = {};
    int64_t id = 0;
    for (size_t i = 0; i < goal; ++i) {
      uint64_t start = stream_.offset();
      if (!walk_record(v, vals, &id)) {
        fail("truncated vertex data at byte " + std::to_string(start) + " (expected " + std::to_string(v.count) +
             " vertices, got " + std::to_string(done_ + i) + ")");
      }
      store(b, i, vals, id, a);
    }
  }

  // Next non-blank ascii line; false at end of file.
  bool next_data_line(std::string_view& line) {
    for (;;) {
      auto st = stream_.read_line(line, 1 << 20);
      if (st == detail::ByteStream::LineStatus::eof) return false;
      ++line_;
      if (st == detail::ByteStream::LineStatus::too_long) fail("line " + std::to_string(line_) + " longer than 1 MiB");
      for (char c : line)
        if (c != ' ' && c != '\t') return true;
    }
  }

  void read_ascii(ParticleBlock& b, size_t goal) {
    const Element& v = elements_[vertex_index_];
    const AttributeSet& a = info_.attributes;
    double vals[T_COUNT] = {};
    int64_t id = 0;
    for (size_t i = 0; i < goal; ++i) {
      cur_ = i;
      std::string_view line;
      if (!next_data_line(line))
        fail("truncated vertex data at line " + std::to_string(line_ + 1) + " (expected " + std::to_string(v.count) +
             " vertices, got " + std::to_string(done_ + i) + ")");
      size_t pos = 0;
      for (const Prop& p : v.props) {
        if (p.list) {
          std::string_view tok = next_token(line, pos);
          int64_t cnt;
          if (tok.empty()) fail_missing(p);
          if (!parse_int(tok, cnt) || cnt < 0) fail_value(tok, p, "invalid list count");
          for (int64_t j = 0; j < cnt; ++j) {
            std::string_view item = next_token(line, pos);
            double d;
            if (item.empty()) fail_missing(p);
            if (!parse_double(item, d)) fail_value(item, p, "non-numeric value");
          }
          continue;
        }
        std::string_view tok = next_token(line, pos);
        if (tok.empty()) fail_missing(p);
        if (p.target == T_ID) {
          if (!parse_int(tok, id)) fail_value(tok, p, "non-integer value");
        } else {
          double d;
          if (!parse_double(tok, d)) fail_value(tok, p, "non-numeric value");
          if (p.target >= 0) vals[p.target] = d;
        }
      }
      std::string_view extra = next_token(line, pos);
      if (!extra.empty())
        fail("unexpected extra value '" + shorten(extra) + "' in vertex data at line " + std::to_string(line_) +
             " (vertex has " + std::to_string(v.props.size()) + " properties)");
      store(b, i, vals, id, a);
    }
  }

  [[noreturn]] void fail_missing(const Prop& p) {
    if (!stream_.line_terminated())
      fail("truncated vertex data at line " + std::to_string(line_) + " (expected " +
           std::to_string(elements_[vertex_index_].count) + " vertices, got " + std::to_string(done_ + cur_) +
           "; last line incomplete)");
    fail("missing value for property '" + p.name + "' in vertex data at line " + std::to_string(line_));
  }
  [[noreturn]] void fail_value(std::string_view tok, const Prop& p, const char* what) const {
    fail(std::string(what) + " '" + shorten(tok) + "' for property '" + p.name + "' at line " +
         std::to_string(line_));
  }

  std::string prefix_;
  detail::FileByteStream stream_;
  PlyFormat format_ = PlyFormat::ascii;
  bool swap_ = false;
  std::vector<Element> elements_;
  size_t vertex_index_ = 0;
  std::vector<size_t> bound_;  // indices of vertex props with a target
  uint64_t header_end_ = 0;
  uint64_t line_ = 0;          // lines consumed so far (ascii line numbers are 1-based)
  uint64_t done_ = 0;
  uint64_t end_ = UINT64_MAX;  // select_range: the vertex after the last one read
  size_t cur_ = 0;             // index within the current ascii block (for messages)
  ParticleFileInfo info_;
};

}  // namespace

std::unique_ptr<ParticleReader> open_ply_reader(const std::string& path) {
  return std::make_unique<PlyReader>(path);
}

}  // namespace surfstream
