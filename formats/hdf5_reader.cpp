#include "formats/hdf5_reader.h"

#include <hdf5.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "formats/byte_stream.h"
#include "formats/region_stream.h"
#include "formats/upstream_call.h"

namespace surfstream {
namespace {

// Owns one hid_t; closes it with the matching H5?close.
struct Hid {
  hid_t id = -1;
  herr_t (*close)(hid_t) = nullptr;
  Hid() = default;
  Hid(hid_t i, herr_t (*c)(hid_t)) : id(i), close(c) {}
  Hid(Hid&& o) noexcept : id(o.id), close(o.close) { o.id = -1; }
  Hid& operator=(Hid&& o) noexcept {
    reset();
    id = o.id; close = o.close; o.id = -1;
    return *this;
  }
  ~Hid() { reset(); }
  void reset() {
    if (id >= 0 && close) close(id);
    id = -1;
  }
  explicit operator bool() const { return id >= 0; }
};

void quiet() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

// The innermost libhdf5 error description of the current stack ("" when none).
std::string h5_reason() {
  std::string why;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_UPWARD,
      [](unsigned n, const H5E_error2_t* e, void* ud) -> herr_t {
        if (n == 0 && e && e->desc) *static_cast<std::string*>(ud) = e->desc;
        return 0;
      },
      &why);
  H5Eclear2(H5E_DEFAULT);
  return why;
}

[[noreturn]] void h5fail(const std::string& prefix, const std::string& what) {
  std::string why = h5_reason();
  for (char& c : why)
    if (c == '\n' || c == '\r') c = ' ';
  detail::fail(prefix, what + (why.empty() ? "" : " (libhdf5: " + detail::shorten(why) + ")"));
}

Hid open_file(const std::string& path, const std::string& prefix) {
  quiet();
  std::error_code ec;
  const uint64_t size = std::filesystem::file_size(path, ec);
  if (ec) detail::fail(prefix, "cannot stat: " + ec.message());
  if (size < 96) detail::fail(prefix, "file of " + std::to_string(size) + " bytes is too short for HDF5");
  if (!has_hdf5_signature(path)) detail::fail(prefix, "no HDF5 signature (\\x89HDF\\r\\n\\x1a\\n)");
  Hid fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  if (fapl) H5Pset_fclose_degree(fapl.id, H5F_CLOSE_STRONG);
  Hid f(H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl ? fapl.id : H5P_DEFAULT), H5Fclose);
  if (!f) h5fail(prefix, "cannot open the HDF5 file");
  return f;
}

bool is_step_name(const char* n, int64_t& step) {
  if (std::strncmp(n, "Step#", 5) != 0 || !n[5]) return false;
  int64_t v = 0;
  for (const char* p = n + 5; *p; ++p) {
    if (*p < '0' || *p > '9' || v > (int64_t(1) << 50)) return false;
    v = v * 10 + (*p - '0');
  }
  step = v;
  return true;
}

std::vector<int64_t> steps_of(hid_t file, const std::string& prefix) {
  std::vector<int64_t> steps;
  struct Ud { std::vector<int64_t>* s; } ud{&steps};
  herr_t rc = H5Literate(
      file, H5_INDEX_NAME, H5_ITER_NATIVE, nullptr,
      [](hid_t, const char* name, const H5L_info_t*, void* p) -> herr_t {
        int64_t s = 0;
        if (is_step_name(name, s)) static_cast<Ud*>(p)->s->push_back(s);
        return static_cast<Ud*>(p)->s->size() > 10000000 ? 1 : 0;
      },
      &ud);
  if (rc < 0) h5fail(prefix, "cannot list the file's root group");
  std::sort(steps.begin(), steps.end());
  steps.erase(std::unique(steps.begin(), steps.end()), steps.end());
  return steps;
}

// One dataset read in bounded hyperslabs: 1-D of N values, or N×3 (cols 3).
struct Column {
  Hid set, space;
  uint64_t rows = 0, cols = 1;
  std::string name;
};

