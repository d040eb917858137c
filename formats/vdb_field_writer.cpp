// The field's narrow band as an OpenVDB level set. See vdb_field_writer.h.
#include "formats/vdb_field_writer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <mutex>

#include "engine/error.h"

#if defined(SURFSTREAM_HAVE_OPENVDB)
#include <openvdb/openvdb.h>
#include <openvdb/tools/SignedFloodFill.h>
#endif

namespace surfstream {

namespace {

// The node value at `at`, or the far value outside the box (never-computed nodes hold it).
[[maybe_unused]] inline float node_value(const NodeBox& box, std::span<const float> phi, int64_t i, int64_t j,
                        int64_t k, float outside) {
  if (i < box.lo[0] || i > box.hi[0] || j < box.lo[1] || j > box.hi[1] || k < box.lo[2] ||
      k > box.hi[2])
    return outside;
  const int64_t nx = box.size(0), ny = box.size(1);
  return phi[size_t((k - box.lo[2]) * ny * nx + (j - box.lo[1]) * nx + (i - box.lo[0]))];
}

double band_width_of(const FieldVdbSettings& s) {
  double w = s.band_cells * s.dx;
  if (s.distance_field) w = std::min(w, 0.99 * (double(s.outside_value) - double(s.iso)));
  return w;
}

}  // namespace

#if defined(SURFSTREAM_HAVE_OPENVDB)

namespace {
using Tree = openvdb::FloatTree;
using Leaf = Tree::LeafNodeType;
using Int1 = Tree::RootNodeType::ChildNodeType::ChildNodeType;  // InternalNode<Leaf, 4>
using Int2 = Tree::RootNodeType::ChildNodeType;                 // InternalNode<Int1, 5>
// A leaf's voxel buffer lives on the heap, outside sizeof(Leaf); internal nodes' tables are inline.
constexpr uint64_t kLeafBytes = sizeof(Leaf) + Leaf::SIZE * sizeof(float);
}  // namespace

struct FieldVdbWriter::Impl {
  openvdb::FloatGrid::Ptr grid;
  std::mutex mutex;
  uint64_t bytes = 0, active = 0;
};

bool field_vdb_supported() { return true; }

uint64_t field_vdb_bytes_bound(const NodeBox& nodes) {
  auto tiles = [&](int64_t dim) {
    uint64_t n = 1;
    for (int a = 0; a < 3; ++a) n *= uint64_t((nodes.size(a) + dim - 1) / dim + 1);
    return n;
  };
  return tiles(Leaf::DIM) * kLeafBytes + tiles(Int1::DIM) * sizeof(Int1) +
         tiles(Int2::DIM) * sizeof(Int2) + sizeof(Tree) + 4096;
}

FieldVdbWriter::FieldVdbWriter(const FieldVdbSettings& s) : impl_(new Impl), s_(s) {
  if (!(s.dx > 0) || !std::isfinite(s.dx))
    throw Error(Stage::settings, "--field-vdb: the cell size must be positive");
  band_ = band_width_of(s);
  if (!(band_ > 0))
    throw Error(Stage::settings, "--field-vdb: the field's far value leaves no narrow band");
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
  auto& g = impl_->grid;
  g = openvdb::FloatGrid::create(float(band_));
  g->setName("surface");
  g->setGridClass(openvdb::GRID_LEVEL_SET);
  g->setSaveFloatAsHalf(false);
  auto xf = openvdb::math::Transform::createLinearTransform(s.dx);
  xf->postTranslate(openvdb::Vec3d(s.anchor[0], s.anchor[1], s.anchor[2]));
  g->setTransform(xf);
  g->insertMeta("surfstream_method", openvdb::StringMetadata(s.method));
  g->insertMeta("particle_radius", openvdb::DoubleMetadata(s.particle_radius));
  g->insertMeta("cell_size", openvdb::DoubleMetadata(s.dx));
  g->insertMeta("iso", openvdb::DoubleMetadata(s.iso));
  g->insertMeta("narrow_band_width", openvdb::DoubleMetadata(band_));
  g->insertMeta("distance_estimate",
                openvdb::StringMetadata(s.distance_field ? "phi - iso (distance-like field)"
                                                         : "phi / |grad phi| (central differences)"
                                                           ", phi = iso_c - c"));
  impl_->bytes = sizeof(Tree);
}

FieldVdbWriter::~FieldVdbWriter() = default;

double FieldVdbWriter::band_width() const { return band_; }

bool FieldVdbWriter::band_value(const NodeBox& box, std::span<const float> phi, const Index3& at,
                                float& d) const {
  const float out = s_.outside_value;
  const float v = node_value(box, phi, at[0], at[1], at[2], out);
  if (s_.distance_field) {
    d = v - s_.iso;
  } else {
    // Central differences, world units; the same float operations in every brick.
    const float h = float(0.5 / s_.dx);
    const float gx = (node_value(box, phi, at[0] + 1, at[1], at[2], out) -
                      node_value(box, phi, at[0] - 1, at[1], at[2], out)) * h;
    const float gy = (node_value(box, phi, at[0], at[1] + 1, at[2], out) -
                      node_value(box, phi, at[0], at[1] - 1, at[2], out)) * h;
    const float gz = (node_value(box, phi, at[0], at[1], at[2] + 1, out) -
                      node_value(box, phi, at[0], at[1], at[2] - 1, out)) * h;
    const float g = std::sqrt(gx * gx + gy * gy + gz * gz);
    if (!(g > 0)) return false;
    d = (v - s_.iso) / g;
  }
  return std::fabs(d) < float(band_);
}

void FieldVdbWriter::add(const NodeBox& box, std::span<const float> phi, const NodeBox& owned) {
  constexpr int64_t lo32 = std::numeric_limits<int32_t>::min() + 1;
  constexpr int64_t hi32 = std::numeric_limits<int32_t>::max() - 1;
  for (int a = 0; a < 3; ++a)
    if (owned.lo[a] < lo32 || owned.hi[a] > hi32)
      throw Error(Stage::lattice, "--field-vdb: a node index leaves OpenVDB's int32 range");
  // Compute the band first (no lock), then insert under the mutex.
  struct Voxel {
    openvdb::Coord c;
    float v;
  };
  std::vector<Voxel> band;
  Index3 at;
  float d = 0;
  for (at[2] = owned.lo[2]; at[2] <= owned.hi[2]; ++at[2])
    for (at[1] = owned.lo[1]; at[1] <= owned.hi[1]; ++at[1])
      for (at[0] = owned.lo[0]; at[0] <= owned.hi[0]; ++at[0])
        if (band_value(box, phi, at, d))
          band.push_back({openvdb::Coord(int32_t(at[0]), int32_t(at[1]), int32_t(at[2])), d});
  if (band.empty()) return;
  std::lock_guard<std::mutex> lock(impl_->mutex);
  Tree& tree = impl_->grid->tree();
  openvdb::FloatGrid::Accessor acc = impl_->grid->getAccessor();
  for (const Voxel& v : band) acc.setValueOn(v.c, v.v);
  impl_->active += band.size();
  const std::vector<openvdb::Index32> n = tree.nodeCount();  // leaves, Int1, Int2, root
  impl_->bytes = uint64_t(n[0]) * kLeafBytes + uint64_t(n[1]) * sizeof(Int1) +
                 uint64_t(n[2]) * sizeof(Int2) + sizeof(Tree);
  if (impl_->bytes > s_.memory_budget)
    throw Error(Stage::output, "--field-vdb: the narrow-band grid needs more than its " +
                                   std::to_string(s_.memory_budget >> 20) +
                                   " MiB share of --memory-limit; raise --memory-limit");
}

uint64_t FieldVdbWriter::active_voxels() const { return impl_->active; }
uint64_t FieldVdbWriter::memory_bytes() const { return impl_->bytes; }
uint64_t FieldVdbWriter::vdb_mem_usage() const { return impl_->grid->memUsage(); }

void FieldVdbWriter::write(const std::string& path) {
  try {
    // Inactive values inside the surface become −w (a level set's interior background), from
    // the signs of the active voxels; no node is added.
    openvdb::tools::signedFloodFill(impl_->grid->tree());
    openvdb::io::File(path).write({impl_->grid});
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    std::string m = e.what();
    for (char& c : m)
      if (c == '\n' || c == '\r') c = ' ';
    throw Error(Stage::output, path + ": " + m);
  }
}

#else

struct FieldVdbWriter::Impl {};
bool field_vdb_supported() { return false; }
uint64_t field_vdb_bytes_bound(const NodeBox&) { return 0; }
FieldVdbWriter::FieldVdbWriter(const FieldVdbSettings& s) : s_(s) {
  throw Error(Stage::settings,
              "--field-vdb: this build has no OpenVDB support (OpenVDB was not found at "
              "configure time)");
}
FieldVdbWriter::~FieldVdbWriter() = default;
double FieldVdbWriter::band_width() const { return band_width_of(s_); }
bool FieldVdbWriter::band_value(const NodeBox&, std::span<const float>, const Index3&,
                                float&) const {
  return false;
}
void FieldVdbWriter::add(const NodeBox&, std::span<const float>, const NodeBox&) {}
uint64_t FieldVdbWriter::active_voxels() const { return 0; }
uint64_t FieldVdbWriter::memory_bytes() const { return 0; }
uint64_t FieldVdbWriter::vdb_mem_usage() const { return 0; }
void FieldVdbWriter::write(const std::string&) {}

#endif

}  // namespace surfstream
