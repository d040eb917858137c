#include "formats/vtk_legacy_reader.h"

#include <algorithm>
#include <bit>
#include <cctype>
#include <charconv>
#include <cstring>
#include <filesystem>
#include <optional>
#include <system_error>
#include <type_traits>
#include <vector>

#include "formats/region_stream.h"

namespace surfstream {
namespace {

using detail::VType;
using detail::vtype_size;

constexpr size_t kScanBuffer = size_t(64) << 10;  // header scan buffer; binary arrays are seeked past
constexpr bool kSwap = std::endian::native != std::endian::big;  // legacy VTK binary is big-endian

std::string lower(std::string_view s) {
  std::string o(s);
  for (char& c : o) c = char(std::tolower(static_cast<unsigned char>(c)));
  return o;
}

std::vector<std::string_view> split_ws(std::string_view s) {
  std::vector<std::string_view> out;
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && detail::is_space(uint8_t(s[i]))) ++i;
    size_t b = i;
    while (i < s.size() && !detail::is_space(uint8_t(s[i]))) ++i;
    if (i > b) out.push_back(s.substr(b, i - b));
  }
  return out;
}

bool parse_u64(std::string_view s, uint64_t& v) {
  int64_t x;
  const char* b = s.data();
  auto r = std::from_chars(b, b + s.size(), x);
  if (r.ec != std::errc() || r.ptr != b + s.size() || x < 0) return false;
  v = uint64_t(x);
  return true;
}

// Legacy type names (lower-cased). `bit` is packed 8 per byte.
bool parse_type(const std::string& s, VType& t, bool& bit) {
  bit = false;
  if (s == "bit") { t = VType::u8; bit = true; }
  else if (s == "unsigned_char" || s == "vtktypeuint8") t = VType::u8;
  else if (s == "char" || s == "signed_char" || s == "vtktypeint8") t = VType::i8;
  else if (s == "unsigned_short" || s == "vtktypeuint16") t = VType::u16;
  else if (s == "short" || s == "vtktypeint16") t = VType::i16;
  else if (s == "unsigned_int" || s == "vtktypeuint32") t = VType::u32;
  else if (s == "int" || s == "vtktypeint32" || s == "vtkidtype") t = VType::i32;  // vtkIdType is written as int
  else if (s == "unsigned_long" || s == "unsigned_long_long" || s == "vtktypeuint64") t = VType::u64;
  else if (s == "long" || s == "long_long" || s == "vtktypeint64") t = VType::i64;
  else if (s == "float" || s == "vtktypefloat32") t = VType::f32;
  else if (s == "double" || s == "vtktypefloat64") t = VType::f64;
  else return false;
  return true;
}

struct Array {
  std::string what;    // for messages: "POINTS", "SCALARS 'id'", ...
  VType type = VType::f32;
  bool bit = false;
  uint64_t ncomp = 1, tuples = 0;
  uint64_t offset = 0;  // file offset of the first data byte (ASCII: where the token scan starts)
  uint64_t lines = 0;   // ASCII: newlines before `offset`
};

enum Slot { S_POS, S_ID, S_VEL, S_DEN, S_COUNT };

// One streaming cursor over one array.
struct Cursor {
  Array a;
  std::unique_ptr<detail::RegionStream> s;
  uint64_t line = 0;
};

class VtkLegacyReader final : public ParticleReader {
 public:
  explicit VtkLegacyReader(const std::string& path) : path_(path), prefix_(path + ": vtk") {
    {
      std::error_code ec;
      file_size_ = std::filesystem::file_size(path, ec);
      if (ec) file_size_ = UINT64_MAX;
      scan_ = std::make_unique<detail::RegionStream>(path, prefix_, 0, UINT64_MAX, kScanBuffer);
      parse();
      scan_.reset();
    }
    if (!slots_[S_POS]) fail("no POINTS in file");
    info_.format = "vtk";
    info_.declared_count = int64_t(n_points_);
    info_.attributes.id = bool(slots_[S_ID]);
    info_.attributes.velocity = bool(slots_[S_VEL]);
    info_.attributes.density = bool(slots_[S_DEN]);
    for (int s = 0; s < S_COUNT; ++s)
      if (slots_[s] && n_points_ > 0) {
        const Array& a = arrays_[slots_[s] - 1];
        cur_[s].a = a;
        cur_[s].s = std::make_unique<detail::RegionStream>(path_, prefix_, a.offset);
        cur_[s].line = a.lines;
      }
  }

