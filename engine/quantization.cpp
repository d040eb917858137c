#include "engine/quantization.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <cstdio>
#include <cstring>
#include <sstream>

#include "engine/error.h"

namespace surfstream {

namespace {

std::string fmt_box(const std::array<double, 3>& lo, const std::array<double, 3>& hi) {
  std::ostringstream s;
  s.precision(9);
  s << "[" << lo[0] << "," << lo[1] << "," << lo[2] << "].." << "[" << hi[0] << "," << hi[1]
    << "," << hi[2] << "]";
  return s.str();
}

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.9g", v);
  return buf;
}

}  // namespace

Quantization make_quantization(const Lattice& lattice, std::array<double, 3> domain_lo,
                               std::array<double, 3> domain_hi) {
  const double dx = lattice.dx;
  if (!(dx > 0.0) || !std::isfinite(dx))
    throw Error(Stage::lattice, "quantization: cell size must be finite and > 0");
  for (int a = 0; a < 3; ++a) {
    if (!std::isfinite(domain_lo[a]) || !std::isfinite(domain_hi[a]) ||
        !(domain_lo[a] <= domain_hi[a]))
      throw Error(Stage::lattice, "quantization: invalid domain " + fmt_box(domain_lo, domain_hi));
  }

  const double step = quantization_step(dx);
  if (step < double(std::numeric_limits<float>::min()) ||
      step > double(std::numeric_limits<float>::max()) / 4)
    throw Error(Stage::lattice, "quantization: cell size out of float range");

  constexpr double kLimit = 8388608.0;  // 2^23
  const std::string advice =
      " — float32 positions would merge quantization steps; limit the domain with --clip-box or "
      "--domain, or move --anchor next to the particles";

  // The grid holds every lattice plane anchor + i·dx exactly (i·N steps from the anchor).
  Quantization q;
  q.step = float(step);
  double origin[3];
  double need = 0.0;  // steps needed above origin on the widest axis
  for (int a = 0; a < 3; ++a) {
    const double k = std::floor((domain_lo[a] - lattice.anchor[a]) / step);
    origin[a] = lattice.anchor[a] + k * step;
    if (std::fabs(origin[a] / step) >= kLimit)
      throw Error(Stage::lattice, "quantization: domain " + fmt_box(domain_lo, domain_hi) +
                                      " lies more than 2^23 steps of " + num(step) +
                                      " from the origin" + advice);
    q.origin[a] = float(origin[a]) + 0.0f;  // +0.0 turns -0 into +0
    if (double(q.origin[a]) > origin[a]) q.origin[a] = std::nextafter(q.origin[a], -INFINITY);
    need = std::max(need, std::ceil((domain_hi[a] - double(q.origin[a])) / step) + 1.0);
  }
  int bits = 1;
  while (bits <= 31 && std::ldexp(1.0, bits) - 1.0 < need) ++bits;
  if (bits > 30)
    throw Error(Stage::lattice, "quantization: domain " + fmt_box(domain_lo, domain_hi) +
                                    " needs more than 30 bits per axis" + advice);
  const double range = step * (std::ldexp(1.0, bits) - 1.0);
  for (int a = 0; a < 3; ++a) {
    if ((std::fabs(origin[a]) + range) / step >= kLimit)
      throw Error(Stage::lattice,
                  "quantization: domain " + fmt_box(domain_lo, domain_hi) + " needs " +
                      std::to_string(bits) + "-bit steps of " + num(step) +
                      " at origin " + num(origin[a]) + " (>= 2^23 steps)" + advice);
  }
  q.bits = bits;
  q.range = float(range);
  return q;
}

double quantization_step(double dx) {
  return dx / kQuantizationCellDivisor;
}

bool same(const Quantization& a, const Quantization& b) {
  return a.bits == b.bits && std::memcmp(&a.range, &b.range, sizeof(float)) == 0 &&
         std::memcmp(&a.step, &b.step, sizeof(float)) == 0 &&
         std::memcmp(a.origin.data(), b.origin.data(), sizeof(a.origin)) == 0;
}

bool contains(const Quantization& q, const std::array<double, 3>& lo,
              const std::array<double, 3>& hi) {
  for (int a = 0; a < 3; ++a) {
    const double o = q.origin[a];
    if (!(lo[a] >= o) || !(hi[a] <= o + double(q.range)) || !(lo[a] <= hi[a])) return false;
  }
  return true;
}

}  // namespace surfstream

namespace surfstream {

AttributeQuantization make_attribute_quantization(const std::string& name, int components,
                                                  const std::array<float, 3>& lo,
                                                  const std::array<float, 3>& hi, int bits) {
  if (components < 1 || components > 3)
    throw Error(Stage::encode, "attribute " + name + ": 1..3 components");
  if (bits < 1 || bits > 30) throw Error(Stage::encode, "attribute " + name + ": bits 1..30");
  AttributeQuantization q;
  q.name = name;
  q.components = components;
  q.bits = bits;
  float range = 0.f;
  for (int c = 0; c < components; ++c) {
    if (!std::isfinite(lo[c]) || !std::isfinite(hi[c]) || !(lo[c] <= hi[c]))
      throw Error(Stage::encode, "attribute " + name + ": value range is not finite");
    q.origin[c] = lo[c] + 0.0f;  // -0 -> +0
    const float d = hi[c] - lo[c];
    if (!std::isfinite(d))
      throw Error(Stage::encode, "attribute " + name + ": value range overflows float");
    range = std::max(range, d);
  }
  q.range = range > 0.f ? std::nextafter(range, INFINITY) : 1.f;
  if (!std::isfinite(q.range))
    throw Error(Stage::encode, "attribute " + name + ": value range overflows float");
  return q;
}

}  // namespace surfstream
