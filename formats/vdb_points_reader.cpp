#include "formats/vdb_points_reader.h"

#include "formats/byte_stream.h"
#include "formats/upstream_call.h"

#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <string>

#if defined(SURFSTREAM_HAVE_OPENVDB)
#include <openvdb/openvdb.h>
#include <openvdb/points/AttributeArray.h>
#include <openvdb/points/PointCount.h>
#include <openvdb/points/PointDataGrid.h>
#include <tbb/task_arena.h>

#include <sys/mman.h>
#include <sys/resource.h>
#include <unistd.h>

#if defined(__SANITIZE_ADDRESS__)
#define SURFSTREAM_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define SURFSTREAM_ASAN 1
#endif
#endif

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <optional>
#include <utility>
#include <vector>
#endif

namespace surfstream {

namespace detail {
volatile int* vdb_openvdb_call = nullptr;
}  // namespace detail

// ---------------------------------------------------------------------------------------------
// Container pre-validation (no OpenVDB). Layout, as openvdb::io::File reads it (format 222..224):
//   header: int64 magic 0x56444220 · uint32 format version · uint32 library major, minor ·
//           uint8 has-grid-offsets · 36-char ASCII UUID                                (57 bytes)
//   file metadata: uint32 count, then per entry: string name · string type · uint32 size · size bytes
//   uint32 grid count, then per grid a descriptor: string unique name · string grid type ·
//           string instance parent · int64 grid, block and end offsets; the next descriptor is at
//           the end offset. At the grid offset: uint32 compression flags · grid metadata (as above) ·
//           string map type · the map's doubles · tree topology (up to the block offset) · leaf buffers.
//   string = uint32 length + bytes. All little-endian (OpenVDB writes host order; we read x86/ARM files).
// ---------------------------------------------------------------------------------------------
namespace {

class VdbContainerCheck {
 public:
  explicit VdbContainerCheck(const std::string& path) : path_(path), prefix_(path + ": vdb") {
    f_ = std::fopen(path.c_str(), "rb");
    if (!f_) fail("cannot open: " + std::string(std::strerror(errno)));
    if (std::fseek(f_, 0, SEEK_END) != 0) fail("cannot seek: " + std::string(std::strerror(errno)));
    const long n = std::ftell(f_);
    if (n < 0) fail("cannot tell the file size");
    size_ = uint64_t(n);
    limit_ = size_;
  }
  ~VdbContainerCheck() { if (f_) std::fclose(f_); }
  VdbContainerCheck(const VdbContainerCheck&) = delete;
  VdbContainerCheck& operator=(const VdbContainerCheck&) = delete;