  const ParticleFileInfo& info() const override { return info_; }

  size_t read(ParticleBlock& b, size_t max_count) override {
    b.clear();
    uint64_t left = n_points_ - done_;
    size_t goal = size_t(left < max_count ? left : max_count);
    if (goal == 0) return 0;
    const AttributeSet& a = info_.attributes;
    b.x.resize(goal); b.y.resize(goal); b.z.resize(goal);
    if (a.id) b.id.resize(goal);
    if (a.velocity) { b.vx.resize(goal); b.vy.resize(goal); b.vz.resize(goal); }
    if (a.density) b.density.resize(goal);
    double* pos[3] = {b.x.data(), b.y.data(), b.z.data()};
    fill(cur_[S_POS], goal, pos, 3);
    if (a.id) { int64_t* o[1] = {b.id.data()}; fill(cur_[S_ID], goal, o, 1); }
    if (a.velocity) { float* o[3] = {b.vx.data(), b.vy.data(), b.vz.data()}; fill(cur_[S_VEL], goal, o, 3); }
    if (a.density) { float* o[1] = {b.density.data()}; fill(cur_[S_DEN], goal, o, 1); }
    done_ += goal;
    return goal;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { detail::fail(prefix_, what); }
  std::string where() const {
    return binary_ && data_seen_ ? "at byte " + std::to_string(line_start_)
                                 : "at line " + std::to_string(line_) + " (byte " + std::to_string(line_start_) + ")";
  }
  [[noreturn]] void fail_line(const std::string& what) const { fail(what + " " + where()); }

  // ------------------------------------------------------------------------------ header scan
  // Next non-blank line (leading whitespace skipped); false at end of file.
  bool next_line(std::string_view& line) {
    detail::RegionStream& s = *scan_;
    for (;;) {
      if (!s.ensure(1)) return false;
      const uint8_t* p = s.data();
      size_t avail = s.available(), i = 0;
      while (i < avail && detail::is_space(p[i])) {
        if (p[i] == '\n') ++line_;
        ++i;
      }
      s.advance(i);
      if (i < avail) break;
    }
    return raw_line(line);
  }
  bool raw_line(std::string_view& line) {
    line_start_ = scan_->file_offset();
    auto st = scan_->read_line(line, 4096);
    if (st == detail::ByteStream::LineStatus::eof) return false;
    ++line_;
    if (st == detail::ByteStream::LineStatus::too_long)
      fail("header line longer than 4 KiB (garbage, or binary data of a wrong size?) at byte " +
           std::to_string(line_start_));
    return true;
  }

  void parse() {
    std::string_view line;
    if (!raw_line(line)) fail("empty file");
    std::string l0 = lower(line);
    const std::string magic = "# vtk datafile version";
    if (l0.compare(0, magic.size(), magic) != 0)
      fail("not a legacy VTK file (missing '# vtk DataFile Version' at byte 0)");
    {
      auto tok = split_ws(std::string_view(l0).substr(magic.size()));
      int major = -1, minor = 0;
      if (!tok.empty()) {
        std::string_view v = tok[0];
        auto r = std::from_chars(v.data(), v.data() + v.size(), major);
        if (r.ptr < v.data() + v.size() && *r.ptr == '.')
          std::from_chars(r.ptr + 1, v.data() + v.size(), minor);
      }
      if (major < 1 || major > 5 || (major == 5 && minor > 1))
        fail("unsupported legacy VTK version '" + detail::shorten(tok.empty() ? "" : tok[0]) +
             "' at line 1 (supported: 2.0 to 5.1)");
      version5_ = major >= 5;
    }
    if (!raw_line(line)) fail("truncated header: no title line (line 2)");
    if (!next_line(line)) fail("truncated header: no ASCII/BINARY line");
    {
      std::string f = lower(split_ws(line).empty() ? "" : split_ws(line)[0]);
      if (f == "ascii") binary_ = false;
      else if (f == "binary") binary_ = true;
      else fail_line("expected ASCII or BINARY, found '" + detail::shorten(line) + "'");
    }
    bool have_dataset = false;
    int section = 0;  // 0: dataset, 1: POINT_DATA, 2: CELL_DATA
    uint64_t section_count = 0;
    while (next_line(line)) {
      auto tok = split_ws(line);
      std::string kw = lower(tok[0]);
      auto need = [&](size_t n) {
        if (tok.size() < n) fail_line("malformed '" + detail::shorten(tok[0]) + "' line");
      };
      auto count = [&](size_t i) {
        uint64_t v;
        if (!parse_u64(tok[i], v)) fail_line("invalid count '" + detail::shorten(tok[i]) + "'");
        return v;
      };
      auto type = [&](size_t i, Array& a) {
        if (!parse_type(lower(tok[i]), a.type, a.bit))
          fail_line("unsupported data type '" + detail::shorten(tok[i]) + "'");
      };
      if (kw == "dataset") {
        need(2);
        std::string t = lower(tok[1]);
        if (t != "polydata" && t != "unstructured_grid")
          fail_line("unsupported DATASET " + detail::shorten(tok[1]) + " (supported: POLYDATA, UNSTRUCTURED_GRID)");
        have_dataset = true;
        continue;
      }
      if (!have_dataset && kw != "field") fail_line("expected DATASET, found '" + detail::shorten(tok[0]) + "'");
      if (kw == "points") {
        need(3);
        if (slots_[S_POS]) fail_line("second POINTS block");
        Array a;
        a.what = "POINTS";
        n_points_ = count(1);
        a.tuples = n_points_;
        a.ncomp = 3;
        type(2, a);
        if (a.bit) fail_line("POINTS of type bit");
        skip_array(a);
        arrays_.push_back(a);
        slots_[S_POS] = arrays_.size();
      } else if (kw == "cells" || kw == "vertices" || kw == "lines" || kw == "polygons" ||
                 kw == "triangle_strips") {
        need(3);
        uint64_t n = count(1), size = count(2);
        if (version5_) {
          // 5.x: "CELLS nOffsets nConnectivity", then OFFSETS <type> and CONNECTIVITY <type> arrays.
          const char* sub[2] = {"offsets", "connectivity"};
          uint64_t cnt[2] = {n, size};
          for (int k = 0; k < 2; ++k) {
            if (!next_line(line)) fail("truncated file: expected " + std::string(sub[k]) + " after " + kw);
            tok = split_ws(line);
            if (lower(tok[0]) != sub[k] || tok.size() < 2)
              fail_line("expected '" + lower(sub[k]) + " <type>' line, found '" + detail::shorten(line) + "'");
            Array a;
            a.what = std::string(tok[0]);
            type(1, a);
            a.tuples = cnt[k];
            skip_array(a);
          }
        } else {
          Array a;
          a.what = std::string(tok[0]);
          a.type = VType::i32;
          a.tuples = size;
          skip_array(a);
        }
      } else if (kw == "cell_types") {
        need(2);
        Array a;
        a.what = "CELL_TYPES";
        a.type = VType::i32;
        a.tuples = count(1);
        skip_array(a);
      } else if (kw == "point_data" || kw == "cell_data") {
        need(2);
        section = kw == "point_data" ? 1 : 2;
        section_count = count(1);
        if (section == 1 && section_count != n_points_)
          fail_line("POINT_DATA " + std::to_string(section_count) + " does not match POINTS " +
                    std::to_string(n_points_));
      } else if (kw == "scalars") {
        need(3);
        need_section(section);
        Array a;
        const std::string name(tok[1]);  // tok views die with the next read
        a.what = "SCALARS '" + name + "'";
        type(2, a);
        a.ncomp = tok.size() >= 4 ? count(3) : 1;
        a.tuples = section_count;
        // Optional LOOKUP_TABLE line (the data may start right after the SCALARS line).
        if (!binary_) skip_ws();
        if (scan_->ensure(12) &&
            lower(std::string_view(reinterpret_cast<const char*>(scan_->data()), 12)) == "lookup_table")
          raw_line(line);
        skip_array(a);
        bind(section, name, a);
      } else if (kw == "color_scalars") {
        need(3);
        need_section(section);
        Array a;
        a.what = "COLOR_SCALARS";
        a.type = binary_ ? VType::u8 : VType::f32;
        a.ncomp = count(2);
        a.tuples = section_count;
        skip_array(a);
      } else if (kw == "lookup_table") {
        need(3);
        Array a;
        a.what = "LOOKUP_TABLE";
        a.type = binary_ ? VType::u8 : VType::f32;
        a.ncomp = 4;
        a.tuples = count(2);
        skip_array(a);
      } else if (kw == "vectors" || kw == "normals" || kw == "tensors" || kw == "tensors6" ||
                 kw == "global_ids" || kw == "pedigree_ids" || kw == "texture_coordinates") {
        need(kw == "texture_coordinates" ? 4 : 3);
        need_section(section);
        Array a;
        const std::string name(tok[1]);
        a.what = std::string(tok[0]) + " '" + name + "'";
        a.tuples = section_count;
        if (kw == "texture_coordinates") {
          a.ncomp = count(2);
          type(3, a);
        } else {
          a.ncomp = kw == "tensors" ? 9 : kw == "tensors6" ? 6 : (kw == "vectors" || kw == "normals") ? 3 : 1;
          type(2, a);
        }
        skip_array(a);
        if (kw == "vectors") bind(section, name, a);
      } else if (kw == "field") {
        need(3);
        uint64_t n = count(2);
        const std::string field(tok[1]);
        for (uint64_t i = 0; i < n; ++i) {
          if (!next_line(line)) fail("truncated FIELD '" + field + "': expected " + std::to_string(n) +
                                     " arrays, got " + std::to_string(i));
          auto ft = split_ws(line);
          if (lower(ft[0]) == "metadata") { skip_metadata(); --i; continue; }
          if (ft.size() < 4) fail_line("malformed FIELD array line '" + detail::shorten(line) + "'");
          Array a;
          const std::string name(ft[0]);
          a.what = "FIELD array '" + name + "'";
          if (!parse_u64(ft[1], a.ncomp) || !parse_u64(ft[2], a.tuples))
            fail_line("invalid counts in FIELD array line '" + detail::shorten(line) + "'");
          if (!parse_type(lower(ft[3]), a.type, a.bit))
            fail_line("unsupported data type '" + detail::shorten(ft[3]) + "' in FIELD array '" +
                      detail::shorten(ft[0]) + "'");
          skip_array(a);
          if (section == 1 && have_dataset) bind(section, name, a);
        }
      } else if (kw == "metadata") {
        skip_metadata();
      } else {
        fail_line("unknown keyword '" + detail::shorten(tok[0]) + "'");
      }
    }
    if (!have_dataset) fail("no DATASET line");
  }

  void need_section(int section) const {
    if (section == 0) fail_line("attribute data before POINT_DATA or CELL_DATA");
  }

  void skip_ws() {
    detail::RegionStream& s = *scan_;
    while (s.ensure(1) && detail::is_space(s.data()[0])) {
      if (s.data()[0] == '\n') ++line_;
      s.advance(1);
    }
  }

  // 5.x METADATA: lines up to the next blank line.
  void skip_metadata() {
    std::string_view line;
    for (int n = 0; n < 100000; ++n) {
      if (!raw_line(line)) return;
      if (split_ws(line).empty()) return;
    }
    fail_line("METADATA block without end");
  }

  // Records where `a` starts and moves the scan past it.
  void skip_array(Array& a) {
    data_seen_ = true;
    detail::RegionStream& s = *scan_;
    uint64_t values = detail::mul_sat(a.tuples, a.ncomp);
    a.offset = s.file_offset();
    a.lines = line_;
    if (binary_) {
      uint64_t bytes = a.bit ? (values / 8 + (values % 8 ? 1 : 0)) : detail::mul_sat(values, vtype_size(a.type));
      uint64_t end = detail::add_sat(a.offset, bytes);
      if (file_size_ != UINT64_MAX && end > file_size_)
        fail(a.what + " needs " + (bytes == UINT64_MAX ? std::string("2^64") : std::to_string(bytes)) +
             " bytes from byte " + std::to_string(a.offset) + " but the file has only " + std::to_string(file_size_) +
             " bytes (truncated file?)");
      if (bytes <= s.available()) {
        s.advance(size_t(bytes));
      } else {
        // Seek: reopen the scan stream at the end of the array.
        scan_ = std::make_unique<detail::RegionStream>(path_, prefix_, end, UINT64_MAX, kScanBuffer);
      }
      line_start_ = end;
      return;
    }
    std::string_view tok;
    for (uint64_t i = 0; i < values; ++i)
      if (!detail::read_token(s, tok, line_))
        fail("truncated " + a.what + " data at line " + std::to_string(line_ + 1) + " (expected " +
             std::to_string(values) + " values, got " + std::to_string(i) + ")");
  }

  static bool name_is(std::string_view name, std::initializer_list<const char*> names) {
    std::string l = lower(name);
    for (const char* n : names)
      if (l == n) return true;
    return false;
  }

  void bind(int section, std::string_view name, const Array& a) {
    if (section != 1 || a.bit || a.tuples != n_points_) return;
    int slot = -1;
    if (name_is(name, {"id"}) && a.ncomp == 1 && detail::vtype_is_integer(a.type)) slot = S_ID;
    else if (name_is(name, {"velocity", "v"}) && a.ncomp == 3) slot = S_VEL;
    else if (name_is(name, {"density", "rho"}) && a.ncomp == 1) slot = S_DEN;
    if (slot < 0 || slots_[slot]) return;
    arrays_.push_back(a);
    slots_[slot] = arrays_.size();
  }

  // ------------------------------------------------------------------------------ data
  template <class Out>
  void fill(Cursor& c, size_t k, Out* const* out, size_t used) {
    const Array& a = c.a;
    detail::RegionStream& s = *c.s;
    if (binary_) {
      const size_t vs = vtype_size(a.type), tb = size_t(a.ncomp) * vs;
      const size_t piece = std::max<size_t>(1, (size_t(64) << 10) / tb);
      size_t n = 0;
      while (n < k) {
        size_t want = std::min(piece, k - n);
        if (!s.ensure(want * tb))
          fail("truncated " + a.what + " data at byte " + std::to_string(s.file_offset() + s.available()));
        for (size_t j = 0; j < used; ++j) detail::decode_values(a.type, kSwap, s.data() + j * vs, tb, want, out[j] + n);
        s.advance(want * tb);
        n += want;
      }
      return;
    }
    std::string_view tok;
    for (size_t i = 0; i < k; ++i)
      for (uint64_t j = 0; j < a.ncomp; ++j) {
        if (!detail::read_token(s, tok, c.line, a.offset))
          fail("truncated " + a.what + " data at line " + std::to_string(c.line + 1));
        if (j >= used) continue;
        if constexpr (std::is_same_v<Out, int64_t>) {
          if (!detail::parse_int_tok(tok, out[j][i]))
            fail("non-integer value '" + detail::shorten(tok) + "' in " + a.what + " at line " +
                 std::to_string(c.line + 1));
        } else {
          double d;
          if (!detail::parse_double_tok(tok, d))
            fail("non-numeric value '" + detail::shorten(tok) + "' in " + a.what + " at line " +
                 std::to_string(c.line + 1));
          out[j][i] = Out(d);
        }
      }
  }

  std::string path_, prefix_;
  std::unique_ptr<detail::RegionStream> scan_;
  uint64_t file_size_ = UINT64_MAX;
  bool binary_ = false, version5_ = false, data_seen_ = false;
  uint64_t line_ = 0, line_start_ = 0;
  uint64_t n_points_ = 0, done_ = 0;
  std::vector<Array> arrays_;
  size_t slots_[S_COUNT] = {};  // 1-based index into arrays_ (0: absent)
  Cursor cur_[S_COUNT];
  ParticleFileInfo info_;
};

}  // namespace

std::unique_ptr<ParticleReader> open_vtk_legacy_reader(const std::string& path) {
  return std::make_unique<VtkLegacyReader>(path);
}

}  // namespace surfstream
