#include "formats/csv_reader.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <vector>

#include "formats/region_stream.h"

namespace surfstream {
namespace {

std::string lower(std::string_view s) {
  std::string o(s);
  for (char& c : o) c = char(std::tolower(static_cast<unsigned char>(c)));
  return o;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && detail::is_space(uint8_t(s.front()))) s.remove_prefix(1);
  while (!s.empty() && detail::is_space(uint8_t(s.back()))) s.remove_suffix(1);
  if (s.size() >= 2 && s.front() == '"' && s.back() == '"') s = s.substr(1, s.size() - 2);
  return s;
}

enum Target { T_X, T_Y, T_Z, T_ID, T_VX, T_VY, T_VZ, T_DEN, T_COUNT };

class CsvReader final : public ParticleReader {
 public:
  CsvReader(const std::string& path, const std::string& columns)
      : prefix_(path + ": csv"), stream_(path, prefix_) {
    std::string_view line;
    if (!next_line(line)) {
      // An empty (or comments-only) file: no particles, nothing to detect.
      info_.format = "csv";
      for (int t = 0; t < 3; ++t) col_[t] = t;
      at_end_ = true;
      return;
    }
    detect_delimiter(line);
    split(line);
    bool header = false;
    for (std::string_view f : fields_) {
      double d;
      if (!detail::parse_double_tok(f, d)) header = true;
    }
    std::vector<std::string> names;
    if (header)
      for (std::string_view f : fields_) names.push_back(lower(f));
    const size_t nfields = fields_.size();
    std::fill(col_, col_ + T_COUNT, -1);
    auto find = [&](std::initializer_list<const char*> cands) -> int {
      for (const char* c : cands)
        for (size_t i = 0; i < names.size(); ++i)
          if (names[i] == c) return int(i);
      return -1;
    };
    if (!columns.empty()) {
      std::vector<std::string> parts;
      size_t b = 0;
      for (;;) {
        size_t e = columns.find(',', b);
        parts.emplace_back(trim(std::string_view(columns).substr(b, e == std::string::npos ? e : e - b)));
        if (e == std::string::npos) break;
        b = e + 1;
      }
      if (parts.size() != 3)
        fail("--columns '" + detail::shorten(columns) + "' must name 3 columns (x,y,z), e.g. \"0,1,2\"");
      for (int t = 0; t < 3; ++t) {
        int64_t idx;
        if (detail::parse_int_tok(parts[size_t(t)], idx)) {
          if (idx < 0 || uint64_t(idx) >= nfields)
            fail("--columns index " + parts[size_t(t)] + " out of range: line " + std::to_string(line_) + " has " +
                 std::to_string(nfields) + " fields");
          col_[t] = int(idx);
        } else {
          col_[t] = find({lower(parts[size_t(t)]).c_str()});
          if (col_[t] < 0)
            fail("--columns name '" + detail::shorten(parts[size_t(t)]) + "' not found in the header at line " +
                 std::to_string(line_));
        }
      }
    } else if (header) {
      const char* axes[3][9] = {
          {"x", "pos_x", "position_x", "points:0", "position:0", "pos:0", "px", "p_x", "coords:0"},
          {"y", "pos_y", "position_y", "points:1", "position:1", "pos:1", "py", "p_y", "coords:1"},
          {"z", "pos_z", "position_z", "points:2", "position:2", "pos:2", "pz", "p_z", "coords:2"}};
      for (int t = 0; t < 3; ++t)
        for (const char* c : axes[t])
          if (col_[t] < 0) col_[t] = find({c});
      for (int t = 0; t < 3; ++t)
        if (col_[t] < 0)
          fail(std::string("header at line ") + std::to_string(line_) + " has no '" + "xyz"[t] +
               "' column (names tried: x, pos_x, position_x, Points:" + char('0' + t) +
               " ...); pass explicit columns such as \"0,1,2\"");
    } else {
      if (nfields < 3) fail("line " + std::to_string(line_) + " has " + std::to_string(nfields) + " fields, expected at least 3 (x y z)");
      for (int t = 0; t < 3; ++t) col_[t] = t;
    }
    if (header) {
      col_[T_ID] = find({"id", "particle_id", "pid"});
      const char* vel[3][6] = {{"vx", "velocity_x", "velocity:0", "v_x", "v:0", "vel_x"},
                               {"vy", "velocity_y", "velocity:1", "v_y", "v:1", "vel_y"},
                               {"vz", "velocity_z", "velocity:2", "v_z", "v:2", "vel_z"}};
      for (int k = 0; k < 6; ++k) {
        int a = find({vel[0][k]}), b = find({vel[1][k]}), c = find({vel[2][k]});
        if (a >= 0 && b >= 0 && c >= 0) { col_[T_VX] = a; col_[T_VY] = b; col_[T_VZ] = c; break; }
      }
      col_[T_DEN] = find({"density", "rho"});
      for (size_t i = 0; i < names.size(); ++i) names_.push_back(std::string(trim(fields_[i])));
    } else {
      pending_ = true;  // the first line is data
    }
    min_fields_ = 0;
    for (int c : col_)
      if (c >= 0) min_fields_ = std::max(min_fields_, size_t(c) + 1);
    info_.format = "csv";
    info_.attributes = {col_[T_ID] >= 0, col_[T_VX] >= 0, col_[T_DEN] >= 0};
  }

