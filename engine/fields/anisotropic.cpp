// Yu–Turk anisotropic colour field. See anisotropic.h.
//
// Kernel data: computed once per particle by the per-particle pass (AnisotropicKernels: its
// neighbours within r_i, visited in the global order, in double, rounded once to the float
// record the scatter uses). Per brick, each gathered particle, in the global order, adds
// a·P(|Q (x̄_j − x)|) (Q = G_j/2, a = h³ det G_j / ρ̂_j = 1/(ρ̂_j Π Σ̃_k)) to the nodes of its
// ellipsoid, in float; φ = iso_c − c.
//
// Normalisation: with W_iso(d) = (N/h_c³) P(|d|/h_c) (sph_kernel.h, h_c = 2h), the kernel that
// integrates to one with the same shape is W(d, G) = (N/8) det G · P(|G d|/2), so
// m_j/ρ_j W = (h_c³/(N ρ̂_j))(N/8) det G P(…) = (h³ det G/ρ̂_j) P(|G d|/2); G = I/h gives sph.
#include "engine/fields/anisotropic.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <mutex>

#include "engine/error.h"
#include "engine/eigen3.h"
#include "engine/fields/field_factory.h"
#include "engine/fields/scatter.h"
#include "engine/kernels/sph_kernel.h"
#include "engine/neighbor_grid.h"

