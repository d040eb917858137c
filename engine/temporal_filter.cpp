// The position filter by id: neighbours' affine motion, or the alpha-beta filter. See
// temporal_filter.h.
#include "engine/temporal_filter.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <tbb/parallel_for.h>

#include "engine/neighbor_grid.h"

namespace surfstream {

TemporalFilter::Result TemporalFilter::filter(int64_t id, double x[3], const float* vin,
                                              TemporalRecord& out) const {
  Result r;
  out.id = id;
  for (int a = 0; a < 3; ++a) out.xr[a] = x[a];
  auto it = std::lower_bound(prev_.begin(), prev_.end(), id,
                             [](const TemporalRecord& a, int64_t b) { return a.id < b; });
  const bool use_input = s_.input_dt > 0 && vin != nullptr;
  if (it == prev_.end() || it->id != id) {  // new this frame: start at x
    for (int a = 0; a < 3; ++a) {
      out.x[a] = x[a];
      out.v[a] = use_input ? float(vin[a] * s_.input_dt) : 0.f;
    }
    return r;
  }
  r.carried = true;
  out.age = it->age == UINT32_MAX ? it->age : it->age + 1;
  // Second sighting: the trend from the raw difference; third (with gamma): the acceleration.
  if (!use_input && (it->age == 0 || (it->age == 1 && s_.gamma > 0))) {
    for (int a = 0; a < 3; ++a) {
      out.v[a] = float(x[a] - it->x[a]);
      out.acc[a] = it->age == 1 ? out.v[a] - it->v[a] : 0.f;
      out.x[a] = x[a];
    }
    return r;
  }
  double f[3], res[3];
  for (int a = 0; a < 3; ++a) {
    // Prediction: the carried trend (+ acceleration), or the input velocity (trapezoid of the
    // two frames').
    const double v = use_input ? 0.5 * (double(it->v[a]) + vin[a] * s_.input_dt) : it->v[a];
    const double acc = use_input ? 0.0 : it->acc[a];
    const double p = it->x[a] + v + 0.5 * acc;
    res[a] = x[a] - p;
    f[a] = p + s_.alpha * res[a];
    out.v[a] = use_input ? float(vin[a] * s_.input_dt) : float(v + acc + s_.beta * res[a]);
    out.acc[a] = use_input ? 0.f : float(acc + 2 * s_.gamma * res[a]);
  }
  const double d[3] = {f[0] - x[0], f[1] - x[1], f[2] - x[2]};
  const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  double k = 1;
  if (len > s_.bound) {
    k = s_.bound / len;
    r.clamped = true;
  }
  for (int a = 0; a < 3; ++a) {
    out.x[a] = x[a] + d[a] * k;
    x[a] = out.x[a];
  }
  r.correction = len * k;
  return r;
}

void TemporalFilter::append(std::span<const TemporalRecord> records) {
  next_.insert(next_.end(), records.begin(), records.end());
}

void TemporalFilter::sort_next(TemporalFrameStats& stats) {
  if (next_sorted_) return;
  std::stable_sort(next_.begin(), next_.end(),
                   [](const TemporalRecord& a, const TemporalRecord& b) { return a.id < b.id; });
  auto last = std::unique(next_.begin(), next_.end(), [](const TemporalRecord& a,
                                                         const TemporalRecord& b) {
    return a.id == b.id;
  });
  stats.duplicates += uint64_t(next_.end() - last);
  next_.erase(last, next_.end());
  next_sorted_ = true;
}

void TemporalFilter::finish_frame(TemporalFrameStats& stats) {
  sort_next(stats);
  prev_.swap(next_);
  next_.clear();
  next_.shrink_to_fit();
  prev_.shrink_to_fit();
  next_sorted_ = false;
  scratch_bytes_ = 0;
}

namespace {

// Solves the symmetric positive definite 4×4 system M c = b for three right-hand sides
// (Cholesky, in place); false when M is not positive definite.
bool solve4(double M[4][4], double b[4][3]) {
  double L[4][4] = {};
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j <= i; ++j) {
      double s = M[i][j];
      for (int k = 0; k < j; ++k) s -= L[i][k] * L[j][k];
      if (i == j) {
        if (!(s > 0)) return false;
        L[i][i] = std::sqrt(s);
      } else {
        L[i][j] = s / L[j][j];
      }
    }
  }
  for (int c = 0; c < 3; ++c) {
    double y[4];
    for (int i = 0; i < 4; ++i) {
      double s = b[i][c];
      for (int k = 0; k < i; ++k) s -= L[i][k] * y[k];
      y[i] = s / L[i][i];
    }
    for (int i = 3; i >= 0; --i) {
      double s = y[i];
      for (int k = i + 1; k < 4; ++k) s -= L[k][i] * b[k][c];
      b[i][c] = s / L[i][i];
    }
  }
  return true;
}

}  // namespace

