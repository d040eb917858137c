// Uniform neighbour grid. See neighbor_grid.h.
#include "engine/neighbor_grid.h"

#include <algorithm>
#include <cmath>
#include <immintrin.h>

#include "engine/error.h"

namespace surfstream {

void NeighborGrid::build(const float* x, const float* y, const float* z, size_t n,
                         double radius, int cells_per_radius) {
  if (!(radius > 0.0) || !std::isfinite(radius))
    throw Error(Stage::settings, "neighbour grid radius must be positive and finite");
  if (n >= size_t(UINT32_MAX)) throw Error(Stage::settings, "neighbour grid: too many points");
  x_ = x;
  y_ = y;
  z_ = z;
  n_ = n;
  radius_ = radius;
  double hi[3] = {0, 0, 0};
  const float* c[3] = {x, y, z};
  for (int a = 0; a < 3; ++a) {
    lo_[a] = hi[a] = n ? double(c[a][0]) : 0.0;
    for (size_t i = 1; i < n; ++i) {
      lo_[a] = std::min(lo_[a], double(c[a][i]));
      hi[a] = std::max(hi[a], double(c[a][i]));
    }
  }
  // Cells at least the radius wide (a query then spans ≤ 3 cells per axis); widened while the
  // grid would hold far more cells than points (sparse sets: droplets far apart).
  if (cells_per_radius < 1) throw Error(Stage::settings, "neighbour grid: cells_per_radius < 1");
  cell_ = radius / double(cells_per_radius);
  auto dims = [&](double cell) {
    double total = 1.0;
    for (int a = 0; a < 3; ++a) {
      dim_[a] = int64_t(std::floor((hi[a] - lo_[a]) / cell)) + 1;
      total *= double(dim_[a]);
    }
    return total;
  };
  while (dims(cell_) > 2.0 * double(n) + 64.0) cell_ *= 1.5;
  inv_cell_ = 1.0 / cell_;
  const size_t cells = size_t(dim_[0] * dim_[1] * dim_[2]);
  cell_start_.assign(cells + 1, 0);
  std::vector<uint32_t> cell_of(n);
  for (size_t i = 0; i < n; ++i) {
    const size_t cc = size_t((cell_coord(z[i], 2) * dim_[1] + cell_coord(y[i], 1)) * dim_[0] +
                             cell_coord(x[i], 0));
    cell_of[i] = uint32_t(cc);
    cell_start_[cc + 1]++;
  }
  for (size_t k = 0; k < cells; ++k) cell_start_[k + 1] += cell_start_[k];
  order_.resize(n);
  std::vector<uint32_t> fill(cell_start_.begin(), cell_start_.end() - 1);
  for (size_t i = 0; i < n; ++i) order_[fill[cell_of[i]]++] = uint32_t(i);  // ascending per cell
  xs_.clear();
  ys_.clear();
  zs_.clear();
  if (cell_ < radius) {
    xs_.resize(n);
    ys_.resize(n);
    zs_.resize(n);
    for (size_t t = 0; t < n; ++t) {
      xs_[t] = x[order_[t]];
      ys_[t] = y[order_[t]];
      zs_[t] = z[order_[t]];
    }
  }
}

bool NeighborGrid::collect(double qx, double qy, double qz, double radius,
                           std::vector<uint32_t>& out) const {
  out.clear();
  if (n_ == 0) return true;
  int64_t lo[3], hi[3];
  cell_range(qx, qy, qz, radius, lo, hi);
  const int64_t x0 = lo[0], x1 = hi[0], y0 = lo[1], y1 = hi[1], z0 = lo[2], z1 = hi[2];
  const double r2 = radius * radius;
  bool sorted = true;
  auto scan = [&](uint32_t b, uint32_t e) {
    for (uint32_t t = b; t < e; ++t) {
      const uint32_t p = order_[t];
      const double dx = double(x_[p]) - qx, dy = double(y_[p]) - qy, dz = double(z_[p]) - qz;
      if (dx * dx + dy * dy + dz * dz < r2) {
        sorted = sorted && (out.empty() || out.back() < p);
        out.push_back(p);
      }
    }
  };
  if (cell_ >= radius) {  // the 3×3×3 block around q
    for (int64_t k = z0; k <= z1; ++k)
      for (int64_t j = y0; j <= y1; ++j) {
        const size_t row = size_t((k * dim_[1] + j) * dim_[0]);
        scan(cell_start_[row + size_t(x0)], cell_start_[row + size_t(x1) + 1]);
      }
    return sorted;
  }
  // Fine cells: only the rows the sphere meets, each clipped to its x span (visit_cells).
  size_t n = 0;
  visit_cells(qx, qy, qz, radius, [&](size_t c0, size_t c1) {
    const uint32_t b = cell_start_[c0], e = cell_start_[c1];
    if (out.size() < n + (e - b) + 2) out.resize(2 * (n + (e - b) + 2));
    n = scan_fine(b, e, qx, qy, qz, r2, out.data(), n);
    return true;
  });
  out.resize(n);
  for (size_t k = 1; k < n && sorted; ++k) sorted = out[k - 1] < out[k];
  return sorted;
}

// The exact test on the cell-ordered copies, two candidates per step (SSE2 doubles: the same
// IEEE operations as the scalar expression, so the same accepted set), appended without
// branches (half the candidates are accepted: a branch per candidate mispredicts often).
// AVX-512 (F + VL): eight candidates a step, the accepted indices packed in a register and
// stored as a whole step (o has room for e − b + 2 more, and a step stores 8 ≤ e − t).
#pragma GCC push_options
#pragma GCC target("avx512f,avx512vl")
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
static uint32_t scan_fine_avx512(const float* xs, const float* ys, const float* zs,
                                 const uint32_t* ord, uint32_t t, uint32_t e, double qx,
                                 double qy, double qz, double r2, uint32_t* o, size_t& n) {
  const __m512d vqx = _mm512_set1_pd(qx), vqy = _mm512_set1_pd(qy), vqz = _mm512_set1_pd(qz);
  const __m512d vr2 = _mm512_set1_pd(r2);
  for (; t + 8 <= e; t += 8) {
    const __m512d dx = _mm512_sub_pd(_mm512_cvtps_pd(_mm256_loadu_ps(xs + t)), vqx);
    const __m512d dy = _mm512_sub_pd(_mm512_cvtps_pd(_mm256_loadu_ps(ys + t)), vqy);
    const __m512d dz = _mm512_sub_pd(_mm512_cvtps_pd(_mm256_loadu_ps(zs + t)), vqz);
    const __m512d d2 = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)),
                                     _mm512_mul_pd(dz, dz));
    const __mmask8 m = _mm512_cmp_pd_mask(d2, vr2, _CMP_LT_OQ);
    const __m256i idx = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(ord + t));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(o + n), _mm256_maskz_compress_epi32(m, idx));
    n += size_t(__builtin_popcount(unsigned(m)));
  }
  return t;
}
#pragma GCC diagnostic pop
#pragma GCC pop_options