  void run() {
    // Header.
    uint8_t magic[8];
    if (size_ < 8) fail("not a VDB file (" + std::to_string(size_) + " bytes, shorter than the 8-byte magic at byte 0)");
    bytes(magic, 8, "magic");
    if (std::memcmp(magic, "\x20\x42\x44\x56\0\0\0\0", 8) != 0)
      fail("not a VDB file (magic at byte 0 is " + hex(magic, 8) + ", expected 20 42 44 56 00 00 00 00)");
    const uint64_t version_at = pos_;
    const uint32_t version = u32("format version");
    if (version < 222 || version > 224)
      fail("unsupported VDB format version " + std::to_string(version) + " at byte " + std::to_string(version_at) +
           " (this reader reads versions 222 to 224)");
    (void)u32("library major version");
    (void)u32("library minor version");
    const uint64_t offsets_at = pos_;
    uint8_t has_offsets = 0;
    bytes(&has_offsets, 1, "grid-offsets flag");
    if (has_offsets == 0)
      fail("streamed VDB (no grid offsets, flag at byte " + std::to_string(offsets_at) +
           ") is not supported: write the file with openvdb::io::File");
    const uint64_t uuid_at = pos_;
    char uuid[36];
    bytes(uuid, 36, "UUID");
    for (int i = 0; i < 36; ++i) {
      const bool dash = i == 8 || i == 13 || i == 18 || i == 23;
      if (dash ? uuid[i] != '-' : !std::isxdigit(static_cast<unsigned char>(uuid[i])))
        fail("malformed UUID at byte " + std::to_string(uuid_at) + " (character " + std::to_string(i) + ")");
    }
    metadata("file metadata");

    // Grid descriptors; each grid's compression flags, metadata and transform.
    const uint64_t count_at = pos_;
    const uint32_t grids = u32("grid count");
    if (grids == 0) fail("no PointDataGrid in file (grids: none; grid count 0 at byte " + std::to_string(count_at) + ")");
    if (grids > (1u << 16)) fail("absurd grid count " + std::to_string(grids) + " at byte " + std::to_string(count_at));
    std::string names;
    bool points = false;
    for (uint32_t g = 0; g < grids; ++g) {
      const uint64_t desc_at = pos_;
      const std::string name = str("grid name", 1u << 16);
      std::string type = str("grid type", 256);
      const std::string suffix = "_HalfFloat";
      if (type.size() > suffix.size() && type.compare(type.size() - suffix.size(), suffix.size(), suffix) == 0)
        type.resize(type.size() - suffix.size());
      (void)str("instance parent name", 1u << 16);
      const uint64_t offs_at = pos_;
      const int64_t grid_pos = i64("grid offset"), block_pos = i64("block offset"), end_pos = i64("end offset");
      const std::string which = "grid " + std::to_string(g) + " ('" + printable(name) + "', descriptor at byte " +
                                std::to_string(desc_at) + ")";
      if (grid_pos < int64_t(pos_) || block_pos < grid_pos || end_pos < block_pos)
        fail(which + ": offsets " + std::to_string(grid_pos) + ", " + std::to_string(block_pos) + ", " +
             std::to_string(end_pos) + " at byte " + std::to_string(offs_at) + " are out of order");
      if (uint64_t(end_pos) > size_)
        fail("truncated file: " + which + " ends at byte " + std::to_string(end_pos) + " but the file has " +
             std::to_string(size_) + " bytes");
      names += (names.empty() ? "" : ", ") + printable(name) + " (" + printable(type) + ")";
      points = points || type == "Tree_ptdataidx32_5_4_3";
      // The grid's header: [grid offset, block offset).
      pos_ = uint64_t(grid_pos);
      limit_ = uint64_t(block_pos);
      const uint64_t comp_at = pos_;
      const uint32_t comp = u32("grid compression flags");
      if (comp > 7)  // COMPRESS_ZIP 1 | COMPRESS_ACTIVE_MASK 2 | COMPRESS_BLOSC 4
        fail(which + ": unknown compression flags " + std::to_string(comp) + " at byte " + std::to_string(comp_at));
      metadata("metadata of " + which);
      transform(which, /*nested=*/false);
      // The tree's topology starts with its buffer count; OpenVDB warns on anything but 1 and
      // goes on reading (a fuzzed 9 KB file then ran for minutes).
      if (type == "Tree_ptdataidx32_5_4_3") {
        const uint64_t buffers_at = pos_;
        const uint32_t buffers = u32("tree buffer count");
        if (buffers != 1)
          fail(which + ": tree buffer count " + std::to_string(buffers) + " at byte " +
               std::to_string(buffers_at) + " (multi-buffer trees are not supported)");
        // The root's background value follows. OpenVDB builds every leaf with it and asserts
        // (abort) when it is not zero: PointDataLeafNode values are point offsets.
        const uint64_t background_at = pos_;
        const uint32_t background = u32("tree background value");
        if (background != 0)
          fail(which + ": tree background value " + std::to_string(background) + " at byte " +
               std::to_string(background_at) + " (a PointDataGrid's background is 0)");
      }
      limit_ = size_;
      pos_ = uint64_t(end_pos);
    }
    if (!points) fail("no PointDataGrid in file (grids: " + names + ")");
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { detail::fail(prefix_, what); }

  void need(uint64_t n, const std::string& what) const {
    if (n <= limit_ - pos_) return;
    fail("truncated " + what + " at byte " + std::to_string(pos_) + " (needs " + std::to_string(n) + " bytes, " +
         std::to_string(limit_ - pos_) + (limit_ < size_ ? " left before the grid's topology)" : " left in the file)"));
  }
  void bytes(void* dst, size_t n, const std::string& what) {
    need(n, what);
    if (std::fseek(f_, long(pos_), SEEK_SET) != 0 || std::fread(dst, 1, n, f_) != n)
      fail("read error at byte " + std::to_string(pos_));
    pos_ += n;
  }
  uint32_t u32(const std::string& what) {
    uint8_t b[4];
    bytes(b, 4, what);
    return detail::load_raw<uint32_t>(b, false);
  }
  int64_t i64(const std::string& what) {
    uint8_t b[8];
    bytes(b, 8, what);
    return detail::load_raw<int64_t>(b, false);
  }
  std::string str(const std::string& what, uint32_t max_len) {
    const uint64_t at = pos_;
    const uint32_t n = u32(what + " length");
    if (n > max_len)
      fail(what + " of " + std::to_string(n) + " bytes at byte " + std::to_string(at) + " (at most " +
           std::to_string(max_len) + ")");
    std::string s(n, '\0');
    if (n) bytes(s.data(), n, what);
    return s;
  }
  void skip(uint64_t n, const std::string& what) {
    need(n, what);
    pos_ += n;
  }
  static std::string hex(const uint8_t* p, size_t n) {
    static const char* d = "0123456789abcdef";
    std::string s;
    for (size_t i = 0; i < n; ++i) {
      if (i) s += ' ';
      s += d[p[i] >> 4];
      s += d[p[i] & 15];
    }
    return s;
  }
  static std::string printable(const std::string& s) {
    std::string r;
    for (char c : s.substr(0, 64)) r += (c >= 32 && c < 127) ? c : '?';
    return s.size() > 64 ? r + "..." : r;
  }

  // MetaMap: uint32 count; per entry: name, type name, uint32 size, value. OpenVDB reads registered
  // fixed-size types with sizeof(T) whatever the stored size (so they must match), strings and unknown
  // types with the stored size, and parses "__delayedload" itself (checked below).
  void metadata(const std::string& what) {
    const uint64_t count_at = pos_;
    const uint32_t count = u32(what + " count");
    if (count > (1u << 20)) fail("absurd " + what + " count " + std::to_string(count) + " at byte " + std::to_string(count_at));
    for (uint32_t i = 0; i < count; ++i) {
      const uint64_t at = pos_;
      const std::string name = str(what + " name", 1u << 16);
      const std::string type = str(what + " type", 256);
      const uint64_t size_at = pos_;
      const uint32_t n = u32(what + " size");
      const std::string entry = what + " entry '" + printable(name) + "' (" + printable(type) + ", at byte " +
                                std::to_string(at) + ")";
      need(n, entry);
      const int fixed = fixed_size(type);
      if (fixed >= 0 && n != uint32_t(fixed))
        fail(entry + ": size " + std::to_string(n) + " at byte " + std::to_string(size_at) + ", expected " +
             std::to_string(fixed));
      if (type == "bool") {
        uint8_t b = 0;
        bytes(&b, 1, entry);
        if (b > 1) fail(entry + ": bool value " + std::to_string(b) + " at byte " + std::to_string(pos_ - 1));
      } else if (type == "__delayedload") {
        delayed_load(entry, n);
      } else {
        skip(n, entry);
      }
    }
  }
  static int fixed_size(const std::string& t) {
    static const std::pair<const char*, int> sizes[] = {
        {"bool", 1},   {"double", 8},  {"float", 4},    {"int32", 4},    {"int64", 8},   {"vec2i", 8},
        {"vec2s", 8},  {"vec2d", 16},  {"vec3i", 12},   {"vec3s", 12},   {"vec3d", 24},  {"vec4i", 16},
        {"vec4s", 16}, {"vec4d", 32},  {"mat4s", 64},   {"mat4d", 128},  {"ptidx32", 4}, {"ptidx64", 8},
        {"ptdataidx32", 4}, {"ptdataidx64", 8}};
    for (const auto& [name, size] : sizes)
      if (t == name) return size;
    return -1;  // string, __delayedload, unknown: variable
  }
  // io::DelayedLoadMetadata, n bytes: uint32 count · uint32 b1 · (b1 ? a Blosc chunk of count int8
  // : count int8) · uint32 b2 · (b2 == ~0 ? nothing : b2 ? a Blosc chunk of count int64 : count int64).
  void delayed_load(const std::string& entry, uint32_t n) {
    if (n == 0) return;
    const uint64_t start = pos_, end = pos_ + n;
    const uint64_t saved_limit = limit_;
    limit_ = end;
    const uint32_t count = u32(entry + " count");
    for (int part = 0; part < 2; ++part) {
      const uint64_t at = pos_;
      const uint32_t b = u32(entry + " byte count");
      if (part == 1 && b == 0xffffffffu) break;
      const uint64_t raw = uint64_t(count) * (part == 0 ? 1 : 8);
      if (b == 0) {
        skip(raw, entry + " table");
        continue;
      }
      // Blosc chunk header: version, versionlz, flags, typesize, uint32 nbytes, blocksize, cbytes.
      uint8_t h[16];
      if (b < 16) fail(entry + ": Blosc chunk of " + std::to_string(b) + " bytes at byte " + std::to_string(at) + " (< 16)");
      bytes(h, 16, entry + " Blosc header");
      const uint32_t nbytes = detail::load_raw<uint32_t>(h + 4, false), cbytes = detail::load_raw<uint32_t>(h + 12, false);
      if (nbytes != raw || cbytes != b)
        fail(entry + ": Blosc chunk at byte " + std::to_string(at + 4) + " holds " + std::to_string(nbytes) +
             " bytes in " + std::to_string(cbytes) + ", expected " + std::to_string(raw) + " in " + std::to_string(b));
      skip(b - 16, entry + " Blosc data");
    }
    (void)start;
    limit_ = saved_limit;
    pos_ = end;  // OpenVDB skips what is left of the entry
  }

  // Transform: string map type, then the map's fields (doubles). A frustum holds one more (linear) map.
  void transform(const std::string& which, bool nested) {
    const uint64_t at = pos_;
    const std::string type = str("map type of " + which, 64);
    static const std::pair<const char*, int> maps[] = {
        {"AffineMap", 128},         {"UnitaryMap", 128},        {"ScaleMap", 120},
        {"UniformScaleMap", 120},   {"TranslationMap", 24},     {"ScaleTranslateMap", 144},
        {"UniformScaleTranslateMap", 144}};
    for (const auto& [name, size] : maps)
      if (type == name) return skip(uint64_t(size), "transform (" + type + ") of " + which);
    if (type == "NonlinearFrustumMap" && !nested) {
      skip(64, "frustum of " + which);  // bbox (6 doubles), taper, depth
      return transform(which, /*nested=*/true);
    }
    fail(which + ": unknown transform map type '" + printable(type) + "' at byte " + std::to_string(at));
  }

  std::string path_, prefix_;
  std::FILE* f_ = nullptr;
  uint64_t size_ = 0, pos_ = 0, limit_ = 0;  // reads stay in [pos_, limit_)
};

}  // namespace

void check_vdb_points_file(const std::string& path) { VdbContainerCheck(path).run(); }

#if defined(SURFSTREAM_HAVE_OPENVDB)
namespace {

namespace vp = openvdb::points;

std::string one_line(std::string s) {
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  return s;
}

class VdbPointsReader final : public ParticleReader {
 public:
  VdbPointsReader(const std::string& path, const std::string& grid_name)
      : prefix_(path + ": vdb"), report_(upstream_call_line("OpenVDB", prefix_)) {
    check_vdb_points_file(path);  // our own checks first: OpenVDB trusts the file's sizes and offsets
    static std::once_flag once;
    std::call_once(once, [] { openvdb::initialize(); });
    guard([&] { open(path, grid_name); });
  }
  ~VdbPointsReader() override {
    UpstreamCall span(report_);
    OpenVdbCall call(detail::kVdbCallRelease);
    pos_.reset(); id32_.reset(); id64_.reset(); vel_.reset(); veld_.reset(); den_.reset(); dend_.reset();
    grid_.reset();
  }
  VdbPointsReader(const VdbPointsReader&) = delete;
  VdbPointsReader& operator=(const VdbPointsReader&) = delete;