namespace surfstream {
namespace {

// Per-neighbour terms of the first loop, reused by the second (the same doubles: computing
// them once changes no bit).
struct NeighborScratch {
  std::vector<double> w, rho, dx, dy, dz;  // w_ij, P(|x_ij|/2h), d_ij per neighbour
  std::vector<double> t0, t1, t2;          // passes 1 and 2's further terms
  void terms(size_t count) {               // room for count terms and a step of eight
    if (w.size() < count + 8) {
      w.resize(count + 8);
      rho.resize(count + 8);
    }
    if (t0.size() < count + 8) {
      t0.resize(count + 8);
      t1.resize(count + 8);
      t2.resize(count + 8);
    }
  }
};

// Per neighbour t: dist = |d_t|, w_t = 1 − (dist/r_i)³ and ρ_t = P(dist/h_c) (the cubic spline
// shape: 0 beyond h_c = 2h). The scalar expressions, lane by lane (SSE2 doubles; 8 lanes with
// AVX-512 where the CPU has it): the same correctly rounded operations, so the same bits;
// _mm_max_pd(b, a) is std::max(a, b) exactly (a < b ? b : a, NaN and signed zeros included).
// Intrinsics rather than a plain loop because std::sqrt's errno path keeps GCC from
// vectorising it.
struct TermsSse2 {
  static constexpr size_t kLanes = 2;
  static __m128d load(const double* p) { return _mm_loadu_pd(p); }
  static void store(double* p, __m128d v) { _mm_storeu_pd(p, v); }
  static __m128d set1(double a) { return _mm_set1_pd(a); }
  static __m128d add(__m128d a, __m128d b) { return _mm_add_pd(a, b); }
  static __m128d sub(__m128d a, __m128d b) { return _mm_sub_pd(a, b); }
  static __m128d mul(__m128d a, __m128d b) { return _mm_mul_pd(a, b); }
  static __m128d sqrt(__m128d a) { return _mm_sqrt_pd(a); }
  static __m128d max(__m128d a, __m128d b) { return _mm_max_pd(b, a); }
  static __m128d select_le(__m128d a, __m128d b, __m128d x, __m128d y) {
    const __m128d m = _mm_cmple_pd(a, b);
    return _mm_or_pd(_mm_and_pd(m, x), _mm_andnot_pd(m, y));
  }
};

// (Always inlined into a function of the lane type's instruction set: no vector crosses a call,
// so GCC's note on the AVX-512 calling convention does not apply.)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"
// density_shape(qc) lane by lane: qc ≤ 1/2 ? 6 qc² (qc − 1) + 1 : 2 max(1 − qc, 0)³.
// (By reference: no vector crosses a call boundary.)
template <class O, class V>
inline __attribute__((always_inline)) void density_shape_lanes(const V& qc, V& out) {
  const auto one = O::set1(1.0), zero = O::set1(0.0), half = O::set1(0.5), six = O::set1(6.0),
             two = O::set1(2.0);
  const auto u = O::max(O::sub(one, qc), zero);
  const auto inner = O::add(O::mul(O::mul(O::mul(six, qc), qc), O::sub(qc, one)), one);
  const auto outer = O::mul(O::mul(O::mul(two, u), u), u);
  out = O::select_le(qc, half, inner, outer);
}

template <class Ops>
inline __attribute__((always_inline)) void neighbor_terms_lanes(
    const double* __restrict dx, const double* __restrict dy, const double* __restrict dz,
    size_t count, double inv_ri, double inv_hc, double* __restrict w, double* __restrict rho,
    size_t& t) {
  using O = Ops;
  const auto vri = O::set1(inv_ri), vhc = O::set1(inv_hc), one = O::set1(1.0);
  for (; t + O::kLanes <= count; t += O::kLanes) {
    const auto x = O::load(dx + t), y = O::load(dy + t), z = O::load(dz + t);
    const auto dist = O::sqrt(O::add(O::add(O::mul(x, x), O::mul(y, y)), O::mul(z, z)));
    const auto q = O::mul(dist, vri), qc = O::mul(dist, vhc);
    auto r = qc;
    density_shape_lanes<O>(qc, r);
    O::store(rho + t, r);
    O::store(w + t, O::sub(one, O::mul(O::mul(q, q), q)));
  }
}
#pragma GCC diagnostic pop

#pragma GCC push_options
#pragma GCC target("avx512f,avx512vl,avx512bw,avx512dq")
struct TermsAvx512 {
  static constexpr size_t kLanes = 8;
  static __m512d load(const double* p) { return _mm512_loadu_pd(p); }
  static void store(double* p, __m512d v) { _mm512_storeu_pd(p, v); }
  static __m512d set1(double a) { return _mm512_set1_pd(a); }
  static __m512d add(__m512d a, __m512d b) { return _mm512_add_pd(a, b); }
  static __m512d sub(__m512d a, __m512d b) { return _mm512_sub_pd(a, b); }
  static __m512d mul(__m512d a, __m512d b) { return _mm512_mul_pd(a, b); }
  static __m512d sqrt(__m512d a) { return _mm512_sqrt_pd(a); }
  static __m512d max(__m512d a, __m512d b) { return _mm512_max_pd(b, a); }
  static __m512d select_le(__m512d a, __m512d b, __m512d x, __m512d y) {
    return _mm512_mask_blend_pd(_mm512_cmp_pd_mask(a, b, _CMP_LE_OQ), y, x);
  }
};
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
void neighbor_terms_avx512(const double* dx, const double* dy, const double* dz, size_t count,
                           double inv_ri, double inv_hc, double* w, double* rho, size_t& t) {
  neighbor_terms_lanes<TermsAvx512>(dx, dy, dz, count, inv_ri, inv_hc, w, rho, t);
}

// Passes 1 and 2's per-neighbour terms, eight neighbours a step, the scalar loops' operations
// lane by lane (so the same bits); their sums stay sequential in the list's order. Neighbour
// u of the list: offset d_u (= x_j − x_i), j = nb[u], x̄_j the first three floats of its record.
// Pass 1: w_u = 1 − q³ (q = |d_u| / r_i), t_a = w_u (x̄_j,a − x_j,a).
void compensation_terms_avx512(const double* dx, const double* dy, const double* dz,
                               const uint32_t* nb, size_t count, const LatticeParticles& p,
                               double ri, double* w, double* t0, double* t1, double* t2) {
  using O = TermsAvx512;
  const __m512d vri = O::set1(ri), one = O::set1(1.0);
  const float* rec = p.quantities.data();
  for (size_t u = 0; u < count; u += 8) {
    const __mmask8 live = count - u >= 8 ? __mmask8(0xff) : __mmask8((1u << (count - u)) - 1u);
    const __m512d x = _mm512_maskz_loadu_pd(live, dx + u), y = _mm512_maskz_loadu_pd(live, dy + u),
                  z = _mm512_maskz_loadu_pd(live, dz + u);
    const __m512d q = _mm512_div_pd(O::sqrt(O::add(O::add(O::mul(x, x), O::mul(y, y)),
                                                   O::mul(z, z))), vri);
    const __m512d wv = O::sub(one, O::mul(O::mul(q, q), q));
    const __m256i j = _mm256_maskz_loadu_epi32(live, nb + u);
    const __m256i j16 = _mm256_mullo_epi32(j, _mm256_set1_epi32(int(kKernelChannels)));
    const __m256 zf = _mm256_setzero_ps();
    auto term = [&](const float* pos, int a) {
      const __m512d pj = _mm512_cvtps_pd(_mm256_mmask_i32gather_ps(zf, live, j, pos, 4));
      const __m512d cj = _mm512_cvtps_pd(_mm256_mmask_i32gather_ps(zf, live, j16, rec + a, 4));
      return O::mul(wv, O::sub(cj, pj));
    };
    _mm512_mask_storeu_pd(w + u, live, wv);
    _mm512_mask_storeu_pd(t0 + u, live, term(p.x.data(), 0));
    _mm512_mask_storeu_pd(t1 + u, live, term(p.y.data(), 1));
    _mm512_mask_storeu_pd(t2 + u, live, term(p.z.data(), 2));
  }
}

// Pass 2: r0_u = P(|d_u| / h_c), r1_u = P(|x̄_j − x̄_i| / h_c).
void volume_terms_avx512(const double* dx, const double* dy, const double* dz,
                         const uint32_t* nb, size_t count, const LatticeParticles& p,
                         const double ci[3], double inv_hc, double* r0, double* r1) {
  using O = TermsAvx512;
  const __m512d vhc = O::set1(inv_hc);
  const float* rec = p.quantities.data();
  const __m512d c0 = O::set1(ci[0]), c1 = O::set1(ci[1]), c2 = O::set1(ci[2]);
  for (size_t u = 0; u < count; u += 8) {
    const __mmask8 live = count - u >= 8 ? __mmask8(0xff) : __mmask8((1u << (count - u)) - 1u);
    const __m512d x = _mm512_maskz_loadu_pd(live, dx + u), y = _mm512_maskz_loadu_pd(live, dy + u),
                  z = _mm512_maskz_loadu_pd(live, dz + u);
    const __m512d d0 = O::add(O::add(O::mul(x, x), O::mul(y, y)), O::mul(z, z));
    const __m256i j16 = _mm256_mullo_epi32(_mm256_maskz_loadu_epi32(live, nb + u),
                                           _mm256_set1_epi32(int(kKernelChannels)));
    const __m256 zf = _mm256_setzero_ps();
    auto e = [&](int a, __m512d c) {
      return O::sub(_mm512_cvtps_pd(_mm256_mmask_i32gather_ps(zf, live, j16, rec + a, 4)), c);
    };
    const __m512d e0 = e(0, c0), e1 = e(1, c1), e2 = e(2, c2);
    const __m512d d1 = O::add(O::add(O::mul(e0, e0), O::mul(e1, e1)), O::mul(e2, e2));
    const __m512d q0 = O::mul(O::sqrt(d0), vhc), q1 = O::mul(O::sqrt(d1), vhc);
    __m512d p0, p1;
    density_shape_lanes<O>(q0, p0);
    density_shape_lanes<O>(q1, p1);
    _mm512_mask_storeu_pd(r0 + u, live, p0);
    _mm512_mask_storeu_pd(r1 + u, live, p1);
  }
}
#pragma GCC diagnostic pop
#pragma GCC pop_options

void neighbor_terms(const double* dx, const double* dy, const double* dz, size_t count,
                    double inv_ri, double inv_hc, double* w, double* rho) {
  static const bool avx512 = simd::use_avx512();
  size_t t = 0;
  if (avx512) neighbor_terms_avx512(dx, dy, dz, count, inv_ri, inv_hc, w, rho, t);
  neighbor_terms_lanes<TermsSse2>(dx, dy, dz, count, inv_ri, inv_hc, w, rho, t);
  for (; t < count; ++t) {
    const double dist = std::sqrt(dx[t] * dx[t] + dy[t] * dy[t] + dz[t] * dz[t]);
    const double q = dist * inv_ri;
    const double qc = dist * inv_hc;
    const double u = std::max(1.0 - qc, 0.0);
    rho[t] = qc <= 0.5 ? 6.0 * qc * qc * (qc - 1.0) + 1.0 : 2.0 * u * u * u;
    w[t] = 1.0 - q * q * q;
  }
}

// The neighbours of a target among a candidate list (positions xs/ys/zs in ascending index
// order, a superset of the target's neighbours): every candidate t in [b, e) with
// |d|² < r2, d = x_t − q in double from the float positions (NeighborGrid's test, the same
// operations), appended in order as offsets d to ox/oy/oz from n (room for e − b + 8 more);
// returns the new count; with oi, also their indices idx[t] to oi (ox null: indices only).
// AVX-512: eight candidates a step, the accepted offsets packed in registers (vcompresspd)
// and stored as a whole step.
size_t scan_window_scalar(const float* xs, const float* ys, const float* zs, size_t t, size_t e,
                          double qx, double qy, double qz, double r2, double* ox, double* oy,
                          double* oz, const uint32_t* idx, uint32_t* oi, size_t n) {
  for (; t < e; ++t) {
    const double dx = double(xs[t]) - qx, dy = double(ys[t]) - qy, dz = double(zs[t]) - qz;
    if (ox) {
      ox[n] = dx;
      oy[n] = dy;
      oz[n] = dz;
    }
    if (oi) oi[n] = idx[t];
    n += size_t(dx * dx + dy * dy + dz * dz < r2);
  }
  return n;
}

#pragma GCC push_options
#pragma GCC target("avx512f,avx512vl,avx512bw,avx512dq")
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
size_t scan_window_avx512(const float* xs, const float* ys, const float* zs, size_t t, size_t e,
                          double qx, double qy, double qz, double r2, double* ox, double* oy,
                          double* oz, const uint32_t* idx, uint32_t* oi, size_t n) {
  const __m512d vqx = _mm512_set1_pd(qx), vqy = _mm512_set1_pd(qy), vqz = _mm512_set1_pd(qz);
  const __m512d vr2 = _mm512_set1_pd(r2);
  for (; t < e; t += 8) {
    const __mmask8 live = e - t >= 8 ? __mmask8(0xff) : __mmask8((1u << (e - t)) - 1u);
    const __m512d dx = _mm512_sub_pd(_mm512_cvtps_pd(_mm256_maskz_loadu_ps(live, xs + t)), vqx);
    const __m512d dy = _mm512_sub_pd(_mm512_cvtps_pd(_mm256_maskz_loadu_ps(live, ys + t)), vqy);
    const __m512d dz = _mm512_sub_pd(_mm512_cvtps_pd(_mm256_maskz_loadu_ps(live, zs + t)), vqz);
    const __m512d d2 = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)),
                                     _mm512_mul_pd(dz, dz));
    const __mmask8 m = _mm512_mask_cmp_pd_mask(live, d2, vr2, _CMP_LT_OQ);
    if (ox) {
      _mm512_storeu_pd(ox + n, _mm512_maskz_compress_pd(m, dx));
      _mm512_storeu_pd(oy + n, _mm512_maskz_compress_pd(m, dy));
      _mm512_storeu_pd(oz + n, _mm512_maskz_compress_pd(m, dz));
    }
    if (oi) {
      const __m256i iv = _mm256_maskz_loadu_epi32(live, idx + t);
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(oi + n), _mm256_maskz_compress_epi32(m, iv));
    }
    n += size_t(__builtin_popcount(unsigned(m)));
  }
  return n;
}
#pragma GCC diagnostic pop
#pragma GCC pop_options

