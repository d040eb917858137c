#include "formats/vtk_xml_reader.h"

#include <expat.h>
#include <lz4.h>
#include <lzma.h>
#include <zlib.h>

#include <algorithm>
#include <bit>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <filesystem>
#include <system_error>
#include <type_traits>
#include <vector>

#include "formats/region_stream.h"

namespace surfstream {
namespace {

using detail::VType;
using detail::vtype_size;

std::string lower(std::string_view s) {
  std::string o(s);
  for (char& c : o) c = char(std::tolower(static_cast<unsigned char>(c)));
  return o;
}

bool parse_type(std::string_view s, VType& t) {
  if (s == "Int8" || s == "Char") t = VType::i8;
  else if (s == "UInt8" || s == "UChar") t = VType::u8;
  else if (s == "Int16") t = VType::i16;
  else if (s == "UInt16") t = VType::u16;
  else if (s == "Int32") t = VType::i32;
  else if (s == "UInt32") t = VType::u32;
  else if (s == "Int64") t = VType::i64;
  else if (s == "UInt64") t = VType::u64;
  else if (s == "Float32") t = VType::f32;
  else if (s == "Float64") t = VType::f64;
  else return false;
  return true;
}

bool parse_u64(std::string_view s, uint64_t& v) {
  while (!s.empty() && detail::is_space(uint8_t(s.front()))) s.remove_prefix(1);
  while (!s.empty() && detail::is_space(uint8_t(s.back()))) s.remove_suffix(1);
  const char* b = s.data();
  auto r = std::from_chars(b, b + s.size(), v);
  return r.ec == std::errc() && r.ptr == b + s.size() && !s.empty();
}

enum class Fmt { ascii, binary, appended };
enum class Codec { none, zlib, lz4, lzma };

// Decompresses one VTK compressor block (VTK's own calls: uncompress, LZ4_decompress_safe,
// lzma_stream_buffer_decode). Returns "" on success with exactly `out.size()` bytes, else why.
std::string decompress_block(Codec c, const std::vector<uint8_t>& in, std::vector<uint8_t>& out) {
  if (c == Codec::zlib) {
    uLongf len = uLongf(out.size());
    int rc = uncompress(out.data(), &len, in.data(), uLong(in.size()));
    if (rc != Z_OK) return std::string("zlib: ") + zError(rc);
    if (len != out.size()) return "zlib: size " + std::to_string(len) + ", expected " + std::to_string(out.size());
    return "";
  }
  if (c == Codec::lz4) {
    if (in.size() > size_t(INT32_MAX) || out.size() > size_t(INT32_MAX)) return "lz4: block too large";
    int n = LZ4_decompress_safe(reinterpret_cast<const char*>(in.data()), reinterpret_cast<char*>(out.data()),
                                int(in.size()), int(out.size()));
    if (n < 0) return "lz4: malformed block";
    if (size_t(n) != out.size()) return "lz4: size " + std::to_string(n) + ", expected " + std::to_string(out.size());
    return "";
  }
  uint64_t memlimit = uint64_t(1) << 30;
  size_t in_pos = 0, out_pos = 0;
  lzma_ret rc = lzma_stream_buffer_decode(&memlimit, 0, nullptr, in.data(), &in_pos, in.size(), out.data(), &out_pos,
                                          out.size());
  if (rc != LZMA_OK) return "lzma: error " + std::to_string(int(rc));
  if (out_pos != out.size()) return "lzma: size " + std::to_string(out_pos) + ", expected " + std::to_string(out.size());
  return "";
}

// An upper bound of a compressed block of `n` bytes for each compressor (with slack).
uint64_t compressed_bound(Codec c, uint64_t n) {
  if (c == Codec::lz4) return n + n / 255 + 16 + 64;
  if (c == Codec::lzma) return lzma_stream_buffer_bound(size_t(n)) + 64;
  return compressBound(uLong(n)) + 64;
}

struct XArray {
  std::string name;
  VType type = VType::f32;
  bool typed = false;  // type attribute recognised
  uint64_t ncomp = 1;
  Fmt fmt = Fmt::ascii;
  uint64_t offset = 0;            // appended: offset attribute
  uint64_t begin = 0, end = 0;    // inline: content bytes [begin, end) in the file
  uint64_t line = 0;              // line of the start tag (1-based)
};

enum Slot { S_POS, S_ID, S_VEL, S_DEN, S_COUNT };

struct Piece {
  uint64_t n = 0;
  int slot[S_COUNT] = {-1, -1, -1, -1};  // index into arrays_
};

// ------------------------------------------------------------------------------------------------
// Byte sources for one array: raw bytes of the file, or base64 text decoded on the fly.
// ------------------------------------------------------------------------------------------------
class ByteSource {
 public:
  virtual ~ByteSource() = default;
  /// Reads up to n bytes; fewer only at the end of the data.
  virtual size_t read(uint8_t* dst, size_t n) = 0;
  /// File byte offset of the next unread input byte (for messages).
  virtual uint64_t where() const = 0;
  /// Skips n bytes without reading them where the source can seek (raw bytes); false otherwise.
  virtual bool skip(uint64_t /*n*/) { return false; }
};

class RawSource final : public ByteSource {
 public:
  RawSource(const std::string& path, const std::string& prefix, uint64_t start, uint64_t end)
      : s_(path, prefix, start, end, size_t(128) << 10) {}
  size_t read(uint8_t* dst, size_t n) override {
    size_t done = 0;
    while (done < n) {
      if (!s_.ensure(1)) break;
      size_t k = std::min(n - done, s_.available());
      std::memcpy(dst + done, s_.data(), k);
      s_.advance(k);
      done += k;
    }
    return done;
  }
  uint64_t where() const override { return s_.file_offset(); }
  bool skip(uint64_t n) override { return s_.seek_forward(detail::add_sat(s_.offset(), n)); }