  const ParticleFileInfo& info() const override { return info_; }

  size_t read(ParticleBlock& b, size_t max_count) override {
    b.clear();
    size_t n = 0;
    guard([&] { n = read_impl(b, max_count); });
    return n;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { detail::fail(prefix_, what); }

  // Marks the calls into OpenVDB that parse file bytes (detail::vdb_openvdb_call; fuzzing only).
  struct OpenVdbCall {
    explicit OpenVdbCall(int code) { (*this)(code); }
    void operator()(int code) const {
      if (detail::vdb_openvdb_call) *detail::vdb_openvdb_call = code;
    }
    ~OpenVdbCall() { (*this)(0); }
    OpenVdbCall(const OpenVdbCall&) = delete;
    OpenVdbCall& operator=(const OpenVdbCall&) = delete;
  };

  template <class F>
  void guard(F&& f) {
    UpstreamCall span(report_);
    try {
      f();
    } catch (const Error&) {
      throw;
    } catch (const std::exception& e) {
      fail(one_line(e.what()));
    }
  }

  // OpenVDB trusts the tree's sizes: a 12 KB file can make readGrid allocate (and touch)
  // 20 GB for minutes (fuzz/README.md, timeout-readGrid). While it parses the tree, the
  // address space is capped at what the process has mapped plus 512 MB + 64 bytes per file
  // byte (a legitimate tree's nodes take at most ~35x their masks' bytes), so such a file
  // ends in bad_alloc at once. Not under AddressSanitizer, whose shadow mappings dominate.
  class AddressSpaceCap {
   public:
    explicit AddressSpaceCap(uint64_t file_bytes) {
#ifndef SURFSTREAM_ASAN
      uint64_t pages = 0;
      if (std::FILE* f = std::fopen("/proc/self/statm", "r")) {
        unsigned long long vm = 0;
        if (std::fscanf(f, "%llu", &vm) == 1) pages = vm;
        std::fclose(f);
      }
      if (pages == 0 || getrlimit(RLIMIT_AS, &old_) != 0) return;
      cap_ = pages * uint64_t(sysconf(_SC_PAGESIZE)) + (512ull << 20) + 64 * file_bytes;
      rlimit r = old_;
      if (r.rlim_cur != RLIM_INFINITY && r.rlim_cur <= cap_) return;
      r.rlim_cur = rlim_t(cap_);
      set_ = setrlimit(RLIMIT_AS, &r) == 0;
#else
      (void)file_bytes;
#endif
    }
    ~AddressSpaceCap() {
      if (set_) setrlimit(RLIMIT_AS, &old_);
    }
    AddressSpaceCap(const AddressSpaceCap&) = delete;
    AddressSpaceCap& operator=(const AddressSpaceCap&) = delete;
    uint64_t cap() const { return set_ ? cap_ : 0; }

   private:
    rlimit old_{};
    uint64_t cap_ = 0;
    bool set_ = false;
  };

  void open(const std::string& path, const std::string& grid_name) {
    std::error_code size_ec;
    const uint64_t file_bytes = std::filesystem::file_size(path, size_ec);
    std::optional<AddressSpaceCap> as_cap(std::in_place, size_ec ? 0 : file_bytes);
    try {
      // One thread while capped: a new TBB worker's stack may not fit under the cap, and
      // OpenVDB's parallel tree teardown after a failed read would then terminate.
      tbb::task_arena serial(1, 1);
      serial.execute([&] { open_capped(path, grid_name); });
    } catch (const std::bad_alloc&) {
      const uint64_t cap = as_cap->cap();
      as_cap.reset();
      if (cap == 0) throw;
      fail("OpenVDB ran out of memory parsing the tree (address space capped at " +
           std::to_string(cap >> 20) + " MB for a " + std::to_string(file_bytes) +
           "-byte file): a malformed tree?");
    }
  }

  void open_capped(const std::string& path, const std::string& grid_name) {
    OpenVdbCall call(detail::kVdbCallOpen);
    std::optional<openvdb::io::File> file(std::in_place, path);
    file->setCopyMaxBytes(0);  // never copy the file to a temp dir for delayed loading
    file->open(/*delayLoad=*/true);
    call(detail::kVdbCallMetadata);
    openvdb::GridPtrVecPtr meta = file->readAllGridMetadata();  // metadata only, no voxel data
    call(0);
    std::string name;
    bool found = false;
    for (const auto& g : *meta) {
      if (!g->isType<vp::PointDataGrid>()) continue;
      if (!grid_name.empty() && g->getName() != grid_name) continue;
      name = g->getName();
      found = true;
      break;
    }
    if (!found) {
      std::string names;
      for (const auto& g : *meta) names += (names.empty() ? "" : ", ") + g->getName() + " (" + g->type() + ")";
      fail(grid_name.empty() ? "no PointDataGrid in file (grids: " + (names.empty() ? "none" : names) + ")"
                             : "no PointDataGrid named '" + grid_name + "' (grids: " + names + ")");
    }
    call(detail::kVdbCallReadGrid);
    grid_ = openvdb::gridPtrCast<vp::PointDataGrid>(file->readGrid(name));
    file->close();
    file.reset();
    meta.reset();
    call(0);
    find_mappings(path);
    if (!grid_) fail("grid '" + name + "' is not a PointDataGrid");
    info_.format = "vdb";
    // pointCount reads every leaf's last offset, which pages in (delay-loaded) voxel buffers.
    call(detail::kVdbCallPointCount);
    info_.declared_count = int64_t(vp::pointCount(grid_->tree()));
    call(0);
    // Attribute set from the first leaf's descriptor (all leaves of a grid share one descriptor).
    auto it = grid_->tree().cbeginLeaf();
    if (it) {
      const vp::AttributeSet::Descriptor& d = it->attributeSet().descriptor();
      if (d.find("P") == vp::AttributeSet::INVALID_POS) fail("PointDataGrid '" + name + "' has no 'P' attribute");
      id_name_ = pick(d, {"id"}, {"int32", "int64"});
      vel_name_ = pick(d, {"v", "velocity"}, {"vec3s", "vec3d"});
      den_name_ = pick(d, {"density", "rho"}, {"float", "double"});
    }
    info_.attributes = {!id_name_.empty(), !vel_name_.empty(), !den_name_.empty()};
    leaf_ = grid_->tree().beginLeaf();
  }

  static std::string pick(const vp::AttributeSet::Descriptor& d, std::initializer_list<const char*> names,
                          std::initializer_list<const char*> types) {
    for (const char* n : names) {
      size_t i = d.find(n);
      if (i == vp::AttributeSet::INVALID_POS) continue;
      const std::string& t = d.valueType(i);
      for (const char* ty : types)
        if (t == ty) return n;
    }
    return "";
  }

  // Opens handles for the current leaf.
  void start_leaf() {
    auto& leaf = *leaf_;
    const auto& set = leaf.attributeSet();
    const auto& d = set.descriptor();
    auto array = [&](const std::string& n) -> const vp::AttributeArray& {
      size_t i = d.find(n);
      if (i == vp::AttributeSet::INVALID_POS)
        fail("leaf at (" + std::to_string(leaf.origin().x()) + "," + std::to_string(leaf.origin().y()) + "," +
             std::to_string(leaf.origin().z()) + ") lacks attribute '" + n + "'");
      return leaf.constAttributeArray(i);
    };
    {
      OpenVdbCall call(detail::kVdbCallLeafAttributes);  // handles page in (delay-loaded) attribute arrays
      pos_.emplace(array("P"));
      id32_.reset(); id64_.reset(); vel_.reset(); veld_.reset(); den_.reset(); dend_.reset();
      if (!id_name_.empty()) {
        const auto& a = array(id_name_);
        if (a.valueType() == "int64") id64_.emplace(a); else id32_.emplace(a);
      }
      if (!vel_name_.empty()) {
        const auto& a = array(vel_name_);
        if (a.valueType() == "vec3d") veld_.emplace(a); else vel_.emplace(a);
      }
      if (!den_name_.empty()) {
        const auto& a = array(den_name_);
        if (a.valueType() == "double") dend_.emplace(a); else den_.emplace(a);
      }
    }
    // The voxel offsets index the attribute arrays unchecked (AttributeHandle::get): they must not
    // decrease, and the last must fit every array. Leaf origins far from 0 would overflow int32
    // voxel coordinates.
    const auto where = [&] {
      return "leaf at (" + std::to_string(leaf.origin().x()) + "," + std::to_string(leaf.origin().y()) + "," +
             std::to_string(leaf.origin().z()) + ")";
    };
    for (int c = 0; c < 3; ++c)
      if (leaf.origin()[c] < -(1 << 30) || leaf.origin()[c] > (1 << 30)) fail(where() + ": origin out of range");
    openvdb::Index64 prev = 0;
    for (openvdb::Index v = 0; v < vp::PointDataTree::LeafNodeType::SIZE; ++v) {
      const openvdb::Index64 o = leaf.getValue(v);
      if (o < prev) fail(where() + ": point offsets decrease at voxel " + std::to_string(v));
      prev = o;
    }
    auto fits = [&](const auto& h, const char* what) {
      if (h && prev > h->size())
        fail(where() + ": " + std::to_string(prev) + " points but attribute '" + what + "' holds " +
             std::to_string(h->size()));
    };
    fits(pos_, "P"); fits(id32_, id_name_.c_str()); fits(id64_, id_name_.c_str()); fits(vel_, vel_name_.c_str());
    fits(veld_, vel_name_.c_str()); fits(den_, den_name_.c_str()); fits(dend_, den_name_.c_str());
    voxel_ = 0;
    index_ = 0;
    end_ = 0;
    in_leaf_ = true;
  }

  // Delayed loading reads attribute pages through a read-only shared mapping of the whole file
  // (openvdb::io::MappedFile). Pages touched stay resident in this process until unmapped, so a
  // full pass would leave RSS at the file's size; we find the mapping in /proc/self/maps and
  // drop its pages (MADV_DONTNEED: a later access re-faults them from the page cache, the data
  // cannot change) every kDropPoints delivered points. No mapping found: nothing to drop.
  static constexpr uint64_t kDropPoints = 1u << 18;
  void find_mappings(const std::string& path) {
    std::error_code ec;
    const std::string canon = std::filesystem::canonical(path, ec).string();
    if (ec) return;
    std::ifstream maps("/proc/self/maps");
    std::string line;
    while (std::getline(maps, line)) {
      const size_t slash = line.find('/');
      if (slash == std::string::npos || line.compare(slash, std::string::npos, canon) != 0) continue;
      unsigned long a = 0, b = 0;
      if (std::sscanf(line.c_str(), "%lx-%lx", &a, &b) == 2 && b > a) maps_.push_back({a, b});
    }
  }
  void drop_mapped_pages() {
    for (const auto& [a, b] : maps_) ::madvise(reinterpret_cast<void*>(a), b - a, MADV_DONTNEED);
    since_drop_ = 0;
  }

  void finish_leaf() {
    if (since_drop_ >= kDropPoints) drop_mapped_pages();
    pos_.reset(); id32_.reset(); id64_.reset(); vel_.reset(); veld_.reset(); den_.reset(); dend_.reset();
    leaf_->clearAttributes(/*updateValueMask=*/false);  // drop this leaf's attribute buffers
    ++leaf_;
    in_leaf_ = false;
  }

  size_t read_impl(ParticleBlock& b, size_t max_count) {
    const AttributeSet& a = info_.attributes;
    const openvdb::math::Transform& xf = grid_->transform();
    size_t n = 0;
    while (n < max_count) {
      if (!in_leaf_) {
        if (!leaf_) break;
        start_leaf();
      }
      auto& leaf = *leaf_;
      // Find the next active voxel with points left.
      while (index_ == end_ && voxel_ < vp::PointDataTree::LeafNodeType::SIZE) {
        openvdb::Index v = voxel_++;
        if (!leaf.isValueOn(v)) continue;
        index_ = v == 0 ? 0 : openvdb::Index64(leaf.getValue(v - 1));
        end_ = openvdb::Index64(leaf.getValue(v));
        cur_voxel_ = v;
      }
      if (index_ == end_) {
        finish_leaf();
        continue;
      }
      const openvdb::Vec3d ijk = leaf.offsetToGlobalCoord(cur_voxel_).asVec3d();
      since_drop_ += std::min<uint64_t>(end_ - index_, max_count - n);
      for (; index_ < end_ && n < max_count; ++index_, ++n) {
        const openvdb::Vec3d w = xf.indexToWorld(ijk + openvdb::Vec3d(pos_->get(index_)));
        b.x.push_back(w.x()); b.y.push_back(w.y()); b.z.push_back(w.z());
        if (a.id) b.id.push_back(id64_ ? id64_->get(index_) : int64_t(id32_->get(index_)));
        if (a.velocity) {
          openvdb::Vec3f v = veld_ ? openvdb::Vec3f(veld_->get(index_)) : vel_->get(index_);
          b.vx.push_back(v.x()); b.vy.push_back(v.y()); b.vz.push_back(v.z());
        }
        if (a.density) b.density.push_back(dend_ ? float(dend_->get(index_)) : den_->get(index_));
      }
    }
    return n;
  }

  std::string prefix_;
  std::string report_;  // the line a fatal signal inside OpenVDB reports (formats/upstream_call.h)
  ParticleFileInfo info_;
  std::vector<std::pair<unsigned long, unsigned long>> maps_;  // [start, end) of the file's mapping
  uint64_t since_drop_ = 0;
  vp::PointDataGrid::Ptr grid_;
  vp::PointDataTree::LeafIter leaf_;
  bool in_leaf_ = false;
  openvdb::Index voxel_ = 0, cur_voxel_ = 0;
  openvdb::Index64 index_ = 0, end_ = 0;
  std::string id_name_, vel_name_, den_name_;
  std::optional<vp::AttributeHandle<openvdb::Vec3f>> pos_, vel_;
  std::optional<vp::AttributeHandle<openvdb::Vec3d>> veld_;
  std::optional<vp::AttributeHandle<int32_t>> id32_;
  std::optional<vp::AttributeHandle<int64_t>> id64_;
  std::optional<vp::AttributeHandle<float>> den_;
  std::optional<vp::AttributeHandle<double>> dend_;
};

}  // namespace

bool vdb_points_supported() { return true; }

std::unique_ptr<ParticleReader> open_vdb_points_reader(const std::string& path, const std::string& grid) {
  return std::make_unique<VdbPointsReader>(path, grid);
}

#else

bool vdb_points_supported() { return false; }

std::unique_ptr<ParticleReader> open_vdb_points_reader(const std::string& path, const std::string&) {
  detail::fail(path + ": vdb", "this build has no OpenVDB support (OpenVDB was not found at configure time)");
}

#endif

}  // namespace surfstream