size_t scan_window(const float* xs, const float* ys, const float* zs, size_t b, size_t e,
                   double qx, double qy, double qz, double r2, double* ox, double* oy, double* oz,
                   const uint32_t* idx, uint32_t* oi) {
  static const bool avx512 = simd::use_avx512();
  return avx512 ? scan_window_avx512(xs, ys, zs, b, e, qx, qy, qz, r2, ox, oy, oz, idx, oi, 0)
                : scan_window_scalar(xs, ys, zs, b, e, qx, qy, qz, r2, ox, oy, oz, idx, oi, 0);
}


// Kernel data of a particle at xi from its n neighbour offsets d_k = x_k − x_i, already in
// ns.dx/dy/dz[0, n) (self included, in the global order): see anisotropic.h. The
// per-neighbour terms are computed first (a loop without sums, which vectorises), then summed
// in the list's order.
AnisoParticle particle_from_offsets(const AnisotropicSettings& s, int n_eps, const double xi[3],
                                    size_t count, NeighborScratch& ns) {
  AnisoParticle out;
  const double ri = s.ri_over_h * s.h, inv_ri = 1.0 / ri, inv_hc = 0.5 / s.h;
  double sw = 0.0, m[3] = {0, 0, 0};
  if (ns.w.size() < count) {
    ns.w.resize(count);
    ns.rho.resize(count);
  }
  neighbor_terms(ns.dx.data(), ns.dy.data(), ns.dz.data(), count, inv_ri, inv_hc, ns.w.data(),
                 ns.rho.data());
  for (size_t t = 0; t < count; ++t) {
    out.rho_hat += ns.rho[t];
    const double w = ns.w[t];
    sw += w;
    m[0] += w * ns.dx[t];
    m[1] += w * ns.dy[t];
    m[2] += w * ns.dz[t];
  }
  // The list holds the particle itself once (distance 0); duplicates count as neighbours.
  out.neighbors = std::max(0, int(count) - 1);
  double mu[3];
  for (int a = 0; a < 3; ++a) mu[a] = m[a] / sw;
  // C_ab += (w e_a) e_b, six accumulators held in registers (an array here was spilled and
  // reloaded across two stores every step: a store-forwarding stall per neighbour).
  double c00 = 0, c01 = 0, c02 = 0, c11 = 0, c12 = 0, c22 = 0;
  {
    const double* __restrict wv = ns.w.data();
    const double* __restrict dx = ns.dx.data();
    const double* __restrict dy = ns.dy.data();
    const double* __restrict dz = ns.dz.data();
    for (size_t t = 0; t < count; ++t) {
      const double e0 = dx[t] - mu[0], e1 = dy[t] - mu[1], e2 = dz[t] - mu[2];
      const double we0 = wv[t] * e0, we1 = wv[t] * e1, we2 = wv[t] * e2;
      c00 += we0 * e0;
      c01 += we0 * e1;
      c02 += we0 * e2;
      c11 += we1 * e1;
      c12 += we1 * e2;
      c22 += we2 * e2;
    }
  }
  double C[3][3];
  C[0][0] = c00 / sw;
  C[0][1] = C[1][0] = c01 / sw;
  C[0][2] = C[2][0] = c02 / sw;
  C[1][1] = c11 / sw;
  C[1][2] = C[2][1] = c12 / sw;
  C[2][2] = c22 / sw;
  double V[3][3], ev[3];
  jacobi3(C, V, ev);
  for (int k = 0; k < 3; ++k) out.sigma[k] = ev[k];
  out.anisotropic = out.neighbors > n_eps && ev[0] > 0.0;
  if (out.anisotropic) {
    const double ks = s.kappa * inv_ri * inv_ri;
    const double floor = ev[0] / s.k_r;
    out.stretch = {ks * ev[0], ks * std::max(ev[1], floor), ks * std::max(ev[2], floor)};
    if (s.max_stretch > 0.0)
      for (double& v : out.stretch) v = std::min(v, s.max_stretch);
    for (int a = 0; a < 3; ++a)
      for (int k = 0; k < 3; ++k) out.axes[size_t(3 * a + k)] = V[a][k];
  } else {
    out.stretch = {s.k_n, s.k_n, s.k_n};
    out.axes = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  }
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      double g = 0.0;
      for (int k = 0; k < 3; ++k)
        g += out.axes[size_t(3 * a + k)] * out.axes[size_t(3 * b + k)] / out.stretch[size_t(k)];
      out.G[size_t(3 * a + b)] = g / s.h;
    }
  for (int a = 0; a < 3; ++a) out.mean_offset[size_t(a)] = mu[a];
  for (int a = 0; a < 3; ++a) out.centre[size_t(a)] = xi[a] + s.lambda * mu[a];
  return out;
}

