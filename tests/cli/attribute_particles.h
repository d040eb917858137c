// Small particle files with velocity / density for the --attributes tests (built-in scenes carry
// neither): a jittered ball written as ASCII PLY with x y z [vx vy vz] [density].
#pragma once
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <string>
#include <vector>

namespace surfstream::testing {

using VelocityField = std::function<std::array<float, 3>(float, float, float)>;

/// Writes a ball of radius `radius` centred at `c` (grid spacing `s`, jitter 0.3·s) to `path`;
/// returns the particle count.
inline size_t write_attribute_ball(const std::filesystem::path& path, double radius, double s,
                                   const VelocityField& vel, bool density,
                                   std::array<double, 3> c = {0.0, 0.0, 0.0}) {
  std::mt19937 rng(1234);
  std::uniform_real_distribution<double> u(-0.15 * s, 0.15 * s);
  std::vector<std::array<float, 3>> pts;
  const int n = int(std::ceil(radius / s));
  for (int k = -n; k <= n; ++k)
    for (int j = -n; j <= n; ++j)
      for (int i = -n; i <= n; ++i) {
        const double x = i * s + u(rng), y = j * s + u(rng), z = k * s + u(rng);
        if (x * x + y * y + z * z <= radius * radius)
          pts.push_back({float(c[0] + x), float(c[1] + y), float(c[2] + z)});
      }
  std::ofstream f(path);
  f << "ply\nformat ascii 1.0\nelement vertex " << pts.size()
    << "\nproperty float x\nproperty float y\nproperty float z\n";
  if (vel) f << "property float vx\nproperty float vy\nproperty float vz\n";
  if (density) f << "property float density\n";
  f << "end_header\n";
  f.precision(9);
  for (const auto& p : pts) {
    f << p[0] << ' ' << p[1] << ' ' << p[2];
    if (vel) {
      const auto v = vel(p[0], p[1], p[2]);
      f << ' ' << v[0] << ' ' << v[1] << ' ' << v[2];
    }
    if (density) f << ' ' << 1000.0f + 50.0f * p[2];
    f << '\n';
  }
  return pts.size();
}

}  // namespace surfstream::testing