class Hdf5Reader final : public ParticleReader {
 public:
  Hdf5Reader(const std::string& path, const std::string& object)
      : path_(path), prefix_(path + ": hdf5"), report_(upstream_call_line("libhdf5", prefix_)) {
    UpstreamCall span(report_);
    file_ = open_file(path, prefix_);
    std::string obj = object;
    if (obj.empty()) {
      std::vector<int64_t> s = steps_of(file_.id, prefix_);
      if (s.size() != 1)
        detail::fail(prefix_, s.empty() ? "no Step#N groups (give --h5-path to a positions dataset)"
                                        : std::to_string(s.size()) + " Step#N groups: reconstruct it as a sequence");
      obj = "Step#" + std::to_string(s[0]);
    }
    where_ = "'" + detail::shorten(obj) + "'";
    H5O_info_t oi;
    if (H5Lexists(file_.id, obj.c_str(), H5P_DEFAULT) <= 0) h5fail(prefix_, "no object " + where_ + " in the file");
    if (H5Oget_info_by_name2(file_.id, obj.c_str(), &oi, H5O_INFO_BASIC, H5P_DEFAULT) < 0) h5fail(prefix_, "cannot inspect " + where_);
    if (oi.type == H5O_TYPE_DATASET) {
      open_column(file_.id, obj, pos_[0], 3, true);
      interleaved_ = true;
    } else if (oi.type == H5O_TYPE_GROUP) {
      Hid g(H5Gopen2(file_.id, obj.c_str(), H5P_DEFAULT), H5Gclose);
      if (!g) h5fail(prefix_, "cannot open group " + where_);
      const char* xyz[3] = {"x", "y", "z"};
      for (int k = 0; k < 3; ++k) {
        if (!has(g.id, xyz[k])) detail::fail(prefix_, "group " + where_ + " has no dataset '" + xyz[k] + "'");
        open_column(g.id, xyz[k], pos_[k], 1, true);
        if (pos_[k].rows != pos_[0].rows) detail::fail(prefix_, "x, y and z of " + where_ + " differ in length");
      }
      const uint64_t n = pos_[0].rows;
      auto optional = [&](std::initializer_list<const char*> names, Column& c, bool integer) {
        for (const char* nm : names)
          if (has(g.id, nm)) {
            open_column(g.id, nm, c, 1, !integer, integer);
            if (c.rows != n) { c = Column(); continue; }
            return true;
          }
        return false;
      };
      info_.attributes.id = optional({"id", "ids"}, id_, true);
      const bool v = optional({"vx"}, vel_[0], false) && optional({"vy"}, vel_[1], false) &&
                     optional({"vz"}, vel_[2], false);
      info_.attributes.velocity = v;
      info_.attributes.density = optional({"density", "rho", "densities"}, den_, false);
    } else {
      detail::fail(prefix_, where_ + " is neither a group nor a dataset");
    }
    info_.format = "hdf5";
    info_.declared_count = int64_t(pos_[0].rows);
  }

  const ParticleFileInfo& info() const override { return info_; }

  size_t read(ParticleBlock& b, size_t max_count) override {
    UpstreamCall span(report_);
    b.clear();
    const uint64_t n = pos_[0].rows;
    const size_t k = size_t(std::min<uint64_t>(std::min<uint64_t>(max_count, n - done_), uint64_t(1) << 20));
    if (k == 0) return 0;
    b.x.resize(k); b.y.resize(k); b.z.resize(k);
    if (interleaved_) {
      scratch_.resize(3 * k);
      slab(pos_[0], k, H5T_NATIVE_DOUBLE, scratch_.data());
      for (size_t i = 0; i < k; ++i) {
        b.x[i] = scratch_[3 * i]; b.y[i] = scratch_[3 * i + 1]; b.z[i] = scratch_[3 * i + 2];
      }
    } else {
      slab(pos_[0], k, H5T_NATIVE_DOUBLE, b.x.data());
      slab(pos_[1], k, H5T_NATIVE_DOUBLE, b.y.data());
      slab(pos_[2], k, H5T_NATIVE_DOUBLE, b.z.data());
    }
    if (info_.attributes.id) { b.id.resize(k); slab(id_, k, H5T_NATIVE_INT64, b.id.data()); }
    if (info_.attributes.velocity) {
      b.vx.resize(k); b.vy.resize(k); b.vz.resize(k);
      slab(vel_[0], k, H5T_NATIVE_FLOAT, b.vx.data());
      slab(vel_[1], k, H5T_NATIVE_FLOAT, b.vy.data());
      slab(vel_[2], k, H5T_NATIVE_FLOAT, b.vz.data());
    }
    if (info_.attributes.density) { b.density.resize(k); slab(den_, k, H5T_NATIVE_FLOAT, b.density.data()); }
    done_ += k;
    return k;
  }

 private:
  static bool has(hid_t g, const char* name) { return H5Lexists(g, name, H5P_DEFAULT) > 0; }