// The same from offsets given by offset(t), t < count.
template <class Offset>
AnisoParticle particle_from_neighbors(const AnisotropicSettings& s, int n_eps, const double xi[3],
                                      size_t count, Offset&& offset, NeighborScratch& ns) {
  if (ns.dx.size() < count) {
    ns.dx.resize(count);
    ns.dy.resize(count);
    ns.dz.resize(count);
  }
  for (size_t t = 0; t < count; ++t) {
    const std::array<double, 3> d = offset(t);
    ns.dx[t] = d[0];
    ns.dy[t] = d[1];
    ns.dz[t] = d[2];
  }
  return particle_from_offsets(s, n_eps, xi, count, ns);
}

// Float kernel data of one particle, exactly as the scatter uses it: centre, Q = G/2, weight
// 1/(ρ̂ Π Σ̃), and the half-extents of the ellipsoid's box in node units.
struct KernelRec {
  float cx, cy, cz;
  float Q[9];
  float weight;
  float e[3];
};

// The record as stored (kKernelChannels floats): the centre first, then Q's upper triangle
// (Q00 Q01 Q02 Q11 Q12 Q22), the weight and e. Q is symmetric bit for bit (G_ab and G_ba are
// the same products in the same order), so the expanded record is the computed one.
constexpr int kUpper[9] = {0, 1, 2, 1, 3, 4, 2, 4, 5};  // Q[t] = stored q[kUpper[t]]
static_assert(kKernelChannels == 13);

KernelRec load_rec(const float* v) {
  KernelRec r;
  r.cx = v[0];
  r.cy = v[1];
  r.cz = v[2];
  for (int t = 0; t < 9; ++t) r.Q[t] = v[3 + kUpper[t]];
  r.weight = v[9];
  for (int a = 0; a < 3; ++a) r.e[a] = v[10 + a];
  return r;
}

void store_rec(const KernelRec& r, float* v) {
  v[0] = r.cx;
  v[1] = r.cy;
  v[2] = r.cz;
  const int upper[6] = {0, 1, 2, 4, 5, 8};
  for (int t = 0; t < 6; ++t) v[3 + t] = r.Q[upper[t]];
  v[9] = r.weight;
  for (int a = 0; a < 3; ++a) v[10 + a] = r.e[a];
}

KernelRec kernel_rec(const AnisoParticle& a, double h, double dx) {
  KernelRec r;
  // e_a = √((Q⁻²)_aa) = 2h √(Σ_k R_ak² Σ̃_k²).
  for (int t = 0; t < 9; ++t) r.Q[t] = float(0.5 * a.G[size_t(t)]);
  r.weight = float(1.0 / (a.rho_hat * a.stretch[0] * a.stretch[1] * a.stretch[2]));
  for (int ax = 0; ax < 3; ++ax) {
    double s2 = 0.0;
    for (int k = 0; k < 3; ++k) {
      const double rk = a.axes[size_t(3 * ax + k)] * a.stretch[size_t(k)];
      s2 += rk * rk;
    }
    r.e[ax] = float(2.0 * h * std::sqrt(s2) / dx);
  }
  r.cx = float(a.centre[0]);
  r.cy = float(a.centre[1]);
  r.cz = float(a.centre[2]);
  return r;
}