 private:
  detail::RegionStream s_;
};

// Decodes base64 text; '=' padding ends a quad and decoding goes on with the next one, so
// separately encoded runs (VTK encodes compressed headers apart from the data) read as one stream.
// Whitespace is skipped; the data ends at the region end or at the first non-base64 character.
class Base64Source final : public ByteSource {
 public:
  Base64Source(const std::string& path, const std::string& prefix, uint64_t start, uint64_t end)
      : s_(path, prefix, start, end, size_t(128) << 10) {
    static const signed char* t = table();
    t_ = t;
  }
  size_t read(uint8_t* dst, size_t n) override {
    size_t done = 0;
    while (done < n) {
      if (pos_ < have_) {
        size_t k = std::min<size_t>(n - done, have_ - pos_);
        std::memcpy(dst + done, out_ + pos_, k);
        pos_ += int(k);
        done += k;
        continue;
      }
      // Fast path: whole quads straight into dst.
      while (n - done >= 3 && s_.ensure(4)) {
        const uint8_t* p = s_.data();
        size_t av = s_.available(), i = 0;
        while (i + 4 <= av && n - done >= 3) {
          int a = t_[p[i]], b = t_[p[i + 1]], c = t_[p[i + 2]], d = t_[p[i + 3]];
          if ((a | b | c | d) < 0) break;
          dst[done] = uint8_t(a << 2 | b >> 4);
          dst[done + 1] = uint8_t((b & 15) << 4 | c >> 2);
          dst[done + 2] = uint8_t((c & 3) << 6 | d);
          done += 3;
          i += 4;
        }
        s_.advance(i);
        if (i == 0) break;
      }
      if (done == n) break;
      if (!quad()) break;
    }
    return done;
  }
  uint64_t where() const override { return s_.file_offset(); }

 private:
  static const signed char* table() {
    static signed char t[256];
    std::memset(t, -1, sizeof t);
    const char* a = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    for (int i = 0; i < 64; ++i) t[uint8_t(a[i])] = char(i);
    return t;
  }
  // Decodes one quad (skipping whitespace) into out_; false at end of the base64 text.
  bool quad() {
    int q[4], k = 0;
    uint64_t at = s_.file_offset();
    while (k < 4) {
      if (!s_.ensure(1)) break;
      uint8_t c = s_.data()[0];
      if (detail::is_space(c)) { s_.advance(1); continue; }
      if (k == 0) at = s_.file_offset();
      int v = t_[c];
      if (v < 0 && c != '=') {
        if (k == 0) return false;  // end of this base64 run ('<' of the closing tag, '_' ...)
        detail::fail(s_.error_prefix(), std::string("invalid base64 character '") + detail::shorten(std::string(1, char(c))) +
                                            "' at byte " + std::to_string(s_.file_offset()));
      }
      q[k++] = c == '=' ? -2 : v;
      s_.advance(1);
    }
    if (k == 0) return false;
    if (k < 4 || q[0] < 0 || q[1] < 0 || (q[2] == -2 && q[3] != -2))
      detail::fail(s_.error_prefix(), "truncated or malformed base64 quad at byte " + std::to_string(at));
    out_[0] = uint8_t(q[0] << 2 | q[1] >> 4);
    have_ = 1;
    if (q[2] >= 0) { out_[1] = uint8_t((q[1] & 15) << 4 | q[2] >> 2); have_ = 2; }
    if (q[2] >= 0 && q[3] >= 0) { out_[2] = uint8_t((q[2] & 3) << 6 | q[3]); have_ = 3; }
    pos_ = 0;
    return true;
  }