  const ParticleFileInfo& info() const override { return info_; }

  size_t read(ParticleBlock& b, size_t max_count) override {
    b.clear();
    if (at_end_) return 0;
    const AttributeSet& a = info_.attributes;
    size_t n = 0;
    while (n < max_count) {
      if (pending_) {
        pending_ = false;  // fields_ holds the first line
      } else {
        std::string_view line;
        if (!next_line(line)) { at_end_ = true; break; }
        split(line);
      }
      if (fields_.size() < min_fields_)
        fail("line " + std::to_string(line_) + " has " + std::to_string(fields_.size()) + " fields, expected at least " +
             std::to_string(min_fields_) + (stream_.line_terminated() ? "" : " (truncated file?)"));
      double v[T_COUNT] = {};
      int64_t id = 0;
      for (int t = 0; t < T_COUNT; ++t) {
        if (col_[t] < 0) continue;
        std::string_view f = fields_[size_t(col_[t])];
        if (t == T_ID) {
          if (!detail::parse_int_tok(f, id)) fail_value(f, t, "non-integer");
        } else if (!detail::parse_double_tok(f, v[t])) {
          fail_value(f, t, "non-numeric");
        }
      }
      b.x.push_back(v[T_X]); b.y.push_back(v[T_Y]); b.z.push_back(v[T_Z]);
      if (a.id) b.id.push_back(id);
      if (a.velocity) { b.vx.push_back(float(v[T_VX])); b.vy.push_back(float(v[T_VY])); b.vz.push_back(float(v[T_VZ])); }
      if (a.density) b.density.push_back(float(v[T_DEN]));
      ++n;
    }
    return n;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { detail::fail(prefix_, what); }
  [[noreturn]] void fail_value(std::string_view f, int t, const char* what) const {
    size_t c = size_t(col_[t]);
    std::string col = c < names_.size() ? "'" + detail::shorten(names_[c]) + "'" : std::to_string(c);
    fail(std::string(what) + " value '" + detail::shorten(f) + "' in column " + col + " at line " +
         std::to_string(line_) + (stream_.line_terminated() ? "" : " (last line, truncated file?)"));
  }

  // Next line that is neither blank nor a '#' comment; false at end of file.
  bool next_line(std::string_view& line) {
    for (;;) {
      auto st = stream_.read_line(line, size_t(1) << 20);
      if (st == detail::ByteStream::LineStatus::eof) return false;
      ++line_;
      if (st == detail::ByteStream::LineStatus::too_long)
        fail("line " + std::to_string(line_) + " longer than 1 MiB (binary file?) at byte " +
             std::to_string(stream_.offset()));
      if (line_ == 1 && line.size() >= 3 && uint8_t(line[0]) == 0xEF && uint8_t(line[1]) == 0xBB &&
          uint8_t(line[2]) == 0xBF)
        line.remove_prefix(3);  // UTF-8 BOM
      size_t i = 0;
      while (i < line.size() && detail::is_space(uint8_t(line[i]))) ++i;
      if (i == line.size() || line[i] == '#') continue;
      for (char c : line)
        if (c == '\0') fail("NUL byte in line " + std::to_string(line_) + " (binary file?)");
      return true;
    }
  }

  void detect_delimiter(std::string_view line) {
    // ',' or ';' when present (the more frequent wins); otherwise tab, otherwise runs of whitespace.
    // Lines that mix tabs and spaces as separators read as whitespace-delimited.
    size_t best = 0;
    delim_ = ' ';
    for (char d : {',', ';'}) {
      size_t k = size_t(std::count(line.begin(), line.end(), d));
      if (k > best) { best = k; delim_ = d; }
    }
    if (best == 0 && line.find('\t') != std::string_view::npos && line.find(' ') == std::string_view::npos)
      delim_ = '\t';
  }

  void split(std::string_view line) {
    fields_.clear();
    if (delim_ == ' ') {
      size_t i = 0;
      while (i < line.size()) {
        while (i < line.size() && detail::is_space(uint8_t(line[i]))) ++i;
        size_t b = i;
        while (i < line.size() && !detail::is_space(uint8_t(line[i]))) ++i;
        if (i > b) fields_.push_back(trim(line.substr(b, i - b)));
      }
      return;
    }
    size_t b = 0;
    for (;;) {
      size_t e = line.find(delim_, b);
      fields_.push_back(trim(line.substr(b, e == std::string_view::npos ? e : e - b)));
      if (e == std::string_view::npos) break;
      b = e + 1;
    }
  }

  std::string prefix_;
  detail::FileByteStream stream_;
  char delim_ = ',';
  std::vector<std::string_view> fields_;  // views into stream_'s buffer (valid until the next line)
  std::vector<std::string> names_;
  int col_[T_COUNT] = {-1, -1, -1, -1, -1, -1, -1, -1};
  size_t min_fields_ = 3;
  uint64_t line_ = 0;
  bool pending_ = false, at_end_ = false;
  ParticleFileInfo info_;
};

}  // namespace

std::unique_ptr<ParticleReader> open_csv_reader(const std::string& path, const std::string& columns) {
  return std::make_unique<CsvReader>(path, columns);
}

}  // namespace surfstream