// The neighbour lists within r_i of every target of p: finish(t, x_t, count) per target, with
// its neighbours (self included, ascending: the global order) as offsets d = x_k − x_t in
// ns.dx/dy/dz[0, count) (kOffsets) and/or as indices in list[0, count) (kIndices): exactly the
// lists of NeighborGrid::query(x_t, r_i) per target, the targets in an order only the grouping
// decides.
template <bool kOffsets, bool kIndices, class Finish>
void for_each_neighbor_list(const LatticeParticles& p, std::span<const uint32_t> targets,
                            double ri, NeighborScratch& ns, std::vector<uint32_t>& list,
                            Finish&& finish) {
  const double r2 = ri * ri;
  // Targets are taken in groups, those in one cube gw = 0.9 r_i wide: one sorted query of the
  // grid gives the candidates within r_i + (half the group's diagonal) of the group's centre,
  // a superset of every member's neighbours in ascending order, and each member's list is
  // that superset filtered by the grid's own exact test (scan_window), restricted to the run
  // of candidates whose z can lie within r_i. The same neighbour lists as a query per target
  // (every particle within r_i of a member lies within r_i + |member − centre| of the centre),
  // without its per-target rows of cells and sort. (gw and the grid's cells, build radius / 6
  // ≈ 0.3 r_i, were tuned on the 1M ball: 0.35–1.1 r_i and 3–8 cells per radius tried; the
  // smaller groups share a superset among too few members.)
  const double gw = 0.9 * ri;
  const double pad = 1e-6 * ri;
  const double build_radius = ri + gw * std::sqrt(3.0) * 0.5 * 1.01 + 2.0 * pad;
  NeighborGrid grid;
  grid.build(p, build_radius, 6);
  std::vector<uint32_t> nb;
  std::vector<uint64_t> bits;
  if (targets.empty()) return;
  // Group key of each target (cube coordinates from the targets' lower corner), targets
  // ordered by (key, position in targets): the order only decides which members share a
  // superset, never a list.
  double lo[3];
  const float* c[3] = {p.x.data(), p.y.data(), p.z.data()};
  for (int a = 0; a < 3; ++a) {
    lo[a] = c[a][targets[0]];
    for (uint32_t j : targets) lo[a] = std::min(lo[a], double(c[a][j]));
  }
  std::vector<std::pair<uint64_t, uint32_t>> order(targets.size());
  for (size_t t = 0; t < targets.size(); ++t) {
    uint64_t key = 0;
    for (int a = 2; a >= 0; --a) {
      const double g = std::floor((double(c[a][targets[t]]) - lo[a]) / gw);
      key = (key << 21) | uint64_t(std::clamp(g, 0.0, double((1 << 21) - 1)));
    }
    order[t] = {key, uint32_t(t)};
  }
  std::sort(order.begin(), order.end());
  std::vector<float> sx, sy, sz, zmax, zmin;
  for (size_t g0 = 0; g0 < order.size();) {
    size_t g1 = g0 + 1;
    while (g1 < order.size() && order[g1].first == order[g0].first) ++g1;
    double blo[3], bhi[3];
    for (int a = 0; a < 3; ++a) blo[a] = bhi[a] = c[a][targets[order[g0].second]];
    for (size_t u = g0; u < g1; ++u)
      for (int a = 0; a < 3; ++a) {
        const double v = c[a][targets[order[u].second]];
        blo[a] = std::min(blo[a], v);
        bhi[a] = std::max(bhi[a], v);
      }
    double centre[3], diag2 = 0.0;
    for (int a = 0; a < 3; ++a) {
      centre[a] = 0.5 * (blo[a] + bhi[a]);
      diag2 += (bhi[a] - blo[a]) * (bhi[a] - blo[a]);
    }
    const double R = ri + 0.5 * std::sqrt(diag2) + pad;
    if (!(R <= grid.radius())) {  // not expected (cubes gw wide): a query per target
      for (size_t u = g0; u < g1; ++u) {
        const size_t t = order[u].second;
        const uint32_t j = targets[t];
        grid.query(p.x[j], p.y[j], p.z[j], ri, nb, bits);
        const double xj[3] = {p.x[j], p.y[j], p.z[j]};
        if constexpr (kOffsets) {
          if (ns.dx.size() < nb.size()) {
            ns.dx.resize(nb.size());
            ns.dy.resize(nb.size());
            ns.dz.resize(nb.size());
          }
          for (size_t q = 0; q < nb.size(); ++q) {
            const uint32_t k = nb[q];
            ns.dx[q] = double(p.x[k]) - xj[0];
            ns.dy[q] = double(p.y[k]) - xj[1];
            ns.dz[q] = double(p.z[k]) - xj[2];
          }
        }
        if constexpr (kIndices) list.assign(nb.begin(), nb.end());
        finish(t, xj, nb.size());
      }
      g0 = g1;
      continue;
    }
    grid.query(centre[0], centre[1], centre[2], R, nb, bits);
    const size_t n = nb.size();
    sx.resize(n);
    sy.resize(n);
    sz.resize(n);
    zmax.resize(n);
    zmin.resize(n);
    for (size_t q = 0; q < n; ++q) {
      sx[q] = p.x[nb[q]];
      sy[q] = p.y[nb[q]];
      sz[q] = p.z[nb[q]];
    }
    // zmax[q] = max z of [0, q], zmin[q] = min z of [q, n): both ascend.
    // (Running values held in registers: through the arrays, each step waited on the
    // store of the last.)
    if (n > 0) {
      const float* __restrict z = sz.data();
      float* __restrict hi = zmax.data();
      float* __restrict lo = zmin.data();
      float run = z[0];
      for (size_t q = 0; q < n; ++q) hi[q] = run = std::max(run, z[q]);
      run = z[n - 1];
      for (size_t q = n; q-- > 0;) lo[q] = run = std::min(run, z[q]);
    }
    if constexpr (kOffsets) {
      if (ns.dx.size() < n + 8) {
        ns.dx.resize(n + 8);
        ns.dy.resize(n + 8);
        ns.dz.resize(n + 8);
      }
    }
    if (kIndices && list.size() < n + 8) list.resize(n + 8);
    for (size_t u = g0; u < g1; ++u) {
      const size_t t = order[u].second;
      const uint32_t j = targets[t];
      const double xj[3] = {p.x[j], p.y[j], p.z[j]};
      // Candidates before b have z ≤ zmax[b − 1] ≤ z_j − r_i − pad, those from e on
      // z ≥ zmin[e] ≥ z_j + r_i + pad: |dz| > r_i, outside the test.
      const double zlo = xj[2] - ri - pad, zhi = xj[2] + ri + pad;
      const size_t b = size_t(std::partition_point(zmax.begin(), zmax.end(),
                                                   [&](float v) { return double(v) <= zlo; }) -
                              zmax.begin());
      const size_t e = size_t(std::partition_point(zmin.begin(), zmin.end(),
                                                   [&](float v) { return double(v) < zhi; }) -
                              zmin.begin());
      const size_t count =
          b < e ? scan_window(sx.data(), sy.data(), sz.data(), b, e, xj[0], xj[1], xj[2], r2,
                              kOffsets ? ns.dx.data() : nullptr, ns.dy.data(), ns.dz.data(),
                              nb.data(), kIndices ? list.data() : nullptr)
                : 0;
      finish(t, xj, count);
    }
    g0 = g1;
  }
}