  detail::RegionStream s_;
  const signed char* t_ = nullptr;
  uint8_t out_[3] = {};
  int have_ = 0, pos_ = 0;
};

// ------------------------------------------------------------------------------------------------
// The binary payload of one array: byte-count header, then raw or zlib-compressed blocks.
// ------------------------------------------------------------------------------------------------
class Payload {
 public:
  Payload(std::string prefix, std::string what, std::unique_ptr<ByteSource> src, size_t hsize, bool swap,
          Codec codec, uint64_t expect, uint64_t raw_limit)
      : prefix_(std::move(prefix)), what_(std::move(what)), src_(std::move(src)), hsize_(hsize), swap_(swap),
        codec_(codec) {
    uint64_t at = src_->where();
    if (codec == Codec::none) {
      uint64_t nbytes = header("byte count");
      if (nbytes < expect)
        fail("array holds " + std::to_string(nbytes) + " bytes, expected " + std::to_string(expect) +
             " (header at byte " + std::to_string(at) + ")");
      if (raw_limit != UINT64_MAX && detail::add_sat(src_->where(), expect) > raw_limit)
        fail("truncated data: needs " + std::to_string(expect) + " bytes from byte " + std::to_string(src_->where()) +
             " but the file has " + std::to_string(raw_limit) + " bytes");
      left_ = expect;
      return;
    }
    compressed_ = true;
    uint64_t nblocks = header("block count");
    block_ = header("block size");
    last_ = header("last block size");
    if (nblocks > 0 && (block_ == 0 || block_ > (uint64_t(1) << 28) || last_ > block_))
      fail("implausible compression header (block size " + std::to_string(block_) + ", last block " +
           std::to_string(last_) + ") at byte " + std::to_string(at));
    if (nblocks > (expect / std::max<uint64_t>(block_, 1)) + 2)
      fail("implausible compression header (" + std::to_string(nblocks) + " blocks of " + std::to_string(block_) +
           " bytes for " + std::to_string(expect) + " bytes of data) at byte " + std::to_string(at));
    uint64_t total = nblocks == 0 ? 0 : (nblocks - 1) * block_ + (last_ ? last_ : block_);
    if (total < expect)
      fail("compressed array holds " + std::to_string(total) + " bytes, expected " + std::to_string(expect) +
           " (header at byte " + std::to_string(at) + ")");
    csize_.resize(size_t(nblocks));
    uint64_t sum = 0;
    for (auto& c : csize_) {
      c = header("compressed block size");
      if (c > compressed_bound(codec_, block_)) fail("implausible compressed block size " + std::to_string(c));
      sum += c;
    }
    if (raw_limit != UINT64_MAX && detail::add_sat(src_->where(), sum) > raw_limit)
      fail("truncated data: compressed blocks need " + std::to_string(sum) + " bytes from byte " +
           std::to_string(src_->where()) + " but the file has " + std::to_string(raw_limit) + " bytes");
    left_ = expect;
  }

  /// Skips the next n payload bytes without reading them (uncompressed raw bytes only).
  bool skip(uint64_t n) {
    if (compressed_ || n > left_ || !src_->skip(n)) return false;
    left_ -= n;
    return true;
  }

