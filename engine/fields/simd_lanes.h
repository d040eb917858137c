// simd_lanes.h — lane types (SSE 4, AVX2 8, AVX-512 16 floats) with the same static operations,
// so a row kernel written once (an .inc included once per lane type, the wider copies inside
// `#pragma GCC target(...)`) runs on any. Only correctly rounded IEEE single-precision operations
// (add, sub, mul, div, sqrt, floor, ceil, min, max, compare, select), never FMA: every width gives bit-identical
// per-lane results, so the path is picked at run time (SURFSTREAM_SIMD=sse|avx2 caps it).
// Tails: tail(n) names the first min(n, kLanes) lanes; load_m / store_m touch only those on
// AVX-512 (masked) and the whole step on SSE / AVX2; a kernel whose extra lanes add exactly +0
// gives the same bits either way.
#pragma once
#include <cstdint>
#include <cstdlib>
#include <string>
#include <immintrin.h>

namespace surfstream::simd {

#define SURFSTREAM_LANE_FN static inline __attribute__((always_inline))

struct Sse {
  using V = __m128;
  static constexpr int kLanes = 4;
  SURFSTREAM_LANE_FN V load(const float* p) { return _mm_loadu_ps(p); }
  SURFSTREAM_LANE_FN void store(float* p, V v) { _mm_storeu_ps(p, v); }
  SURFSTREAM_LANE_FN V set1(float a) { return _mm_set1_ps(a); }
  SURFSTREAM_LANE_FN V zero() { return _mm_setzero_ps(); }
  SURFSTREAM_LANE_FN V add(V a, V b) { return _mm_add_ps(a, b); }
  SURFSTREAM_LANE_FN V sub(V a, V b) { return _mm_sub_ps(a, b); }
  SURFSTREAM_LANE_FN V mul(V a, V b) { return _mm_mul_ps(a, b); }
  SURFSTREAM_LANE_FN V div(V a, V b) { return _mm_div_ps(a, b); }
  SURFSTREAM_LANE_FN V max(V a, V b) { return _mm_max_ps(a, b); }
  SURFSTREAM_LANE_FN V min(V a, V b) { return _mm_min_ps(a, b); }
  SURFSTREAM_LANE_FN V sqrt(V a) { return _mm_sqrt_ps(a); }
  SURFSTREAM_LANE_FN V floor(V a) { return _mm_floor_ps(a); }
  SURFSTREAM_LANE_FN V ceil(V a) { return _mm_ceil_ps(a); }
  /// Lane-wise a ≤ b ? x : y.
  SURFSTREAM_LANE_FN V select_le(V a, V b, V x, V y) {
    const V m = _mm_cmple_ps(a, b);
    return _mm_or_ps(_mm_and_ps(m, x), _mm_andnot_ps(m, y));
  }
  using M = int;
  SURFSTREAM_LANE_FN M tail(int) { return 0; }
  SURFSTREAM_LANE_FN V load_m(const float* p, M) { return load(p); }
  SURFSTREAM_LANE_FN void store_m(float* p, M, V v) { store(p, v); }
};

#pragma GCC push_options
#pragma GCC target("avx2")
struct Avx2 {
  using V = __m256;
  static constexpr int kLanes = 8;
  SURFSTREAM_LANE_FN V load(const float* p) { return _mm256_loadu_ps(p); }
  SURFSTREAM_LANE_FN void store(float* p, V v) { _mm256_storeu_ps(p, v); }
  SURFSTREAM_LANE_FN V set1(float a) { return _mm256_set1_ps(a); }
  SURFSTREAM_LANE_FN V zero() { return _mm256_setzero_ps(); }
  SURFSTREAM_LANE_FN V add(V a, V b) { return _mm256_add_ps(a, b); }
  SURFSTREAM_LANE_FN V sub(V a, V b) { return _mm256_sub_ps(a, b); }
  SURFSTREAM_LANE_FN V mul(V a, V b) { return _mm256_mul_ps(a, b); }
  SURFSTREAM_LANE_FN V div(V a, V b) { return _mm256_div_ps(a, b); }
  SURFSTREAM_LANE_FN V max(V a, V b) { return _mm256_max_ps(a, b); }
  SURFSTREAM_LANE_FN V min(V a, V b) { return _mm256_min_ps(a, b); }
  SURFSTREAM_LANE_FN V sqrt(V a) { return _mm256_sqrt_ps(a); }
  SURFSTREAM_LANE_FN V floor(V a) { return _mm256_floor_ps(a); }
  SURFSTREAM_LANE_FN V ceil(V a) { return _mm256_ceil_ps(a); }
  SURFSTREAM_LANE_FN V select_le(V a, V b, V x, V y) {
    return _mm256_blendv_ps(y, x, _mm256_cmp_ps(a, b, _CMP_LE_OQ));
  }
  using M = int;
  SURFSTREAM_LANE_FN M tail(int) { return 0; }
  SURFSTREAM_LANE_FN V load_m(const float* p, M) { return load(p); }
  SURFSTREAM_LANE_FN void store_m(float* p, M, V v) { store(p, v); }
};
#pragma GCC pop_options

#pragma GCC push_options
#pragma GCC target("avx512f,avx512vl,avx512bw,avx512dq")
struct Avx512 {
  using V = __m512;
  static constexpr int kLanes = 16;
  SURFSTREAM_LANE_FN V load(const float* p) { return _mm512_loadu_ps(p); }
  SURFSTREAM_LANE_FN void store(float* p, V v) { _mm512_storeu_ps(p, v); }
  SURFSTREAM_LANE_FN V set1(float a) { return _mm512_set1_ps(a); }
  SURFSTREAM_LANE_FN V zero() { return _mm512_setzero_ps(); }
  SURFSTREAM_LANE_FN V add(V a, V b) { return _mm512_add_ps(a, b); }
  SURFSTREAM_LANE_FN V sub(V a, V b) { return _mm512_sub_ps(a, b); }
  SURFSTREAM_LANE_FN V mul(V a, V b) { return _mm512_mul_ps(a, b); }
  SURFSTREAM_LANE_FN V div(V a, V b) { return _mm512_div_ps(a, b); }
  SURFSTREAM_LANE_FN V max(V a, V b) { return _mm512_max_ps(a, b); }
  SURFSTREAM_LANE_FN V min(V a, V b) { return _mm512_min_ps(a, b); }
  SURFSTREAM_LANE_FN V sqrt(V a) { return _mm512_sqrt_ps(a); }
  SURFSTREAM_LANE_FN V floor(V a) {
    return _mm512_roundscale_ps(a, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
  }
  SURFSTREAM_LANE_FN V ceil(V a) {
    return _mm512_roundscale_ps(a, _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC);
  }
  SURFSTREAM_LANE_FN V select_le(V a, V b, V x, V y) {
    return _mm512_mask_blend_ps(_mm512_cmp_ps_mask(a, b, _CMP_LE_OQ), y, x);
  }
  using M = __mmask16;
  /// The first min(n, 16) lanes (n ≥ 1).
  SURFSTREAM_LANE_FN M tail(int n) { return n >= 16 ? M(0xffff) : M((1u << n) - 1u); }
  SURFSTREAM_LANE_FN V load_m(const float* p, M m) { return _mm512_maskz_loadu_ps(m, p); }
  SURFSTREAM_LANE_FN void store_m(float* p, M m, V v) { _mm512_mask_storeu_ps(p, m, v); }
};
#pragma GCC pop_options

#undef SURFSTREAM_LANE_FN

/// Whether the AVX2 row kernels should run (CPU support, not overridden by SURFSTREAM_SIMD=sse).
inline bool use_avx2() {
  if (const char* e = std::getenv("SURFSTREAM_SIMD"); e && std::string(e) == "sse") return false;
  return __builtin_cpu_supports("avx2");
}

/// Whether the AVX-512 kernels (AVX-512 F/VL/BW/DQ) should run (CPU support, not overridden by
/// SURFSTREAM_SIMD=sse or =avx2).
inline bool use_avx512() {
  if (const char* e = std::getenv("SURFSTREAM_SIMD");
      e && (std::string(e) == "sse" || std::string(e) == "avx2"))
    return false;
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
         __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512dq");
}

/// Rows of a node box are padded to a multiple of this plus one step, so the widest SIMD step
/// never leaves its row (padding nodes carry finite coordinates and are never read back).
inline constexpr int kRowPad = 8;
inline int64_t padded_row(int64_t nx) { return ((nx + kRowPad - 1) / kRowPad) * kRowPad + kRowPad; }

}  // namespace surfstream::simd