#define SURFSTREAM_ROW_STEP static inline __attribute__((always_inline))
#define SURFSTREAM_ROWS "engine/fields/anisotropic_rows.inc"
#define SURFSTREAM_ROWS_AVX512
#include "engine/fields/row_kernels.inc"
#undef SURFSTREAM_ROW_STEP

}  // namespace

AnisotropicField::~AnisotropicField() = default;

std::string AnisotropicKernels::signature() const {
  const AnisotropicSettings& s = field_.settings();
  char buf[320];
  std::snprintf(buf, sizeof buf, "anisotropic_kernels h=%.17g r=%.17g kr=%.17g kn=%.17g n=%d "
                "lambda=%.17g kappa=%.17g max=%.17g ri=%.17g comp=%d", s.h, s.particle_radius,
                s.k_r, s.k_n, field_.neighbor_threshold(), s.lambda, s.kappa, s.max_stretch,
                s.ri_over_h, int(s.compensate));
  return buf;
}

double AnisotropicKernels::reach() const { return field_.pca_radius(); }

double AnisotropicKernels::node_reach(const float* values, float x, float y, float z,
                                      const Lattice& lattice) const {
  const KernelRec r = load_rec(values);
  const double c[3] = {r.cx, r.cy, r.cz}, p[3] = {x, y, z};
  double reach = 0.0;
  for (int a = 0; a < 3; ++a) {
    const double v = std::abs(c[a] - p[a]) + double(r.e[a]) * lattice.dx;
    if (!(v >= 0.0) || !std::isfinite(v)) return -1.0;  // no bound: keep the method's
    reach = std::max(reach, v);
  }
  return reach * (1.0 + 1e-4);
}

int AnisotropicKernels::passes() const { return field_.compensation_gain() > 0.0 ? 3 : 1; }

void AnisotropicKernels::compute(int pass, const Lattice& lattice, const LatticeParticles& p,
                                 std::span<const uint32_t> targets, std::span<float> out) const {
  const AnisotropicSettings& s = field_.settings();
  const double ri = field_.pca_radius();
  // Passes 1 and 2 visit the same neighbour lists as pass 0 (for_each_neighbor_list), as
  // indices.
  NeighborScratch ns;
  std::vector<uint32_t> nb;
  // AVX-512 terms (gathers of the records by 32-bit element index).
  static const bool avx512 = simd::use_avx512();
  const bool vector_terms = avx512 && p.size() < (size_t(1) << 26) &&
                            p.quantity_channels == kKernelChannels;
  if (pass == 2) {
    // Volumes at the compensated centres: weight × ρ̂(x) / ρ̂(x̃), both isotropic densities
    // (h_c = 2h) over the same neighbours.
    const double inv_hc = 0.5 / s.h;
    const auto P = &AnisotropicField::density_shape;
    for_each_neighbor_list<true, true>(p, targets, ri, ns, nb,
                                       [&](size_t t, const double xi[3], size_t count) {
      const uint32_t i = targets[t];
      KernelRec r = load_rec(p.quantities.data() + size_t(i) * kKernelChannels);
      const double ci[3] = {r.cx, r.cy, r.cz};
      double r0 = 0.0, r1 = 0.0;
      if (vector_terms) {
        ns.terms(count);
        volume_terms_avx512(ns.dx.data(), ns.dy.data(), ns.dz.data(), nb.data(), count, p, ci,
                            inv_hc, ns.t0.data(), ns.t1.data());
        for (size_t u = 0; u < count; ++u) {
          r0 += ns.t0[u];
          r1 += ns.t1[u];
        }
      } else {
        for (size_t u = 0; u < count; ++u) {
          const uint32_t j = nb[u];
          const float* cj = p.quantities.data() + size_t(j) * kKernelChannels;
          double d0 = 0.0, d1 = 0.0;
          const double pj[3] = {p.x[j], p.y[j], p.z[j]};
          for (int a = 0; a < 3; ++a) {
            d0 += (pj[a] - xi[a]) * (pj[a] - xi[a]);
            d1 += (double(cj[a]) - ci[a]) * (double(cj[a]) - ci[a]);
          }
          r0 += P(std::sqrt(d0) * inv_hc);
          r1 += P(std::sqrt(d1) * inv_hc);
        }
      }
      if (r1 > 0.0) r.weight = float(double(r.weight) * r0 / r1);
      store_rec(r, out.data() + t * kKernelChannels);
    });
    return;
  }
  if (pass == 1) {
    // Boundary compensation: x̃_i = x̄_i − g Σ_j w_ij (x̄_j − x_j) / Σ_j w_ij (the same weights
    // and neighbours as the first pass, in the global order).
    if (p.quantity_channels != kKernelChannels)
      throw Error(Stage::field, "anisotropic: the compensation pass needs the kernel records");
    for_each_neighbor_list<true, true>(p, targets, ri, ns, nb,
                                       [&](size_t t, const double xi[3], size_t count) {
      const uint32_t i = targets[t];
      KernelRec r = load_rec(p.quantities.data() + size_t(i) * kKernelChannels);
      double sw = 0.0, m[3] = {0, 0, 0};
      if (vector_terms) {
        ns.terms(count);
        compensation_terms_avx512(ns.dx.data(), ns.dy.data(), ns.dz.data(), nb.data(), count, p,
                                  ri, ns.w.data(), ns.t0.data(), ns.t1.data(), ns.t2.data());
        for (size_t u = 0; u < count; ++u) {
          sw += ns.w[u];
          m[0] += ns.t0[u];
          m[1] += ns.t1[u];
          m[2] += ns.t2[u];
        }
      } else {
        for (size_t u = 0; u < count; ++u) {
          const uint32_t j = nb[u];
          const double pj[3] = {p.x[j], p.y[j], p.z[j]};
          const double d[3] = {pj[0] - xi[0], pj[1] - xi[1], pj[2] - xi[2]};
          const double q = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) / ri;
          const double w = 1.0 - q * q * q;
          const float* cj = p.quantities.data() + size_t(j) * kKernelChannels;
          sw += w;
          for (int a = 0; a < 3; ++a) m[a] += w * (double(cj[a]) - pj[a]);
        }
      }
      const double ci[3] = {r.cx, r.cy, r.cz};
      const std::array<double, 3> x = field_.compensated(xi, ci, sw, m);
      r.cx = float(x[0]);
      r.cy = float(x[1]);
      r.cz = float(x[2]);
      store_rec(r, out.data() + t * kKernelChannels);
    });
    return;
  }
  for_each_neighbor_list<true, false>(p, targets, ri, ns, nb,
                                      [&](size_t t, const double xj[3], size_t count) {
    const AnisoParticle a = particle_from_offsets(s, field_.neighbor_threshold(), xj, count, ns);
    store_rec(kernel_rec(a, s.h, lattice.dx), out.data() + t * kKernelChannels);
  });
}