void TemporalFilter::solve(TemporalFrameStats& stats) {
  sort_next(stats);
  const size_t n = next_.size();
  constexpr uint32_t kNone = UINT32_MAX;
  // Each record's previous index (both sorted by id: one merge).
  std::vector<uint32_t> prev_of(n, kNone);
  for (size_t i = 0, k = 0; i < n; ++i) {
    while (k < prev_.size() && prev_[k].id < next_[i].id) ++k;
    if (k < prev_.size() && prev_[k].id == next_[i].id) prev_of[i] = uint32_t(k);
  }
  // The carried particles, ascending by id: their previous measured positions (the fit's
  // abscissae, floats relative to the first one for the grid) and their displacements.
  std::vector<uint32_t> carried;
  carried.reserve(n);
  for (size_t i = 0; i < n; ++i)
    if (prev_of[i] != kNone) carried.push_back(uint32_t(i));
  const size_t m = carried.size();
  const bool use_input = s_.input_dt > 0;
  std::vector<float> gx(m), gy(m), gz(m);
  std::vector<double> disp(3 * m), pos(3 * m);  // displacement, previous measured position
  double origin[3] = {0, 0, 0};
  if (m) std::memcpy(origin, prev_[prev_of[carried[0]]].xr, sizeof origin);
  for (size_t c = 0; c < m; ++c) {
    const TemporalRecord& cur = next_[carried[c]];
    const TemporalRecord& old = prev_[prev_of[carried[c]]];
    gx[c] = float(old.xr[0] - origin[0]);
    gy[c] = float(old.xr[1] - origin[1]);
    gz[c] = float(old.xr[2] - origin[2]);
    for (int a = 0; a < 3; ++a) pos[3 * c + a] = old.xr[a];
    for (int a = 0; a < 3; ++a)
      disp[3 * c + a] = use_input ? 0.5 * (double(old.v[a]) + double(cur.v[a]))
                                  : cur.xr[a] - old.xr[a];
  }
  const double R = s_.radius, R2 = R * R;
  NeighborGrid grid;
  if (m) grid.build(gx.data(), gy.data(), gz.data(), m, R, 2);
  scratch_bytes_ = prev_of.capacity() * 4 + carried.capacity() * 4 + 3 * m * 4 +
                   (disp.capacity() + pos.capacity()) * 8 + grid.bytes() + 8 * n;
  std::atomic<uint64_t> n_clamped{0};
  std::vector<double> correction(n, 0.0);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, m, 256), [&](const tbb::blocked_range<size_t>& rg) {
    std::vector<uint32_t> nb;
    uint64_t clamped = 0;
    for (size_t c = rg.begin(); c != rg.end(); ++c) {
      TemporalRecord& rec = next_[carried[c]];
      const TemporalRecord& old = prev_[prev_of[carried[c]]];
      rec.age = old.age == UINT32_MAX ? old.age : old.age + 1;
      // Weighted least squares of the displacement field, affine about the particle's previous
      // measured position y_c: d(y) = a + B (y − y_c), weights 1 − |y − y_c|²/R² (flat: more effective
      // neighbours than a peaked kernel at the same cost), a small
      // ridge on B so a sheet or a lone particle falls back to the weighted mean.
      // Every neighbour within R, in the grid's fixed cell order (the same for any thread count).
      const size_t nk = grid.gather(gx[c], gy[c], gz[c], R, nb);
      double M[4][4] = {}, b[4][3] = {};
      for (size_t t = 0; t < nk; ++t) {
        const uint32_t k = nb[t];
        const double* yk = &pos[3 * k];
        const double dy[3] = {yk[0] - old.xr[0], yk[1] - old.xr[1], yk[2] - old.xr[2]};
        const double q = 1 - (dy[0] * dy[0] + dy[1] * dy[1] + dy[2] * dy[2]) / R2;
        if (!(q > 0)) continue;
        const double w = q;
        const double f[4] = {1, dy[0], dy[1], dy[2]};
        for (int i = 0; i < 4; ++i) {
          for (int j = 0; j <= i; ++j) M[i][j] += w * f[i] * f[j];
          for (int a = 0; a < 3; ++a) b[i][a] += w * f[i] * disp[3 * k + a];
        }
      }
      for (int i = 0; i < 4; ++i)
        for (int j = i + 1; j < 4; ++j) M[i][j] = M[j][i];
      const double ridge = 1e-3 * M[0][0] * R2;
      for (int i = 1; i < 4; ++i) M[i][i] += ridge;
      double p[3];
      const double e[3] = {old.x[0] - old.xr[0], old.x[1] - old.xr[1], old.x[2] - old.xr[2]};
      if (solve4(M, b)) {
        for (int a = 0; a < 3; ++a)
          p[a] = old.x[a] + b[0][a] + b[1][a] * e[0] + b[2][a] * e[1] + b[3][a] * e[2];
      } else {  // degenerate (cannot happen with the particle itself at weight 1): own motion
        for (int a = 0; a < 3; ++a) p[a] = old.x[a] + disp[3 * c + a];
      }
      double d[3], len2 = 0;
      for (int a = 0; a < 3; ++a) {
        const double f = p[a] + s_.alpha * (rec.xr[a] - p[a]);
        d[a] = f - rec.xr[a];
        len2 += d[a] * d[a];
      }
      const double len = std::sqrt(len2);
      double k = 1;
      if (len > s_.bound) {
        k = len > 0 ? s_.bound / len : 0;
        ++clamped;
      }
      for (int a = 0; a < 3; ++a) rec.x[a] = rec.xr[a] + d[a] * k;
      correction[carried[c]] = len * k;
    }
    n_clamped += clamped;
  });
  for (size_t i = 0; i < n; ++i) {
    TemporalRecord& rec = next_[i];
    if (prev_of[i] == kNone) {  // new this frame: starts at its measured position
      std::memcpy(rec.x, rec.xr, sizeof rec.x);
      rec.age = 0;
      ++stats.fresh;
    } else {
      ++stats.carried;
      stats.sum_correction += correction[i];
    }
  }
  stats.clamped += n_clamped.load();
}