  void open_column(hid_t loc, const std::string& name, Column& c, uint64_t cols, bool floating,
                   bool integer = false) {
    const std::string w = "dataset '" + detail::shorten(name) + "' of " + where_;
    c.name = w;
    c.set = Hid(H5Dopen2(loc, name.c_str(), H5P_DEFAULT), H5Dclose);
    if (!c.set) h5fail(prefix_, "cannot open " + w);
    Hid type(H5Dget_type(c.set.id), H5Tclose);
    if (!type) h5fail(prefix_, "cannot read the type of " + w);
    const H5T_class_t cls = H5Tget_class(type.id);
    if (integer && cls != H5T_INTEGER) detail::fail(prefix_, w + " is not of an integer type");
    if (floating && cls != H5T_FLOAT && !(cols == 1 && cls == H5T_INTEGER))
      detail::fail(prefix_, w + " is not of a floating-point type");
    const size_t esize = H5Tget_size(type.id);
    if (esize == 0 || esize > 16) detail::fail(prefix_, w + " has an element size of " + std::to_string(esize));
    c.space = Hid(H5Dget_space(c.set.id), H5Sclose);
    if (!c.space) h5fail(prefix_, "cannot read the shape of " + w);
    const int rank = H5Sget_simple_extent_ndims(c.space.id);
    hsize_t dims[2] = {0, 0};
    if (rank < 1 || rank > 2 || H5Sget_simple_extent_dims(c.space.id, dims, nullptr) < 0)
      detail::fail(prefix_, w + " has rank " + std::to_string(rank) + " (expected 1 or 2)");
    const uint64_t dcols = rank == 2 ? dims[1] : 1;
    if (dcols != cols)
      detail::fail(prefix_, w + " has shape (" + std::to_string(dims[0]) + (rank == 2 ? ", " + std::to_string(dims[1]) : ",") +
                                ")" + (cols == 3 ? ", expected (N, 3)" : ", expected (N,)"));
    c.rows = dims[0];
    c.cols = cols;
    // A contiguous dataset must have all its bytes in the file (a truncated or lying header).
    Hid dcpl(H5Dget_create_plist(c.set.id), H5Pclose);
    const uint64_t need = detail::mul_sat(detail::mul_sat(c.rows, cols), esize);
    if (dcpl && H5Pget_layout(dcpl.id) == H5D_CONTIGUOUS) {
      haddr_t at = H5Dget_offset(c.set.id);
      std::error_code ec;
      const uint64_t fsize = std::filesystem::file_size(path_, ec);
      if (need > 0 && (at == HADDR_UNDEF || ec || at > fsize || need > fsize - at))
        detail::fail(prefix_, w + " needs " + std::to_string(need) + " bytes past the end of the file (truncated)");
    }
  }

  // Reads rows [done_, done_ + k) of c as `mem` into dst.
  void slab(Column& c, size_t k, hid_t mem, void* dst) {
    hsize_t start[2] = {hsize_t(done_), 0}, count[2] = {hsize_t(k), hsize_t(c.cols)};
    const int rank = c.cols == 1 ? 1 : 2;
    Hid ms(H5Screate_simple(rank, count, nullptr), H5Sclose);
    if (!ms || H5Sselect_hyperslab(c.space.id, H5S_SELECT_SET, start, nullptr, count, nullptr) < 0)
      h5fail(prefix_, "cannot select rows of " + c.name);
    if (H5Dread(c.set.id, mem, ms.id, c.space.id, H5P_DEFAULT, dst) < 0)
      h5fail(prefix_, "cannot read rows " + std::to_string(done_) + ".." + std::to_string(done_ + k) + " of " + c.name);
  }

  std::string path_, prefix_, report_, where_;
  Hid file_;
  Column pos_[3], id_, vel_[3], den_;
  bool interleaved_ = false;
  uint64_t done_ = 0;
  std::vector<double> scratch_;
  ParticleFileInfo info_;
};

}  // namespace

bool has_hdf5_signature(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return false;
  bool ok = false;
  for (long at = 0; at <= (1L << 20) && !ok; at = at == 0 ? 512 : at * 2) {
    unsigned char m[8];
    if (std::fseek(f, at, SEEK_SET) != 0 || std::fread(m, 1, 8, f) != 8) break;
    ok = std::memcmp(m, "\x89HDF\r\n\x1a\n", 8) == 0;
  }
  std::fclose(f);
  return ok;
}

std::vector<H5PartStep> list_h5part_steps(const std::string& path) {
  const std::string prefix = path + ": hdf5";
  const std::string report = upstream_call_line("libhdf5", prefix);
  UpstreamCall span(report);
  Hid f = open_file(path, prefix);
  std::vector<H5PartStep> out;
  for (int64_t n : steps_of(f.id, prefix)) {
    H5PartStep st;
    st.step = n;
    const std::string g = "Step#" + std::to_string(n);
    for (const char* name : {"TimeValue", "time"}) {
      if (H5Aexists_by_name(f.id, g.c_str(), name, H5P_DEFAULT) <= 0) continue;
      Hid a(H5Aopen_by_name(f.id, g.c_str(), name, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
      Hid sp(a ? H5Aget_space(a.id) : -1, H5Sclose);
      double v = 0;
      if (sp && H5Sget_simple_extent_npoints(sp.id) == 1 && H5Aread(a.id, H5T_NATIVE_DOUBLE, &v) >= 0) {
        st.time = v;
        break;
      }
    }
    H5Eclear2(H5E_DEFAULT);
    out.push_back(st);
  }
  return out;
}

std::unique_ptr<ParticleReader> open_hdf5_reader(const std::string& path, const std::string& object) {
  return std::make_unique<Hdf5Reader>(path, object);
}

}  // namespace surfstream
