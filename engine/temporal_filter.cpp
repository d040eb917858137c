// The per-particle alpha-beta position filter. See temporal_filter.h.
#include "engine/temporal_filter.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace surfstream {

TemporalFilter::Result TemporalFilter::filter(int64_t id, double x[3], const float* vin,
                                              TemporalRecord& out) const {
  Result r;
  out.id = id;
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

void TemporalFilter::finish_frame(TemporalFrameStats& stats) {
  std::stable_sort(next_.begin(), next_.end(),
                   [](const TemporalRecord& a, const TemporalRecord& b) { return a.id < b.id; });
  auto last = std::unique(next_.begin(), next_.end(), [](const TemporalRecord& a,
                                                         const TemporalRecord& b) {
    return a.id == b.id;
  });
  stats.duplicates += uint64_t(next_.end() - last);
  next_.erase(last, next_.end());
  prev_.swap(next_);
  next_.clear();
  next_.shrink_to_fit();
  prev_.shrink_to_fit();
}

void TemporalFilter::reset() {
  prev_.clear();
  prev_.shrink_to_fit();
  next_.clear();
}

std::vector<uint8_t> TemporalFilter::save() const {
  const size_t n = prev_.size();
  std::vector<uint8_t> out(8 + n * state_file_bytes_per_particle);
  uint8_t* p = out.data();
  const uint64_t count = n;
  std::memcpy(p, &count, 8);
  p += 8;
  for (const TemporalRecord& r : prev_) std::memcpy(p, &r.id, 8), p += 8;
  for (int a = 0; a < 3; ++a)
    for (const TemporalRecord& r : prev_) std::memcpy(p, &r.x[a], 8), p += 8;
  for (int a = 0; a < 3; ++a)
    for (const TemporalRecord& r : prev_) std::memcpy(p, &r.v[a], 4), p += 4;
  for (int a = 0; a < 3; ++a)
    for (const TemporalRecord& r : prev_) std::memcpy(p, &r.acc[a], 4), p += 4;
  for (const TemporalRecord& r : prev_) std::memcpy(p, &r.age, 4), p += 4;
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
    for (TemporalRecord& r : v) std::memcpy(&r.v[a], p, 4), p += 4;
  for (int a = 0; a < 3; ++a)
    for (TemporalRecord& r : v) std::memcpy(&r.acc[a], p, 4), p += 4;
  for (TemporalRecord& r : v) std::memcpy(&r.age, p, 4), p += 4;
  for (size_t i = 1; i < v.size(); ++i)
    if (!(v[i - 1].id < v[i].id)) throw std::runtime_error("temporal section is not sorted");
  prev_ = std::move(v);
  next_.clear();
}

}  // namespace surfstream