size_t NeighborGrid::scan_fine(uint32_t b, uint32_t e, double qx, double qy, double qz,
                               double r2, uint32_t* o, size_t n) const {
  const uint32_t* ord = order_.data();
  uint32_t t = b;
  static const bool avx512 = __builtin_cpu_supports("avx512f") &&
                             __builtin_cpu_supports("avx512vl");
  if (avx512 && e - t >= 8)
    t = scan_fine_avx512(xs_.data(), ys_.data(), zs_.data(), ord, t, e, qx, qy, qz, r2, o, n);
#if defined(__SSE2__)
  const __m128d vqx = _mm_set1_pd(qx), vqy = _mm_set1_pd(qy), vqz = _mm_set1_pd(qz);
  const __m128d vr2 = _mm_set1_pd(r2);
  for (; t + 2 <= e; t += 2) {
    const __m128d px = _mm_cvtps_pd(_mm_castsi128_ps(
        _mm_loadl_epi64(reinterpret_cast<const __m128i*>(xs_.data() + t))));
    const __m128d py = _mm_cvtps_pd(_mm_castsi128_ps(
        _mm_loadl_epi64(reinterpret_cast<const __m128i*>(ys_.data() + t))));
    const __m128d pz = _mm_cvtps_pd(_mm_castsi128_ps(
        _mm_loadl_epi64(reinterpret_cast<const __m128i*>(zs_.data() + t))));
    const __m128d dx = _mm_sub_pd(px, vqx), dy = _mm_sub_pd(py, vqy), dz = _mm_sub_pd(pz, vqz);
    const __m128d d2 =
        _mm_add_pd(_mm_add_pd(_mm_mul_pd(dx, dx), _mm_mul_pd(dy, dy)), _mm_mul_pd(dz, dz));
    const int mask = _mm_movemask_pd(_mm_cmplt_pd(d2, vr2));
    o[n] = ord[t];
    n += size_t(mask & 1);
    o[n] = ord[t + 1];
    n += size_t(mask >> 1);
  }
#endif
  for (; t < e; ++t) {
    const double dx = double(xs_[t]) - qx, dy = double(ys_[t]) - qy, dz = double(zs_[t]) - qz;
    o[n] = ord[t];
    n += size_t(dx * dx + dy * dy + dz * dz < r2);
  }
  return n;
}