  /// Copies the next n payload bytes into dst.
  void read(uint8_t* dst, size_t n) {
    if (n > left_) fail("read past the end of the array");
    left_ -= n;
    if (!compressed_) {
      size_t got = src_->read(dst, n);
      if (got != n) fail("truncated data at byte " + std::to_string(src_->where()));
      return;
    }
    while (n > 0) {
      if (upos_ == ubuf_.size()) next_block();
      size_t k = std::min(n, ubuf_.size() - upos_);
      std::memcpy(dst, ubuf_.data() + upos_, k);
      upos_ += k;
      dst += k;
      n -= k;
    }
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { detail::fail(prefix_, what_ + ": " + what); }
  uint64_t header(const char* what) {
    uint8_t b[8];
    uint64_t at = src_->where();
    if (src_->read(b, hsize_) != hsize_)
      fail(std::string("truncated header (") + what + ") at byte " + std::to_string(at));
    return hsize_ == 4 ? detail::load_raw<uint32_t>(b, swap_) : detail::load_raw<uint64_t>(b, swap_);
  }
  void next_block() {
    if (bi_ >= csize_.size()) fail("compressed data ends early");
    uint64_t at = src_->where();
    size_t usize = size_t(bi_ + 1 == csize_.size() && last_ ? last_ : block_);
    cbuf_.resize(size_t(csize_[bi_]));
    if (src_->read(cbuf_.data(), cbuf_.size()) != cbuf_.size())
      fail("truncated compressed block " + std::to_string(bi_) + " at byte " + std::to_string(src_->where()));
    ubuf_.resize(usize);
    if (std::string why = decompress_block(codec_, cbuf_, ubuf_); !why.empty())
      fail("bad compressed block " + std::to_string(bi_) + " at byte " + std::to_string(at) + " (" + why + ")");
    upos_ = 0;
    ++bi_;
  }

  std::string prefix_, what_;
  std::unique_ptr<ByteSource> src_;
  size_t hsize_;
  bool swap_;
  Codec codec_ = Codec::none;
  bool compressed_ = false;
  uint64_t left_ = 0;
  uint64_t block_ = 0, last_ = 0;
  std::vector<uint64_t> csize_;
  size_t bi_ = 0;
  std::vector<uint8_t> cbuf_, ubuf_;
  size_t upos_ = 0;
};

struct Cursor {
  const XArray* a = nullptr;
  std::unique_ptr<Payload> bin;
  std::unique_ptr<detail::RegionStream> text;
  uint64_t line = 0;
  std::vector<uint8_t> scratch;
};

// ------------------------------------------------------------------------------------------------
class VtkXmlReader final : public ParticleReader {
 public:
  explicit VtkXmlReader(const std::string& path) : path_(path) {
    std::string ext = path.size() >= 4 ? lower(path.substr(path.size() - 4)) : "";
    fmt_ = ext == ".vtp" ? "vtp" : "vtu";
    prefix_ = path_ + ": " + fmt_;
    std::error_code ec;
    file_size_ = std::filesystem::file_size(path, ec);
    if (ec) file_size_ = UINT64_MAX;
    scan();
    info_.format = fmt_;
    uint64_t total = 0;
    bool first = true;
    for (const Piece& p : pieces_) {
      total += p.n;
      if (p.n == 0) continue;
      AttributeSet a{p.slot[S_ID] >= 0, p.slot[S_VEL] >= 0, p.slot[S_DEN] >= 0};
      if (first) info_.attributes = a;
      else info_.attributes = {info_.attributes.id && a.id, info_.attributes.velocity && a.velocity,
                               info_.attributes.density && a.density};
      first = false;
    }
    info_.declared_count = int64_t(total);
    open_piece();
  }

  const ParticleFileInfo& info() const override { return info_; }

  /// Uncompressed appended raw data only: every array the reader uses seeks to the range's
  /// part of each piece (the other ranks' bytes are never read).
  bool select_range(uint64_t first, uint64_t count) override {
    const uint64_t total = uint64_t(info_.declared_count);
    if (started_ || codec_ != Codec::none || appended_b64_ || first > total || count > total - first)
      return false;
    for (const Piece& p : pieces_)
      for (int sl = 0; sl < S_COUNT && p.n > 0; ++sl)
        if (p.slot[sl] >= 0 && used(sl) && arrays_[size_t(p.slot[sl])].fmt != Fmt::appended) return false;
    range_first_ = first;
    range_end_ = first + count;
    piece_ = 0;
    piece_base_ = 0;
    open_piece();
    return true;
  }

