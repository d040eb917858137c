// spray_slab.h — test_cli_spray's switching scene for --spray hysteresis tests (test_cli_spray.cpp,
// test_cli_shard.cpp's mpirun case).
#pragma once
#include <filesystem>
#include <fstream>
#include <string>

namespace surfstream::testing {

/// test_cli_spray's switching scene, frames 0-5 as dir/PREFIX<f>.ply: a 16 × 16 slab (ids
/// 100…) and 6 particles (ids 0-5) that are, frame by frame, attached to it (class 0: 2.2 r from
/// the nearest slab particle), 15 r above it (1: spray) or in the band between the rejoin link
/// and the link (2: 3.2 r; linked at 4 r, not at 2.5 r); spray_slab_class(p, f) is the class.
inline int spray_slab_class(int p, int f) {
  static const int raw[6][6] = {{0, 1, 0, 1, 0, 1}, {0, 1, 1, 0, 0, 1}, {1, 1, 1, 0, 0, 0},
                                {0, 0, 1, 1, 1, 1}, {1, 2, 2, 0, 0, 2}, {1, 2, 1, 2, 0, 2}};
  return raw[p][f];
}
inline void write_spray_slab(const std::filesystem::path& dir, const std::string& prefix) {
  const double height[3] = {0.02, 0.15, 0.03};
  for (int f = 0; f < 6; ++f) {
    std::ofstream o(dir / (prefix + std::to_string(f) + ".ply"));
    o << "ply\nformat ascii 1.0\nelement vertex " << 256 + 6
      << "\nproperty float x\nproperty float y\nproperty float z\nproperty int id\nend_header\n";
    for (int i = 0; i < 16; ++i)
      for (int k = 0; k < 16; ++k) o << 0.02 * i << " 0 " << 0.02 * k << " " << 100 + 16 * i + k << "\n";
    for (int p = 0; p < 6; ++p)
      o << 0.01 + 0.05 * p << " " << height[spray_slab_class(p, f)] << " 0.1 " << p << "\n";
  }
}

}  // namespace surfstream::testing