size_t NeighborGrid::gather(double qx, double qy, double qz, double radius,
                            std::vector<uint32_t>& buf) const {
  if (buf.size() < n_ + 2) buf.resize(n_ + 2);
  const double r2 = radius * radius;
  uint32_t* o = buf.data();
  size_t n = 0;
  if (xs_.empty()) {  // cells ≥ the build radius (a sparse set): no cell-ordered copies
    visit_cells(qx, qy, qz, radius, [&](size_t c0, size_t c1) {
      for (uint32_t t = cell_start_[c0], e = cell_start_[c1]; t < e; ++t) {
        const uint32_t p = order_[t];
        const double dx = double(x_[p]) - qx, dy = double(y_[p]) - qy, dz = double(z_[p]) - qz;
        o[n] = p;
        n += size_t(dx * dx + dy * dy + dz * dz < r2);
      }
      return true;
    });
    return n;
  }
  visit_cells(qx, qy, qz, radius, [&](size_t c0, size_t c1) {
    n = scan_fine(cell_start_[c0], cell_start_[c1], qx, qy, qz, r2, o, n);
    return true;
  });
  return n;
}

size_t NeighborGrid::count_within(double qx, double qy, double qz, double radius,
                                  size_t limit) const {
  const double r2 = radius * radius;
  const bool fine = !xs_.empty();
  size_t k = 0;
  visit_cells(qx, qy, qz, radius, [&](size_t c0, size_t c1) {
    for (uint32_t t = cell_start_[c0], e = cell_start_[c1]; t < e; ++t) {
      const uint32_t p = order_[t];
      const double dx = double(fine ? xs_[t] : x_[p]) - qx,
                   dy = double(fine ? ys_[t] : y_[p]) - qy,
                   dz = double(fine ? zs_[t] : z_[p]) - qz;
      if (dx * dx + dy * dy + dz * dz < r2 && ++k >= limit) return false;
    }
    return true;
  });
  return k;
}

void NeighborGrid::sort_ascending(uint32_t* a, size_t n) {
  // Runs ascend per cell, so short lists (a few dozen neighbours) sort faster by insertion
  // than by std::sort. The same result either way.
  if (n > 96) {
    std::sort(a, a + n);
    return;
  }
  for (size_t i = 1; i < n; ++i) {
    const uint32_t v = a[i];
    size_t k = i;
    for (; k > 0 && a[k - 1] > v; --k) a[k] = a[k - 1];
    a[k] = v;
  }
}

void NeighborGrid::query(double qx, double qy, double qz, double radius,
                         std::vector<uint32_t>& out) const {
  if (!collect(qx, qy, qz, radius, out)) sort_ascending(out.data(), out.size());
}

void NeighborGrid::query(double qx, double qy, double qz, double radius,
                         std::vector<uint32_t>& out, std::vector<uint64_t>& bits) const {
  if (collect(qx, qy, qz, radius, out)) return;
  uint32_t lo = out[0], hi = out[0];
  for (uint32_t p : out) {
    lo = std::min(lo, p);
    hi = std::max(hi, p);
  }
  const size_t w0 = lo >> 6, w1 = hi >> 6;
  if (w1 - w0 + 1 > 4 * out.size()) {  // a sparse spread: the sort is cheaper
    std::sort(out.begin(), out.end());
    return;
  }
  if (bits.size() < w1 + 1) bits.resize(w1 + 1, 0);
  for (uint32_t p : out) bits[p >> 6] |= uint64_t(1) << (p & 63);
  out.clear();
  for (size_t w = w0; w <= w1; ++w) {
    uint64_t v = bits[w];
    bits[w] = 0;
    while (v) {
      out.push_back(uint32_t(w * 64 + size_t(__builtin_ctzll(v))));
      v &= v - 1;
    }
  }
}

double weighted_neighbor_count(const NeighborGrid& grid, size_t i, double R,
                               std::vector<uint32_t>& scratch) {
  grid.neighbors(i, R, scratch);
  const double xi = grid.x()[i], yi = grid.y()[i], zi = grid.z()[i];
  const double inv_r2 = 1.0 / (R * R);
  double sum = 0.0;
  for (uint32_t j : scratch) {
    if (j == i) continue;
    const double dx = grid.x()[j] - xi, dy = grid.y()[j] - yi, dz = grid.z()[j] - zi;
    sum += std::max(0.0, 1.0 - (dx * dx + dy * dy + dz * dz) * inv_r2);
  }
  return sum;
}

}  // namespace surfstream
