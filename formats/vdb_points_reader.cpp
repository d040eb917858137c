#include "formats/vdb_points_reader.h"

#include "formats/byte_stream.h"

#if defined(SURFSTREAM_HAVE_OPENVDB)
#include <openvdb/openvdb.h>
#include <openvdb/points/AttributeArray.h>
#include <openvdb/points/PointCount.h>
#include <openvdb/points/PointDataGrid.h>

#include <sys/mman.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <optional>
#include <utility>
#include <vector>
#endif

namespace surfstream {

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
  VdbPointsReader(const std::string& path, const std::string& grid_name) : prefix_(path + ": vdb") {
    static std::once_flag once;
    std::call_once(once, [] { openvdb::initialize(); });
    guard([&] { open(path, grid_name); });
  }

  const ParticleFileInfo& info() const override { return info_; }

  size_t read(ParticleBlock& b, size_t max_count) override {
    b.clear();
    size_t n = 0;
    guard([&] { n = read_impl(b, max_count); });
    return n;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { detail::fail(prefix_, what); }

  template <class F>
  void guard(F&& f) {
    try {
      f();
    } catch (const Error&) {
      throw;
    } catch (const std::exception& e) {
      fail(one_line(e.what()));
    }
  }

  void open(const std::string& path, const std::string& grid_name) {
    openvdb::io::File file(path);
    file.setCopyMaxBytes(0);  // never copy the file to a temp dir for delayed loading
    file.open(/*delayLoad=*/true);
    openvdb::GridPtrVecPtr meta = file.readAllGridMetadata();  // metadata only, no voxel data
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
    grid_ = openvdb::gridPtrCast<vp::PointDataGrid>(file.readGrid(name));
    file.close();
    find_mappings(path);
    if (!grid_) fail("grid '" + name + "' is not a PointDataGrid");
    info_.format = "vdb";
    info_.declared_count = int64_t(vp::pointCount(grid_->tree()));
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
