// Solid boundary from an OpenVDB level set. See vdb_boundary.h.
#include "formats/vdb_boundary.h"

#include <memory>
#include <mutex>

#include "engine/error.h"

#if defined(SURFSTREAM_HAVE_OPENVDB)
#include <openvdb/openvdb.h>
#include <openvdb/tools/Interpolation.h>
#endif

namespace surfstream {

#if defined(SURFSTREAM_HAVE_OPENVDB)

SolidBoundary load_vdb_boundary(const std::string& path) {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
  openvdb::FloatGrid::Ptr grid;
  try {
    openvdb::io::File file(path);
    file.open();
    openvdb::GridPtrVecPtr grids = file.getGrids();
    file.close();
    for (const openvdb::GridBase::Ptr& g : *grids) {
      auto f = openvdb::gridPtrCast<openvdb::FloatGrid>(g);
      if (!f) continue;
      if (!grid || f->getName() == "surface" || f->getName() == "solid") grid = f;
    }
  } catch (const std::exception& e) {
    throw Error(Stage::input, path + ": not a readable OpenVDB file (" + e.what() + ")");
  }
  if (!grid) throw Error(Stage::input, path + ": no float grid in the OpenVDB file");
  if (grid->getGridClass() != openvdb::GRID_LEVEL_SET)
    throw Error(Stage::input, path + ": grid '" + grid->getName() +
                                  "' is not a level set (--boundary-vdb needs one, negative inside)");
  const float background = grid->background();
  if (!(background > 0.0f))
    throw Error(Stage::input, path + ": level set background must be positive");
  std::shared_ptr<const openvdb::FloatGrid> g = grid;
  const double h = 0.5 * grid->voxelSize()[0];
  auto sample = [g](const double* w) {
    openvdb::tools::GridSampler<openvdb::FloatTree, openvdb::tools::BoxSampler> s(
        g->tree(), g->transform());
    return double(s.wsSample(openvdb::Vec3d(w[0], w[1], w[2])));
  };
  SolidBoundary b;
  b.distance = sample;
  b.gradient = [sample, h](const double* w, double* out) {
    for (int a = 0; a < 3; ++a) {
      double p[3] = {w[0], w[1], w[2]}, q[3] = {w[0], w[1], w[2]};
      p[a] += h;
      q[a] -= h;
      out[a] = (sample(p) - sample(q)) / (2.0 * h);
    }
  };
  return b;
}

#else

SolidBoundary load_vdb_boundary(const std::string&) {
  throw Error(Stage::settings, "--boundary-vdb: this build has no OpenVDB support");
}

#endif

}  // namespace surfstream