  size_t read(ParticleBlock& b, size_t max_count) override {
    b.clear();
    started_ = true;
    const AttributeSet& a = info_.attributes;
    size_t n = 0;
    while (n < max_count && piece_ < pieces_.size()) {
      const Piece& p = pieces_[piece_];
      if (done_ == hi_) {
        piece_base_ += p.n;
        ++piece_;
        open_piece();
        continue;
      }
      size_t k = size_t(std::min<uint64_t>(hi_ - done_, max_count - n));
      size_t m = n + k;
      b.x.resize(m); b.y.resize(m); b.z.resize(m);
      if (a.id) b.id.resize(m);
      if (a.velocity) { b.vx.resize(m); b.vy.resize(m); b.vz.resize(m); }
      if (a.density) b.density.resize(m);
      double* pos[3] = {b.x.data() + n, b.y.data() + n, b.z.data() + n};
      fill(cur_[S_POS], k, pos, 3);
      if (a.id) { int64_t* o[1] = {b.id.data() + n}; fill(cur_[S_ID], k, o, 1); }
      if (a.velocity) { float* o[3] = {b.vx.data() + n, b.vy.data() + n, b.vz.data() + n}; fill(cur_[S_VEL], k, o, 3); }
      if (a.density) { float* o[1] = {b.density.data() + n}; fill(cur_[S_DEN], k, o, 1); }
      done_ += k;
      n = m;
    }
    return n;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { detail::fail(prefix_, what); }

  // ------------------------------------------------------------------------------ expat pass
  static void on_start(void* ud, const XML_Char* name, const XML_Char** atts) {
    auto* r = static_cast<VtkXmlReader*>(ud);
    if (r->err_.empty()) r->start(name, atts);
  }
  static void on_end(void* ud, const XML_Char* name) {
    auto* r = static_cast<VtkXmlReader*>(ud);
    if (r->err_.empty()) r->end(name);
  }
  void error(const std::string& what) {
    if (err_.empty())
      err_ = what + " at line " + std::to_string(XML_GetCurrentLineNumber(parser_)) + " (byte " +
             std::to_string(XML_GetCurrentByteIndex(parser_)) + ")";
    XML_StopParser(parser_, XML_FALSE);
  }
  static const char* attr(const XML_Char** atts, const char* key) {
    for (size_t i = 0; atts[i]; i += 2)
      if (std::strcmp(atts[i], key) == 0) return atts[i + 1];
    return nullptr;
  }

  // Text directly inside a DataArray: a child element (InformationKey, Value, ...) splits it into
  // segments; the array's data is the one segment holding non-whitespace text.
  static void on_text(void* ud, const XML_Char* s, int len) {
    auto* r = static_cast<VtkXmlReader*>(ud);
    if (!r->in_array_ || r->stack_.size() != 5 || r->seg_text_) return;
    for (int i = 0; i < len; ++i)
      if (!detail::is_space(uint8_t(s[i]))) { r->seg_text_ = true; return; }
  }
  // Closes the current text segment of the DataArray at byte `end`.
  void close_segment(uint64_t end) {
    if (!seg_text_) return;
    if (seg_found_) return error("DataArray '" + detail::shorten(cur_array_.name) + "' has data in two places");
    seg_found_ = true;
    cur_array_.begin = seg_begin_;
    cur_array_.line = seg_line_;
    cur_array_.end = std::max(seg_begin_, end);
  }
  uint64_t event_end() const {
    return uint64_t(XML_GetCurrentByteIndex(parser_)) + uint64_t(XML_GetCurrentByteCount(parser_));
  }

  void start(const char* name, const XML_Char** atts) {
    std::string_view el(name);
    std::string parent = stack_.empty() ? "" : stack_.back();
    stack_.emplace_back(el);
    if (in_array_) {
      if (stack_.size() == 6) {  // a child element inside the DataArray
        close_segment(uint64_t(XML_GetCurrentByteIndex(parser_)));
        child_tag_end_ = event_end();
      }
      return;
    }
    if (stack_.size() == 1) {
      if (el != "VTKFile") return error("root element is <" + detail::shorten(el) + ">, expected <VTKFile>");
      const char* t = attr(atts, "type");
      if (!t || (std::strcmp(t, "UnstructuredGrid") != 0 && std::strcmp(t, "PolyData") != 0))
        return error(std::string("unsupported VTKFile type '") + detail::shorten(t ? t : "") +
                     "' (supported: UnstructuredGrid, PolyData)");
      dataset_ = t;
      fmt_ = dataset_ == "PolyData" ? "vtp" : "vtu";
      prefix_ = path_ + ": " + fmt_;
      const char* bo = attr(atts, "byte_order");
      if (bo && std::strcmp(bo, "BigEndian") == 0) big_endian_ = true;
      else if (bo && std::strcmp(bo, "LittleEndian") != 0)
        return error(std::string("unknown byte_order '") + detail::shorten(bo) + "'");
      const char* ht = attr(atts, "header_type");
      if (ht && std::strcmp(ht, "UInt64") == 0) hsize_ = 8;
      else if (ht && std::strcmp(ht, "UInt32") != 0)
        return error(std::string("unsupported header_type '") + detail::shorten(ht) + "'");
      const char* c = attr(atts, "compressor");
      if (c && *c) {
        if (std::strcmp(c, "vtkZLibDataCompressor") == 0) codec_ = Codec::zlib;
        else if (std::strcmp(c, "vtkLZ4DataCompressor") == 0) codec_ = Codec::lz4;
        else if (std::strcmp(c, "vtkLZMADataCompressor") == 0) codec_ = Codec::lzma;
        else
          return error(std::string("unsupported compressor '") + detail::shorten(c) +
                       "' (supported: vtkZLibDataCompressor, vtkLZ4DataCompressor, vtkLZMADataCompressor)");
      }
      return;
    }
    if (stack_.size() == 2 && el == dataset_) return;
    if (stack_.size() == 2 && el == "AppendedData") {
      const char* enc = attr(atts, "encoding");
      if (enc && std::strcmp(enc, "base64") == 0) appended_b64_ = true;
      else if (!enc || std::strcmp(enc, "raw") != 0)
        return error(std::string("unknown AppendedData encoding '") + detail::shorten(enc ? enc : "") + "'");
      appended_tag_end_ = uint64_t(XML_GetCurrentByteIndex(parser_)) + uint64_t(XML_GetCurrentByteCount(parser_));
      have_appended_ = true;
      XML_StopParser(parser_, XML_FALSE);  // raw bytes follow: not XML
      return;
    }
    if (stack_.size() == 3 && el == "Piece" && parent == dataset_) {
      const char* np = attr(atts, "NumberOfPoints");
      Piece p;
      if (!np || !parse_u64(np, p.n))
        return error(std::string("Piece without a valid NumberOfPoints ('") + detail::shorten(np ? np : "") + "')");
      pieces_.push_back(p);
      return;
    }
    if (stack_.size() == 5 && el == "DataArray" && (parent == "Points" || parent == "PointData") &&
        stack_[2] == "Piece" && stack_[1] == dataset_ && !pieces_.empty()) {
      XArray a;
      const char* v = attr(atts, "Name");
      a.name = v ? v : "";
      v = attr(atts, "type");
      a.typed = v && parse_type(v, a.type);
      v = attr(atts, "NumberOfComponents");
      if (v && (!parse_u64(v, a.ncomp) || a.ncomp == 0 || a.ncomp > 1024))
        return error("invalid NumberOfComponents '" + detail::shorten(v) + "'");
      v = attr(atts, "format");
      std::string f = v ? v : "ascii";
      if (f == "ascii") a.fmt = Fmt::ascii;
      else if (f == "binary") a.fmt = Fmt::binary;
      else if (f == "appended") {
        a.fmt = Fmt::appended;
        v = attr(atts, "offset");
        if (!v || !parse_u64(v, a.offset)) return error("appended DataArray without a valid offset");
      } else {
        return error("unknown DataArray format '" + detail::shorten(f) + "'");
      }
      a.begin = a.end = event_end();
      a.line = uint64_t(XML_GetCurrentLineNumber(parser_));
      cur_array_ = a;
      in_array_ = parent == "Points" ? 1 : 2;
      seg_begin_ = a.begin;
      seg_line_ = a.line;
      seg_text_ = seg_found_ = false;
    }
  }

  void end(const char*) {
    if (stack_.size() == 6 && in_array_) {
      // The end of a child element inside a DataArray: a new text segment starts after it
      // (an empty element's end event has no bytes of its own: its start tag ends it).
      seg_begin_ = XML_GetCurrentByteCount(parser_) > 0 ? event_end() : child_tag_end_;
      seg_line_ = uint64_t(XML_GetCurrentLineNumber(parser_));
      seg_text_ = false;
    }
    if (stack_.size() == 5 && in_array_) {
      close_segment(uint64_t(XML_GetCurrentByteIndex(parser_)));
      if (!err_.empty()) return;
      XArray a = cur_array_;
      Piece& p = pieces_.back();
      int slot = -1;
      std::string n = lower(a.name);
      if (in_array_ == 1) {
        if (p.slot[S_POS] < 0) {
          if (!a.typed) return error("Points DataArray of unsupported type");
          if (a.ncomp != 3)
            return error("Points DataArray has " + std::to_string(a.ncomp) + " components, expected 3");
          slot = S_POS;
        }
      } else if (a.typed) {
        if (n == "id" && a.ncomp == 1 && detail::vtype_is_integer(a.type)) slot = S_ID;
        else if ((n == "velocity" || n == "v") && a.ncomp == 3) slot = S_VEL;
        else if ((n == "density" || n == "rho") && a.ncomp == 1) slot = S_DEN;
      }
      in_array_ = 0;
      if (slot >= 0 && p.slot[slot] < 0) {
        arrays_.push_back(a);
        p.slot[slot] = int(arrays_.size() - 1);
      }
    }
    if (!stack_.empty()) stack_.pop_back();
  }

  void scan() {
    parser_ = XML_ParserCreate(nullptr);
    if (!parser_) fail("cannot create XML parser");
    struct Free { XML_Parser p; ~Free() { XML_ParserFree(p); } } guard{parser_};
    XML_SetUserData(parser_, this);
    XML_SetElementHandler(parser_, on_start, on_end);
    XML_SetCharacterDataHandler(parser_, on_text);
    detail::FileByteStream in(path_, prefix_, size_t(64) << 10);
    for (;;) {
      size_t n = 0;
      if (in.ensure(1)) n = std::min<size_t>(in.available(), size_t(64) << 10);
      bool last = n == 0;
      XML_Status st = XML_Parse(parser_, reinterpret_cast<const char*>(in.data()), int(n), last);
      in.advance(n);
      if (!err_.empty()) fail(err_);
      if (have_appended_) break;
      if (st != XML_STATUS_OK)
        fail(std::string("XML error: ") + XML_ErrorString(XML_GetErrorCode(parser_)) + " at line " +
             std::to_string(XML_GetCurrentLineNumber(parser_)) + ", column " +
             std::to_string(XML_GetCurrentColumnNumber(parser_)) + " (byte " +
             std::to_string(XML_GetCurrentByteIndex(parser_)) + ")");
      if (last) break;
    }
    parser_ = nullptr;
    if (dataset_.empty()) fail("no <VTKFile> element");
    if (pieces_.empty()) fail("no <Piece> in <" + dataset_ + ">");
    bool need_appended = false;
    for (size_t i = 0; i < pieces_.size(); ++i) {
      const Piece& p = pieces_[i];
      if (p.n > 0 && p.slot[S_POS] < 0) fail("Piece " + std::to_string(i) + " has no Points DataArray");
      for (int s : p.slot)
        if (s >= 0 && arrays_[size_t(s)].fmt == Fmt::appended) need_appended = true;
    }
    if (need_appended) {
      if (!have_appended_) fail("appended DataArray but no <AppendedData> element");
      detail::RegionStream s(path_, prefix_, appended_tag_end_, UINT64_MAX, 4096);
      while (s.ensure(1) && detail::is_space(s.data()[0])) s.advance(1);
      if (!s.ensure(1) || s.data()[0] != '_')
        fail("expected '_' after <AppendedData> at byte " + std::to_string(s.file_offset()));
      appended_base_ = s.file_offset() + 1;
    }
  }

  // ------------------------------------------------------------------------------ data
  bool used(int s) const {
    return s == S_POS || (s == S_ID && info_.attributes.id) || (s == S_VEL && info_.attributes.velocity) ||
           (s == S_DEN && info_.attributes.density);
  }

  // Opens piece_'s cursors at the first particle of the selected range in it (lo_); a piece
  // outside the range opens none (lo_ == hi_).
  void open_piece() {
    for (Cursor& c : cur_) c = Cursor();
    done_ = lo_ = hi_ = 0;
    if (piece_ >= pieces_.size()) return;
    const Piece& p = pieces_[piece_];
    const auto local = [&](uint64_t g) { return g <= piece_base_ ? 0 : std::min(p.n, g - piece_base_); };
    lo_ = local(range_first_);
    hi_ = std::max(lo_, local(range_end_));
    done_ = lo_;
    if (lo_ == hi_) return;
    const bool swap = big_endian_ != (std::endian::native == std::endian::big);
    for (int s = 0; s < S_COUNT; ++s) {
      if (p.slot[s] < 0 || !used(s)) continue;
      const XArray& a = arrays_[size_t(p.slot[s])];
      Cursor& c = cur_[s];
      c.a = &a;
      std::string what = "DataArray '" + a.name + "' (line " + std::to_string(a.line) + ")";
      if (a.fmt == Fmt::ascii) {
        c.text = std::make_unique<detail::RegionStream>(path_, prefix_, a.begin, a.end, size_t(64) << 10);
        c.line = a.line - 1;
        continue;
      }
      uint64_t expect = detail::mul_sat(detail::mul_sat(p.n, a.ncomp), vtype_size(a.type));
      std::unique_ptr<ByteSource> src;
      uint64_t limit = UINT64_MAX;
      if (a.fmt == Fmt::binary) {
        src = std::make_unique<Base64Source>(path_, prefix_, a.begin, a.end);
      } else if (appended_b64_) {
        src = std::make_unique<Base64Source>(path_, prefix_, appended_base_ + a.offset, UINT64_MAX);
      } else {
        src = std::make_unique<RawSource>(path_, prefix_, appended_base_ + a.offset, UINT64_MAX);
        limit = file_size_;
      }
      c.bin = std::make_unique<Payload>(prefix_, what, std::move(src), hsize_, swap, codec_, expect, limit);
      if (lo_ > 0 && !c.bin->skip(detail::mul_sat(lo_, a.ncomp * vtype_size(a.type))))
        fail(what + ": cannot seek to particle " + std::to_string(lo_) + " of the piece");
    }
  }

  template <class Out>
  void fill(Cursor& c, size_t k, Out* const* out, size_t used) {
    const XArray& a = *c.a;
    const size_t nc = size_t(a.ncomp);
    if (c.bin) {
      const bool swap = big_endian_ != (std::endian::native == std::endian::big);
      const size_t vs = vtype_size(a.type), tb = nc * vs;
      const size_t piece = std::max<size_t>(1, (size_t(64) << 10) / tb);
      size_t n = 0;
      while (n < k) {
        size_t want = std::min(piece, k - n);
        c.scratch.resize(want * tb);
        c.bin->read(c.scratch.data(), want * tb);
        for (size_t j = 0; j < used; ++j)
          detail::decode_values(a.type, swap, c.scratch.data() + j * vs, tb, want, out[j] + n);
        n += want;
      }
      return;
    }
    std::string_view tok;
    for (size_t i = 0; i < k; ++i)
      for (size_t j = 0; j < nc; ++j) {
        if (!detail::read_token(*c.text, tok, c.line, a.begin))
          fail("DataArray '" + a.name + "' ends early at line " + std::to_string(c.line + 1) + " (byte " +
               std::to_string(c.text->file_offset()) + ")");
        if (j >= used) continue;
        if constexpr (std::is_same_v<Out, int64_t>) {
          if (!detail::parse_int_tok(tok, out[j][i]))
            fail("non-integer value '" + detail::shorten(tok) + "' in DataArray '" + a.name + "' at line " +
                 std::to_string(c.line + 1));
        } else {
          double d;
          if (!detail::parse_double_tok(tok, d))
            fail("non-numeric value '" + detail::shorten(tok) + "' in DataArray '" + a.name + "' at line " +
                 std::to_string(c.line + 1));
          out[j][i] = Out(d);
        }
      }
  }

  std::string path_, prefix_, fmt_;
  uint64_t file_size_ = UINT64_MAX;
  XML_Parser parser_ = nullptr;
  std::string err_;
  std::vector<std::string> stack_;
  std::string dataset_;
  bool big_endian_ = false;
  Codec codec_ = Codec::none;
  size_t hsize_ = 4;
  bool have_appended_ = false, appended_b64_ = false;
  uint64_t appended_tag_end_ = 0, appended_base_ = 0;
  XArray cur_array_;
  int in_array_ = 0;
  uint64_t seg_begin_ = 0, seg_line_ = 0, child_tag_end_ = 0;  // the DataArray's current text segment
  bool seg_text_ = false, seg_found_ = false;
  std::vector<XArray> arrays_;
  std::vector<Piece> pieces_;
  size_t piece_ = 0;
  uint64_t done_ = 0;            // particles of piece_ consumed (from its start)
  uint64_t lo_ = 0, hi_ = 0;     // the selected range's part of piece_: [lo_, hi_)
  uint64_t piece_base_ = 0;      // particles in the pieces before piece_
  uint64_t range_first_ = 0, range_end_ = UINT64_MAX;  // select_range, over all pieces
  bool started_ = false;
  Cursor cur_[S_COUNT];
  ParticleFileInfo info_;
};

}  // namespace

std::unique_ptr<ParticleReader> open_vtk_xml_reader(const std::string& path) {
  return std::make_unique<VtkXmlReader>(path);
}

}  // namespace surfstream
