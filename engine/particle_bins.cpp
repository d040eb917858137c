// Binning particles by home brick, and the global particle order. See particle_bins.h.
#include "engine/particle_bins.h"

#include <algorithm>
#include <bit>
#include <cmath>
#if defined(__SSE4_1__)
#include <smmintrin.h>
#endif
#include <numeric>

#include "engine/error.h"
#include "engine/radix_sort.h"
#include "engine/record_spill.h"

namespace surfstream {
namespace {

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

// Tie-break of particles whose OrderKeys are equal: their carried attributes, by bit pattern
// (two particles equal here too are indistinguishable, so their order cannot matter).
bool attributes_less(const LatticeParticles& p, uint32_t a, uint32_t b) {
  const std::vector<float>* arr[4] = {&p.vx, &p.vy, &p.vz, &p.density};
  for (const std::vector<float>* v : arr) {
    if (v->empty()) continue;
    const uint32_t ua = std::bit_cast<uint32_t>((*v)[a]), ub = std::bit_cast<uint32_t>((*v)[b]);
    if (ua != ub) return ua < ub;
  }
  return false;
}

bool carries_attributes(const LatticeParticles& p) { return !p.vx.empty() || !p.density.empty(); }

void permute(LatticeParticles& p, const std::vector<uint32_t>& perm) {
  auto apply = [&](auto& v) {
    if (v.empty()) return;
    if (v.size() != perm.size())  // attribute arrays are empty or size() long
      throw Error(Stage::input, "particle arrays of different lengths");
    std::remove_reference_t<decltype(v)> out(v.size());
    for (size_t i = 0; i < perm.size(); ++i) out[i] = v[perm[i]];
    v.swap(out);
  };
  apply(p.x);
  apply(p.y);
  apply(p.z);
  apply(p.id);
  apply(p.vx);
  apply(p.vy);
  apply(p.vz);
  apply(p.density);
  if (!p.quantities.empty()) {
    const size_t c = p.quantity_channels;
    if (c == 0 || p.quantities.size() != perm.size() * c)
      throw Error(Stage::input, "particle quantities of the wrong length");
    std::vector<float> out(p.quantities.size());
    for (size_t i = 0; i < perm.size(); ++i)
      std::copy_n(p.quantities.begin() + perm[i] * c, c, out.begin() + i * c);
    p.quantities.swap(out);
  }
}

}  // namespace

void sort_global_order(const Lattice& lattice, LatticeParticles& p) {
  permute(p, global_order_permutation(lattice, p));
}

std::vector<uint32_t> global_order_permutation(const Lattice& lattice, const LatticeParticles& p) {
  // Sort compact (cell, index) pairs, falling back to the full key (computed again from the
  // particle, not stored: 32 B per particle less) only on equal cells: the same total order as
  // sorting the keys, with far fewer cache misses. A gather's sort is its largest transient
  // (36 B per gathered particle: the pairs twice and the permutation), up to 4 MB per brick.
  struct CellIndex {
    uint64_t cell;
    uint32_t i;
  };
  const size_t n = p.size();
  const bool attrs = carries_attributes(p);
  auto cell_of = [&](size_t i) {  // the cell of order_key(lattice, p, i)
    return pack_index3(
        {lattice.cell_of(p.x[i]), lattice.cell_of(p.y[i]), lattice.cell_of(p.z[i])});
  };
  // Pairs carrying their particle's cell, in full order: by cell, then the rest of the key,
  // then the attribute bits.
  auto less = [&](const CellIndex& a, const CellIndex& b) {
    if (a.cell != b.cell) return a.cell < b.cell;
    const OrderKey ka = order_key(lattice, p, a.i), kb = order_key(lattice, p, b.i);
    if (ka < kb) return true;
    if (kb < ka) return false;
    return attrs && attributes_less(p, a.i, b.i);  // equal keys: by attribute bits
  };
  // A set spanning a compact box of cells (a gather: a brick and its halo) is sorted by its
  // cells' rank in that box (the packed cell's (z, y, x) order) with a stable LSD radix sort,
  // then each run of one cell by the full comparison: the same order as sorting with `less`
  // (elements it cannot tell apart are indistinguishable). Otherwise, or when small, std::sort.
  std::vector<uint32_t> perm(n);
  std::vector<CellIndex> a(n);
  constexpr uint64_t m21 = (uint64_t(1) << 21) - 1;
  uint64_t lo[3] = {m21, m21, m21}, hi[3] = {0, 0, 0};
  for (size_t i = 0; i < n; ++i) {
    a[i] = {cell_of(i), uint32_t(i)};
    for (int k = 0; k < 3; ++k) {
      const uint64_t c = (a[i].cell >> (21 * k)) & m21;
      lo[k] = std::min(lo[k], c);
      hi[k] = std::max(hi[k], c);
    }
  }
  const uint64_t ext[3] = {hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1};
  const double box = n ? double(ext[0]) * double(ext[1]) * double(ext[2]) : 0.0;
  if (n < 256 || box > double(uint64_t(1) << 33)) {
    std::sort(a.begin(), a.end(), less);
    for (size_t i = 0; i < n; ++i) perm[i] = a[i].i;
    return perm;
  }
  // Cell ranks (in place of the cells), then their radix sort.
  for (size_t i = 0; i < n; ++i) {
    const uint64_t c = a[i].cell;
    a[i].cell = (((c >> 42) & m21) - lo[2]) * ext[1] * ext[0] +
                (((c >> 21) & m21) - lo[1]) * ext[0] + ((c & m21) - lo[0]);
  }
  std::vector<CellIndex> b(n);
  const int bits = std::max(1, int(std::bit_width(uint64_t(box) - 1)));
  radix_sort_bits(a.data(), b.data(), n, 0, bits, [](const CellIndex& c) { return c.cell; });
  // Runs of one cell (rare: cells are far smaller than the particle spacing) by `less`.
  for (size_t i = 0; i < n;) {
    size_t j = i + 1;
    while (j < n && a[j].cell == a[i].cell) ++j;
    if (j - i > 1) {
      for (size_t k = i; k < j; ++k) a[k].cell = cell_of(a[k].i);
      std::sort(a.begin() + ptrdiff_t(i), a.begin() + ptrdiff_t(j), less);
    }
    i = j;
  }
  for (size_t i = 0; i < n; ++i) perm[i] = a[i].i;
  return perm;
}

InCoreBins::InCoreBins(const BrickPlan& plan, LatticeParticles particles)
    : plan_(plan), p_(std::move(particles)) {
  p_.quantities.clear();  // quantities are the source's own (BrickSource), attached by a pass
  p_.quantity_channels = 0;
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
  const bool attrs = carries_attributes(p_);
  std::sort(perm.begin(), perm.end(), [&](uint32_t a, uint32_t b) {
    if (keys[a].brick != keys[b].brick) return keys[a].brick < keys[b].brick;
    if (keys[a].order < keys[b].order) return true;
    if (keys[b].order < keys[a].order || !attrs) return false;
    return attributes_less(p_, a, b);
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
  return p_.x.capacity() * 12 + p_.id.capacity() * 8 + p_.vx.capacity() * 12 +
         p_.density.capacity() * 4 + bin_key_.capacity() * 16 +
         bricks_.capacity() * sizeof(Index3);
}

ParticleSpan InCoreBins::bin(size_t bi, BinHold& hold) const {
  const size_t b0 = bin_begin_[bi];
  ParticleSpan s = span_of(p_);
  s.x += b0;
  s.y += b0;
  s.z += b0;
  if (s.id) s.id += b0;
  if (s.vx) {
    s.vx += b0;
    s.vy += b0;
    s.vz += b0;
  }
  if (s.density) s.density += b0;
  s.size = bin_begin_[bi + 1] - b0;
  attach_quantities(bi, s, hold);
  return s;
}

BrickSource::~BrickSource() = default;

size_t BrickSource::bin_index(uint64_t key) const {
  const std::vector<uint64_t>& keys = bin_keys();
  auto it = std::lower_bound(keys.begin(), keys.end(), key);
  return it == keys.end() || *it != key ? SIZE_MAX : size_t(it - keys.begin());
}

void BrickSource::gather(const BrickPlan& plan, const Index3& brick, LatticeParticles& out) const {
  BinHold hold;
  gather_brick(plan, brick, [&](uint64_t key) {
    const size_t i = bin_index(key);
    return i == SIZE_MAX ? ParticleSpan{} : bin(i, hold);
  }, out);
}

void BrickSource::attach_quantities(size_t i, ParticleSpan& s, BinHold& hold) const {
  if (!quantities_ || s.size == 0) return;
  auto q = quantities_->get(i);
  if (q->size() != s.size * quantities_->channels())
    throw Error(Stage::field, "per-particle quantities of a bin do not match its particles");
  s.quantities = q->data();
  s.quantity_channels = quantities_->channels();
  hold.push_back(std::move(q));
}

void BrickSource::begin_quantities(uint32_t channels) {
  pending_ = std::make_unique<ParticleQuantityStore>(
      bin_keys().size(), channels, storage_.resident_budget,
      storage_.make_spill ? storage_.make_spill() : nullptr, storage_.cache_budget);
}

void BrickSource::put_quantities(size_t i, std::span<const float> values) { pending_->put(i, values); }

void BrickSource::commit_quantities(std::string signature) {
  quantities_ = std::move(pending_);
  signature_ = std::move(signature);
}

uint64_t BrickSource::quantity_resident_bytes() const {
  return quantities_ ? quantities_->resident_bytes() : 0;
}
uint64_t BrickSource::quantity_spilled_bytes() const {
  return quantities_ ? quantities_->spilled_bytes() : 0;
}
void BrickSource::release_quantities() {
  quantities_.reset();
  pending_.reset();
  signature_.clear();
}

Index3 home_brick(const BrickPlan& plan, float x, float y, float z) {
  const Lattice& l = plan.lattice;
  return plan.brick_of_cell({l.cell_of(x), l.cell_of(y), l.cell_of(z)});
}

namespace {
// One axis of home_brick_keys: out[i] = floor((floor(src[i] / dx) - origin) / B), four at a
// time with SSE4.1 (the x86-64-v2 baseline). Every step is exact or correctly rounded (packed
// divide and round, int32 conversions), so the lanes equal the scalar tail bit for bit.
int32_t brick_of(float v, double dx, int32_t origin, int32_t B, double inv_b) {
  const int32_t c = int32_t(std::floor(double(v) / dx)) - origin;
  int32_t q = int32_t(std::floor(double(c) * inv_b));
  q -= int32_t(q * B > c);
  q += int32_t((q + 1) * B <= c);
  return q;
}

void brick_axis(const float* src, int32_t* out, size_t m, double dx, int32_t origin, int32_t B,
                double inv_b) {
  size_t i = 0;
#if defined(__SSE4_1__)
  const __m128d vdx = _mm_set1_pd(dx), vinv = _mm_set1_pd(inv_b);
  const __m128i vorg = _mm_set1_epi32(origin), vb = _mm_set1_epi32(B);
  const __m128i one = _mm_set1_epi32(1);
  for (; i + 4 <= m; i += 4) {
    const __m128 f = _mm_loadu_ps(src + i);
    const __m128d lo = _mm_floor_pd(_mm_div_pd(_mm_cvtps_pd(f), vdx));
    const __m128d hi = _mm_floor_pd(_mm_div_pd(_mm_cvtps_pd(_mm_movehl_ps(f, f)), vdx));
    const __m128i c = _mm_sub_epi32(
        _mm_unpacklo_epi64(_mm_cvttpd_epi32(lo), _mm_cvttpd_epi32(hi)), vorg);
    const __m128d qlo = _mm_floor_pd(_mm_mul_pd(_mm_cvtepi32_pd(c), vinv));
    const __m128d qhi =
        _mm_floor_pd(_mm_mul_pd(_mm_cvtepi32_pd(_mm_unpackhi_epi64(c, c)), vinv));
    __m128i q = _mm_unpacklo_epi64(_mm_cvttpd_epi32(qlo), _mm_cvttpd_epi32(qhi));
    // q -= (q·B > c); q += ((q+1)·B <= c)  (comparison masks are -1 where true)
    q = _mm_add_epi32(q, _mm_cmpgt_epi32(_mm_mullo_epi32(q, vb), c));
    const __m128i q1b = _mm_mullo_epi32(_mm_add_epi32(q, one), vb);
    q = _mm_sub_epi32(q, _mm_andnot_si128(_mm_cmpgt_epi32(q1b, c), _mm_set1_epi32(-1)));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out + i), q);
  }
#endif
  for (; i < m; ++i) out[i] = brick_of(src[i], dx, origin, B, inv_b);
}
}  // namespace

void home_brick_keys(const BrickPlan& plan, const float* x, const float* y, const float* z,
                     size_t n, uint64_t* keys) {
  // In pieces of kPiece particles, axis by axis, so each loop vectorises (packed divide, round,
  // convert to int32): the cell is Lattice::cell_of bit for bit; floor(c / B) is a multiply by
  // the reciprocal, off by at most one for |c| < 2^30, corrected by integer comparisons.
  constexpr size_t kPiece = 256;
  const double dx = plan.lattice.dx;
  const int32_t B = int32_t(plan.brick_cells);
  const double inv_b = 1.0 / double(B);
  alignas(16) int32_t bx[kPiece], by[kPiece], bz[kPiece];
  for (size_t i0 = 0; i0 < n; i0 += kPiece) {
    const size_t m = std::min(kPiece, n - i0);
    brick_axis(x + i0, bx, m, dx, int32_t(plan.brick_origin[0]), B, inv_b);
    brick_axis(y + i0, by, m, dx, int32_t(plan.brick_origin[1]), B, inv_b);
    brick_axis(z + i0, bz, m, dx, int32_t(plan.brick_origin[2]), B, inv_b);
    for (size_t i = 0; i < m; ++i)
      keys[i0 + i] = (uint64_t(int64_t(bz[i]) + kPackBias) << 42) |
                     (uint64_t(int64_t(by[i]) + kPackBias) << 21) |
                     uint64_t(int64_t(bx[i]) + kPackBias);
  }
}

void sort_gathered(const Lattice& lattice, LatticeParticles& p) { sort_global_order(lattice, p); }

ParticleSpan span_of(const LatticeParticles& p) {
  ParticleSpan s;
  s.x = p.x.data();
  s.y = p.y.data();
  s.z = p.z.data();
  s.id = p.id.empty() ? nullptr : p.id.data();
  if (p.has_velocity()) {
    s.vx = p.vx.data();
    s.vy = p.vy.data();
    s.vz = p.vz.data();
  }
  s.density = p.has_density() ? p.density.data() : nullptr;
  s.size = p.size();
  return s;
}

}  // namespace surfstream
