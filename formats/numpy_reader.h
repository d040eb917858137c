// numpy_reader.h — reads particles from NumPy .npy arrays and .npz archives (zip of .npy).
// Spec: numpy.lib.format (NEP 1: magic "\x93NUMPY", versions 1.0/2.0/3.0, header dict with descr,
// fortran_order, shape); .npz is a zip (PKWARE APPNOTE; stored or deflated members, zip64 sizes).
// Cost: streamed, one bounded buffer per column cursor; deflated Fortran-order members are inflated
// once per column. Positions: an N×3 float32/float64 array, either byte order, C or Fortran order.
#pragma once
#include <memory>
#include <string>

#include "formats/particle_reader.h"

namespace surfstream {

/// Opens a .npy holding an N×3 float32/float64 array (no attributes).
std::unique_ptr<ParticleReader> open_npy_reader(const std::string& path);

/// Opens a .npz. Positions: the member named `key` (without ".npy"); when `key` is empty the first
/// of pos, positions, position, points, xyz, x that is N×3, else the single N×3 float member.
/// Attributes when members of matching length exist: id/ids (integers, N), velocity/velocities/vel/v
/// (N×3), density/densities/rho (N). Throws Error(Stage::input, "<path>: npz: <what>").
std::unique_ptr<ParticleReader> open_npz_reader(const std::string& path, const std::string& key = "");

}  // namespace surfstream
