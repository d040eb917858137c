// hdf5_reader.h — particles from HDF5 files through libhdf5 (serial): H5Part's layout (groups Step#N
// holding 1-D x, y, z and optional id, vx/vy/vz, density/rho) and a plain file's N×3 positions dataset.
// Cost: hyperslab reads of at most the caller's block size (converted to double/float/int64 by
// libhdf5); nothing is held whole. libhdf5's error printing is turned off; its failures become one
// Error(Stage::input, "<path>: hdf5: <what>") (libhdf5 is not thread-safe: one reader at a time).
#pragma once
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "formats/particle_reader.h"

namespace surfstream {

/// True when the file starts with the HDF5 signature (at byte 0, 512, 1024, ... as the spec allows).
bool has_hdf5_signature(const std::string& path);

struct H5PartStep {
  int64_t step = 0;           ///< N of "Step#N"
  std::optional<double> time; ///< the group's scalar attribute TimeValue (or time), when present
};
/// Every H5Part group "Step#N" at the file's root, ascending N.
std::vector<H5PartStep> list_h5part_steps(const std::string& path);

/// Opens `object` in `path`: a group (H5Part step: x, y, z datasets and optional id, vx/vy/vz,
/// density/rho) or an N×3 dataset of positions. `object` empty: the file's only Step#N group.
std::unique_ptr<ParticleReader> open_hdf5_reader(const std::string& path, const std::string& object);

}  // namespace surfstream