size_t AnisotropicField::bytes_per_gathered_particle() const {
  // The pass's neighbour grid (8, + 12 for its cell-ordered coordinates) and result buffers
  // (2 × 64 per bin particle, bounded by this).
  return 20 + 2 * sizeof(KernelRec);  // (a bound: the stored records are 52 bytes)
}

AnisotropicField::AnisotropicField(const AnisotropicSettings& s)
    : settings_(s), kernels_(*this) {
  auto finite_pos = [](double v) { return v > 0.0 && std::isfinite(v); };
  if (!finite_pos(s.particle_radius))
    throw Error(Stage::settings, "particle radius must be positive and finite");
  if (!finite_pos(s.h)) throw Error(Stage::settings, "anisotropic: h must be positive and finite");
  if (!(s.iso_color > 0.0 && s.iso_color <= 1.0))
    throw Error(Stage::settings, "anisotropic: the colour iso value must lie in (0, 1]");
  if (!(s.k_r >= 1.0) || !std::isfinite(s.k_r))
    throw Error(Stage::settings, "--aniso-kr must be at least 1");
  if (!finite_pos(s.k_n)) throw Error(Stage::settings, "--aniso-kn must be positive");
  if (s.n_eps < -1)
    throw Error(Stage::settings, "--aniso-neighbors must be non-negative (or -1: scale-free)");
  if (s.n_eps >= 0) {
    n_eps_ = s.n_eps;
  } else {
    const double ratio = s.ri_over_h * s.h / (2.0 * s.particle_radius);  // r_i / 2r
    const double full = 4.0 * M_PI / 3.0 * ratio * ratio * ratio;
    if (!(full < 1e9)) throw Error(Stage::settings, "anisotropic: h / r is absurdly large");
    n_eps_ = int(std::floor(3.0 / 32.0 * full));
  }
  if (!(s.lambda >= 0.0 && s.lambda <= 1.0))
    throw Error(Stage::settings, "--aniso-lambda must lie in [0, 1]");
  if (!finite_pos(s.kappa)) throw Error(Stage::settings, "--aniso-ks must be positive");
  if (!(s.compensation_cap >= 1.0 && s.compensation_cap <= 4.0))
    throw Error(Stage::settings, "--aniso-compensation-cap must lie in [1, 4]");
  if (!(s.max_stretch >= 0.0) || !std::isfinite(s.max_stretch))
    throw Error(Stage::settings, "--aniso-max-stretch must be non-negative (0 = no clamp)");
  // The compensation gain g = f₀ / m̄₀ on a flat lattice of the rest spacing 2r: a particle k
  // layers below its top sees every lattice point within r_i no more than k layers above it;
  // f_k = |μ| there (inward), and the top layer's neighbour mean of μ is m̄₀ = Σ w f_{−l} / Σ w
  // over its neighbours (l ≤ 0 their layer offsets), so x̄ − g m̄ keeps the top layer in place.
  if (s.compensate && s.lambda > 0.0) {
    const double sp = 2.0 * s.particle_radius, ri = pca_radius();
    const int m = int(std::ceil(ri / sp));
    std::vector<std::array<double, 3>> ball;
    for (int l = -m; l <= m; ++l)
      for (int j = -m; j <= m; ++j)
        for (int i = -m; i <= m; ++i) {
          const std::array<double, 3> v{i * sp, j * sp, l * sp};
          if (v[0] * v[0] + v[1] * v[1] + v[2] * v[2] < ri * ri) ball.push_back(v);
        }
    NeighborScratch ns;
    std::vector<double> f(size_t(m) + 1, 0.0);
    for (int k = 0; k < m; ++k) {
      std::vector<std::array<double, 3>> d;
      for (const auto& v : ball)
        if (v[2] <= k * sp) d.push_back(v);
      const double o[3] = {0, 0, 0};
      const AnisoParticle q = particle_from_neighbors(settings_, n_eps_, o, d.size(),
                                                      [&](size_t t) { return d[t]; }, ns);
      f[size_t(k)] = -q.mean_offset[2];
    }
    double a = 0.0, b = 0.0;
    for (const auto& v : ball) {
      const int l = int(std::lround(v[2] / sp));
      if (l > 0) continue;
      const double q = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) / ri;
      const double w = 1.0 - q * q * q;
      a += w * f[size_t(std::min(-l, m))];
      b += w;
    }
    if (a > 0.0 && f[0] > 0.0) {
      gain_ = f[0] / (a / b);
      cap_ = s.compensation_cap * f[0];
    }
  }
}

double AnisotropicField::max_stretch_bound() const {
  const double top = settings_.max_stretch > 0.0 ? std::min(settings_.kappa, settings_.max_stretch)
                                                 : settings_.kappa;
  return std::max(settings_.k_n, top);
}

double AnisotropicField::kernel_reach() const {
  return 2.0 * settings_.h * max_stretch_bound() + settings_.lambda * pca_radius();
}

size_t AnisotropicField::workspace_bytes(const NodeBox& box) const {
  return size_t(simd::padded_row(box.size(0)) * box.size(1) * box.size(2)) * sizeof(float);
}

AnisoParticle AnisotropicField::particle(const std::vector<std::array<double, 3>>& p,
                                         size_t i) const {
  const double ri = pca_radius();
  std::vector<std::array<double, 3>> d{{0.0, 0.0, 0.0}};
  for (size_t k = 0; k < p.size(); ++k) {
    if (k == i) continue;
    const std::array<double, 3> e{p[k][0] - p[i][0], p[k][1] - p[i][1], p[k][2] - p[i][2]};
    if (e[0] * e[0] + e[1] * e[1] + e[2] * e[2] < ri * ri) d.push_back(e);
  }
  NeighborScratch ns;
  return particle_from_neighbors(settings_, n_eps_, p[i].data(), d.size(),
                                 [&](size_t t) { return d[t]; }, ns);
}

