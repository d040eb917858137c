// Separable grid smoothing. See grid_smoothing.h.
#include "engine/node_stages/grid_smoothing.h"

#include <algorithm>
#include <vector>

#include "engine/error.h"

namespace surfstream {
namespace {

// One 1D sweep along `axis` from `in` to `out` (both box-sized, x fastest).
template <bool kGauss>
void sweep(const float* in, float* out, int64_t nx, int64_t ny, int64_t nz, int axis,
           float outside) {
  const int64_t stride = axis == 0 ? 1 : axis == 1 ? nx : nx * ny;
  const int64_t n_axis = axis == 0 ? nx : axis == 1 ? ny : nz;
  const float third = 1.0f / 3.0f;
  for (int64_t k = 0; k < nz; ++k)
    for (int64_t j = 0; j < ny; ++j)
      for (int64_t i = 0; i < nx; ++i) {
        const int64_t m = (k * ny + j) * nx + i;
        const int64_t pos = axis == 0 ? i : axis == 1 ? j : k;
        const float a = pos > 0 ? in[m - stride] : outside;
        const float b = in[m];
        const float c = pos + 1 < n_axis ? in[m + stride] : outside;
        if constexpr (kGauss)
          out[m] = ((a + (b + b)) + c) * 0.25f;
        else
          out[m] = ((a + b) + c) * third;
      }
}

}  // namespace

GridSmoothing::GridSmoothing(const GridSmoothingSettings& s) : settings_(s) {
  if (s.passes < 0 || s.passes > 64)
    throw Error(Stage::settings, "grid smoothing passes must be in [0, 64]");
}

std::string GridSmoothing::name() const {
  switch (settings_.mode) {
    case GridSmoothingSettings::Mode::box: return "grid-box";
    case GridSmoothingSettings::Mode::gaussian: return "grid-gaussian";
    case GridSmoothingSettings::Mode::min: return "grid-min";
  }
  return "grid";
}

void GridSmoothing::apply(const Lattice&, const NodeBox& box, std::span<float> phi, float,
                          float outside) const {
  if (settings_.passes == 0) return;
  const int64_t nx = box.size(0), ny = box.size(1), nz = box.size(2);
  const size_t n = size_t(nx * ny * nz);
  std::vector<float> a(n), b(n);
  const bool gauss = settings_.mode == GridSmoothingSettings::Mode::gaussian;
  const bool keep_lower = settings_.mode == GridSmoothingSettings::Mode::min;
  for (int pass = 0; pass < settings_.passes; ++pass) {
    // phi -> a (x) -> b (y) -> a (z)
    if (gauss) {
      sweep<true>(phi.data(), a.data(), nx, ny, nz, 0, outside);
      sweep<true>(a.data(), b.data(), nx, ny, nz, 1, outside);
      sweep<true>(b.data(), a.data(), nx, ny, nz, 2, outside);
    } else {
      sweep<false>(phi.data(), a.data(), nx, ny, nz, 0, outside);
      sweep<false>(a.data(), b.data(), nx, ny, nz, 1, outside);
      sweep<false>(b.data(), a.data(), nx, ny, nz, 2, outside);
    }
    if (keep_lower)
      for (size_t m = 0; m < n; ++m) phi[m] = std::min(phi[m], a[m]);
    else
      std::copy(a.begin(), a.end(), phi.begin());
  }
}

}  // namespace surfstream
