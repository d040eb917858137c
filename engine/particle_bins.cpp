// Binning particles by home brick, and the global particle order. See particle_bins.h.
#include "engine/particle_bins.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "engine/error.h"

namespace surfstream {
namespace {

constexpr int64_t kPackBias = int64_t(1) << 20;

struct OrderKey {
  uint64_t cell;
  float z, y, x;
  int64_t id;
  bool operator<(const OrderKey& o) const {
    if (cell != o.cell) return cell < o.cell;
    if (z != o.z) return z < o.z;
    if (y != o.y) return y < o.y;
    if (x != o.x) return x < o.x;
    return id < o.id;
  }
};

OrderKey order_key(const Lattice& lat, const LatticeParticles& p, size_t i) {
  Index3 c{lat.cell_of(p.x[i]), lat.cell_of(p.y[i]), lat.cell_of(p.z[i])};
  return {pack_index3(c), p.z[i], p.y[i], p.x[i], p.id.empty() ? 0 : p.id[i]};
}

void permute(LatticeParticles& p, const std::vector<uint32_t>& perm) {
  auto apply = [&](auto& v) {
    if (v.empty()) return;
    std::remove_reference_t<decltype(v)> out(v.size());
    for (size_t i = 0; i < perm.size(); ++i) out[i] = v[perm[i]];
    v.swap(out);
  };
  apply(p.x);
  apply(p.y);
  apply(p.z);
  apply(p.id);
}

}  // namespace

uint64_t pack_index3(const Index3& b) {
  return (uint64_t(b[2] + kPackBias) << 42) | (uint64_t(b[1] + kPackBias) << 21) |
         uint64_t(b[0] + kPackBias);
}

Index3 unpack_index3(uint64_t key) {
  const uint64_t m = (uint64_t(1) << 21) - 1;
  return {int64_t(key & m) - kPackBias, int64_t((key >> 21) & m) - kPackBias,
          int64_t((key >> 42) & m) - kPackBias};
}

void sort_global_order(const Lattice& lattice, LatticeParticles& p) {
  std::vector<OrderKey> keys(p.size());
  for (size_t i = 0; i < p.size(); ++i) keys[i] = order_key(lattice, p, i);
  std::vector<uint32_t> perm(p.size());
  std::iota(perm.begin(), perm.end(), 0u);
  std::sort(perm.begin(), perm.end(), [&](uint32_t a, uint32_t b) { return keys[a] < keys[b]; });
  permute(p, perm);
}

InCoreBins::InCoreBins(const BrickPlan& plan, LatticeParticles particles)
    : plan_(plan), p_(std::move(particles)) {
  if (p_.size() >= (size_t(1) << 32))
    throw Error(Stage::input, "more than 2^32 particles in one in-core frame");
  const Lattice& lat = plan_.lattice;
  // Sort by (home brick, global order) so each bin is already in the global order.
  struct Key {
    uint64_t brick;
    OrderKey order;
  };
  std::vector<Key> keys(p_.size());
  for (size_t i = 0; i < p_.size(); ++i) {
    OrderKey o = order_key(lat, p_, i);
    Index3 b = plan_.brick_of_cell(unpack_index3(o.cell));
    keys[i] = {pack_index3(b), o};
  }
  std::vector<uint32_t> perm(p_.size());
  std::iota(perm.begin(), perm.end(), 0u);
  std::sort(perm.begin(), perm.end(), [&](uint32_t a, uint32_t b) {
    if (keys[a].brick != keys[b].brick) return keys[a].brick < keys[b].brick;
    return keys[a].order < keys[b].order;
  });
  permute(p_, perm);
  for (size_t i = 0; i < perm.size(); ++i) {
    uint64_t k = keys[perm[i]].brick;
    if (bin_key_.empty() || bin_key_.back() != k) {
      bin_key_.push_back(k);
      bin_begin_.push_back(i);
    }
  }
  bin_begin_.push_back(p_.size());

  // Candidate bricks: every brick within reach of a non-empty bin.
  const int64_t reach = plan_.brick_reach();
  std::vector<uint64_t> cand;
  for (uint64_t k : bin_key_) {
    Index3 b = unpack_index3(k);
    for (int64_t dz = -reach; dz <= reach; ++dz)
      for (int64_t dy = -reach; dy <= reach; ++dy)
        for (int64_t dx = -reach; dx <= reach; ++dx)
          cand.push_back(pack_index3({b[0] + dx, b[1] + dy, b[2] + dz}));
  }
  std::sort(cand.begin(), cand.end());
  cand.erase(std::unique(cand.begin(), cand.end()), cand.end());
  bricks_.reserve(cand.size());
  for (uint64_t k : cand) bricks_.push_back(unpack_index3(k));
}

size_t InCoreBins::bytes() const {
  return p_.x.capacity() * 12 + p_.id.capacity() * 8 + bin_key_.capacity() * 16 +
         bricks_.capacity() * sizeof(Index3);
}

void InCoreBins::gather(size_t index, LatticeParticles& out) const {
  gather_brick(plan_, bricks_[index], [&](uint64_t k) {
    ParticleSpan s;
    auto it = std::lower_bound(bin_key_.begin(), bin_key_.end(), k);
    if (it == bin_key_.end() || *it != k) return s;
    const size_t bi = size_t(it - bin_key_.begin()), b0 = bin_begin_[bi];
    s.x = p_.x.data() + b0;
    s.y = p_.y.data() + b0;
    s.z = p_.z.data() + b0;
    s.id = p_.id.empty() ? nullptr : p_.id.data() + b0;
    s.size = bin_begin_[bi + 1] - b0;
    return s;
  }, out);
}

Index3 home_brick(const BrickPlan& plan, float x, float y, float z) {
  const Lattice& l = plan.lattice;
  return plan.brick_of_cell({l.cell_of(x), l.cell_of(y), l.cell_of(z)});
}

void home_brick_keys(const BrickPlan& plan, const float* x, const float* y, const float* z,
                     size_t n, uint64_t* keys) {
  const double dx = plan.lattice.dx;
  const int64_t B = plan.brick_cells;
  const double inv_b = 1.0 / double(B);
  const float* v[3] = {x, y, z};
  for (size_t i = 0; i < n; ++i) {
    uint64_t key = 0;
    for (int a = 0; a < 3; ++a) {
      // Same cell as Lattice::cell_of, then floor(c / B) exactly: the rounded quotient is off
      // by at most one for |c| < 2^40, and the integer comparisons correct it.
      const int64_t c = int64_t(std::floor(double(v[a][i]) / dx)) - plan.brick_origin[a];
      int64_t q = int64_t(std::floor(double(c) * inv_b));
      q -= int64_t(q * B > c);
      q += int64_t((q + 1) * B <= c);
      key |= uint64_t(q + kPackBias) << (21 * a);
    }
    keys[i] = key;
  }
}

void sort_gathered(const Lattice& lattice, LatticeParticles& p) { sort_global_order(lattice, p); }

}  // namespace surfstream