std::vector<AnisoParticle> AnisotropicField::particles(
    const std::vector<std::array<double, 3>>& p) const {
  std::vector<AnisoParticle> out(p.size());
  for (size_t i = 0; i < p.size(); ++i) out[i] = particle(p, i);
  if (!(gain_ > 0.0)) return out;
  const double ri = pca_radius(), inv_hc = 0.5 / settings_.h;
  auto dist = [](const std::array<double, 3>& a, const std::array<double, 3>& b) {
    return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                     (a[2] - b[2]) * (a[2] - b[2]));
  };
  std::vector<std::array<double, 3>> comp(p.size());
  for (size_t i = 0; i < p.size(); ++i) {
    double sw = 0.0, m[3] = {0, 0, 0};
    for (size_t j = 0; j < p.size(); ++j) {
      const double q = dist(p[j], p[i]) / ri;
      if (!(q < 1.0)) continue;
      const double w = 1.0 - q * q * q;
      sw += w;
      for (int a = 0; a < 3; ++a) m[a] += w * (out[j].centre[size_t(a)] - p[j][size_t(a)]);
    }
    comp[i] = compensated(p[i].data(), out[i].centre.data(), sw, m);
  }
  for (size_t i = 0; i < p.size(); ++i) {
    double r0 = 0.0, r1 = 0.0;
    for (size_t j = 0; j < p.size(); ++j) {
      if (!(dist(p[j], p[i]) < ri)) continue;
      r0 += density_shape(dist(p[j], p[i]) * inv_hc);
      r1 += density_shape(dist(comp[j], comp[i]) * inv_hc);
    }
    out[i].centre = comp[i];
    if (r1 > 0.0) out[i].rho_hat *= r1 / r0;
  }
  return out;
}

std::array<double, 3> AnisotropicField::compensated(const double x[3], const double c[3],
                                                     double sw, const double m[3]) const {
  // c = min(f₀, g |⟨μ⟩|) along ⟨μ⟩ = m / (λ Σw); x̃ = x̄ − λ c ⟨μ⟩/|⟨μ⟩|, |x̃ − x| ≤ λ r_i.
  const double lambda = settings_.lambda;
  const double ml = std::sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
  const double mu_bar = sw > 0.0 ? ml / (sw * lambda) : 0.0;
  const double cc = std::min(cap_, gain_ * mu_bar);
  const double k0 = ml > 0.0 ? lambda * cc / ml : 0.0;
  double move[3], len = 0.0;
  for (int a = 0; a < 3; ++a) {
    move[a] = c[a] - x[a] - k0 * m[a];
    len += move[a] * move[a];
  }
  len = std::sqrt(len);
  const double cap = lambda * pca_radius();
  const double k = len > cap ? cap / len : 1.0;
  return {x[0] + k * move[0], x[1] + k * move[1], x[2] + k * move[2]};
}

double AnisotropicField::density_shape(double qc) {
  const double u = std::max(1.0 - qc, 0.0);
  return qc <= 0.5 ? 6.0 * qc * qc * (qc - 1.0) + 1.0 : 2.0 * u * u * u;
}

void AnisotropicField::evaluate(const Lattice& lattice, const NodeBox& box,
                                const LatticeParticles& p, std::span<float> phi,
                                FieldWorkspace& ws) const {
  scatter::NodeAxes nodes;
  scatter::node_axes(lattice, box, nodes);
  const size_t n = nodes.padded_count();
  ws.acc.assign(n, 0.0f);
  float* c = ws.acc.data();
  if (p.size() > 0 && (p.quantity_channels != kKernelChannels ||
                       p.quantities.size() != p.size() * kKernelChannels))
    throw Error(Stage::field, "anisotropic: the gathered particles carry no kernel data (the "
                              "per-particle pass did not run)");
  // The whole scatter is compiled per instruction set (anisotropic_rows.inc).
  static const bool avx512 = simd::use_avx512(), avx2 = simd::use_avx2();
  if (avx512)
    k_avx512::aniso_scatter(nodes, p, c);
  else if (avx2)
    k_avx2::aniso_scatter(nodes, p, c);
  else
    k_sse::aniso_scatter(nodes, p, c);
  const float iso_c = float(settings_.iso_color);
  for (int64_t row = 0; row < nodes.ny * nodes.nz; ++row)
    for (int64_t i = 0; i < nodes.nx; ++i)
      phi[size_t(row * nodes.nx + i)] = iso_c - c[size_t(row * nodes.sx + i)];
}

std::unique_ptr<FieldMethod> make_anisotropic_field(const FieldOptions& o, const FieldScale& s) {
  AnisotropicSettings a;
  a.particle_radius = s.particle_radius;
  a.h = 0.5 * s.support_radius;
  // 1/2, the boundary level of a normalised colour, once the centres keep the boundary in
  // place; Yu & Turk's plain smoothing keeps sph's 0.6 (the old output).
  a.iso_color = o.iso.value_or(o.aniso_compensate ? 0.5 : 0.6);
  a.k_r = o.aniso_kr;
  a.k_n = o.aniso_kn;
  a.n_eps = o.aniso_neighbors;
  a.lambda = o.aniso_lambda;
  a.kappa = o.aniso_ks;
  a.max_stretch = o.aniso_max_stretch;
  a.compensate = o.aniso_compensate;
  a.compensation_cap = o.aniso_compensation_cap;
  auto f = std::make_unique<AnisotropicField>(a);
  std::vector<MethodParameter> params = {
      {"aniso",
       {o.aniso_kr, o.aniso_kn, int64_t(o.aniso_neighbors), o.aniso_lambda, o.aniso_ks,
        o.aniso_max_stretch},
       true}};
  if (!o.aniso_compensate) params.push_back({"aniso_no_compensation", {true}, false});
  // Recorded only when not 1 (caches written before the option keep their parameters).
  if (o.aniso_compensate && o.aniso_compensation_cap != 1.0)
    params.push_back({"aniso_compensation_cap", {o.aniso_compensation_cap}, false});
  f->set_parameters(params);
  return f;
}

}  // namespace surfstream