void TemporalFilter::filtered_position(int64_t id, double x[3]) const {
  auto it = std::lower_bound(next_.begin(), next_.end(), id,
                             [](const TemporalRecord& a, int64_t b) { return a.id < b; });
  if (it == next_.end() || it->id != id) return;
  for (int a = 0; a < 3; ++a) x[a] += it->x[a] - it->xr[a];
}

void TemporalFilter::reset() {
  prev_.clear();
  prev_.shrink_to_fit();
  next_.clear();
  next_sorted_ = false;
  scratch_bytes_ = 0;
}

std::vector<uint8_t> TemporalFilter::save_records(std::span<const TemporalRecord> records) {
  const size_t n = records.size();
  std::vector<uint8_t> out(8 + n * state_file_bytes_per_particle);
  uint8_t* p = out.data();
  const uint64_t count = n;
  std::memcpy(p, &count, 8);
  p += 8;
  for (const TemporalRecord& r : records) std::memcpy(p, &r.id, 8), p += 8;
  for (int a = 0; a < 3; ++a)
    for (const TemporalRecord& r : records) std::memcpy(p, &r.x[a], 8), p += 8;
  for (int a = 0; a < 3; ++a)
    for (const TemporalRecord& r : records) std::memcpy(p, &r.xr[a], 8), p += 8;
  for (int a = 0; a < 3; ++a)
    for (const TemporalRecord& r : records) std::memcpy(p, &r.v[a], 4), p += 4;
  for (int a = 0; a < 3; ++a)
    for (const TemporalRecord& r : records) std::memcpy(p, &r.acc[a], 4), p += 4;
  for (const TemporalRecord& r : records) std::memcpy(p, &r.age, 4), p += 4;
  return out;
}

void TemporalFilter::load(std::span<const uint8_t> in) {
  uint64_t n = 0;
  if (in.size() < 8) throw std::runtime_error("temporal section too short");
  std::memcpy(&n, in.data(), 8);
  if (in.size() != 8 + n * state_file_bytes_per_particle) throw std::runtime_error("temporal section has the wrong size");
  std::vector<TemporalRecord> v(n);
  const uint8_t* p = in.data() + 8;
  for (TemporalRecord& r : v) std::memcpy(&r.id, p, 8), p += 8;
  for (int a = 0; a < 3; ++a)
    for (TemporalRecord& r : v) std::memcpy(&r.x[a], p, 8), p += 8;
  for (int a = 0; a < 3; ++a)
    for (TemporalRecord& r : v) std::memcpy(&r.xr[a], p, 8), p += 8;
  for (int a = 0; a < 3; ++a)
    for (TemporalRecord& r : v) std::memcpy(&r.v[a], p, 4), p += 4;
  for (int a = 0; a < 3; ++a)
    for (TemporalRecord& r : v) std::memcpy(&r.acc[a], p, 4), p += 4;
  for (TemporalRecord& r : v) std::memcpy(&r.age, p, 4), p += 4;
  for (size_t i = 1; i < v.size(); ++i)
    if (!(v[i - 1].id < v[i].id)) throw std::runtime_error("temporal section is not sorted");
  prev_ = std::move(v);
  next_.clear();
  next_sorted_ = false;
}

}  // namespace surfstream
