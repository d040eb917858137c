// Spray hysteresis by particle id. See spray_hysteresis.h.
#include "engine/spray_hysteresis.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cstring>

#include "engine/error.h"

namespace surfstream {

HysteresisStats apply_spray_hysteresis(const BrickSource& src, SprayClassification& c, uint32_t k,
                                       SprayHistory& h, const SprayClassification* rejoin,
                                       const std::vector<bool>* record) {
  if (k < 1 || k > 100) throw Error(Stage::settings, "--spray-hysteresis must be 1..100");
  const size_t nb = src.bin_keys().size();
  struct Out {
    std::vector<uint32_t> spray;
    std::vector<std::pair<int64_t, uint8_t>> next;
    HysteresisStats st;
  };
  std::vector<Out> out(nb);
  tbb::parallel_for(size_t(0), nb, [&](size_t i) {
    BinHold hold;
    const ParticleSpan s = src.bin(i, hold);
    if (s.size && !s.id) throw Error(Stage::settings, "--spray-hysteresis needs particle ids");
    Out& o = out[i];
    const std::vector<uint32_t>& raw = c.spray[i];
    const std::vector<uint32_t>& loose = rejoin ? rejoin->spray[i] : raw;  // not attached
    const bool recorded = !record || (*record)[i];  // a halo bin's classes serve the gathers only
    size_t next_raw = 0, next_loose = 0;
    for (size_t p = 0; p < s.size; ++p) {
      const bool out_raw = next_raw < raw.size() && raw[next_raw] == p;
      if (out_raw) ++next_raw;
      while (next_loose < loose.size() && loose[next_loose] < p) ++next_loose;
      const bool attached = !(next_loose < loose.size() && loose[next_loose] == p);
      uint8_t old = 0;  // settled fluid
      if (h.valid) {
        auto it = h.state.find(s.id[p]);
        if (it != h.state.end()) old = it->second;
      } else {
        old = out_raw ? 1 : 0;  // no history: the raw class
      }
      const bool cls = old & 1;
      // The evidence for this frame: fluid leaves only out of a cluster < N at L, spray comes
      // back only attached at L_in (between the two it keeps its class).
      const bool r = cls ? !attached : out_raw;
      if (cls && !out_raw && !attached) ++o.st.loose;
      uint8_t now;
      if (r == cls) {
        now = uint8_t(cls);
      } else {
        const uint32_t frames = uint32_t(old >> 1) + 1;
        if (frames >= k) {
          now = uint8_t(r);
          ++o.st.switched;
        } else {
          now = uint8_t(cls | (frames << 1));
          ++(r ? o.st.held_fluid : o.st.held_spray);
        }
      }
      if (now & 1) o.spray.push_back(uint32_t(p));
      if (now != 0 && recorded) o.next.push_back({s.id[p], now});
    }
  });
  HysteresisStats st;
  SprayHistory next;
  next.valid = true;
  c.spray_particles = 0;
  for (size_t i = 0; i < nb; ++i) {
    c.spray[i] = std::move(out[i].spray);
    c.spray_particles += c.spray[i].size();
    for (const auto& [id, v] : out[i].next) {
      uint8_t& e = next.state[id];
      e = std::max(e, v);  // a duplicated id: the same result whatever the order
    }
    st.held_fluid += out[i].st.held_fluid;
    st.held_spray += out[i].st.held_spray;
    st.switched += out[i].st.switched;
    st.loose += out[i].st.loose;
  }
  h = std::move(next);
  return st;
}

uint64_t spray_history_bytes(const SprayHistory& h) {
  // A node holds the pair and the next pointer (and the cached hash on some libraries).
  constexpr uint64_t node = sizeof(void*) + sizeof(std::pair<const int64_t, uint8_t>) + 8;
  return h.state.size() * node + h.state.bucket_count() * sizeof(void*);
}

std::vector<uint8_t> encode_spray_history(const SprayHistory& h) {
  std::vector<std::pair<int64_t, uint8_t>> v(h.state.begin(), h.state.end());
  std::sort(v.begin(), v.end());
  std::vector<uint8_t> out(8 + 9 * v.size());
  const uint64_t n = v.size();
  std::memcpy(out.data(), &n, 8);
  for (size_t i = 0; i < v.size(); ++i) {
    std::memcpy(&out[8 + 9 * i], &v[i].first, 8);
    out[8 + 9 * i + 8] = v[i].second;
  }
  return out;
}

SprayHistory decode_spray_history(std::span<const uint8_t> b) {
  uint64_t n = 0;
  if (b.size() < 8 || (std::memcpy(&n, b.data(), 8), b.size() != 8 + 9 * n))
    throw Error(Stage::resume, "spray history: damaged state section");
  SprayHistory h;
  h.valid = true;
  h.state.reserve(n);
  for (uint64_t i = 0; i < n; ++i) {
    int64_t id;
    std::memcpy(&id, &b[8 + 9 * i], 8);
    h.state[id] = b[8 + 9 * i + 8];
  }
  return h;
}

}  // namespace surfstream
