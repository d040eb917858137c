// row_kernels.inc — instantiates a field's SIMD row-kernel file once per lane type
// (simd_lanes.h): namespace k_sse with L = simd::Sse, and namespace k_avx2 with L = simd::Avx2
// compiled for AVX2, so the caller picks one at run time (simd::use_avx2()); with
// SURFSTREAM_ROWS_AVX512 defined also namespace k_avx512 with L = simd::Avx512 (use_avx512()).
// Define SURFSTREAM_ROWS as the quoted path of the kernel file, then include this inside the
// field's anonymous namespace; it undefines SURFSTREAM_ROWS (and SURFSTREAM_ROWS_AVX512).
namespace k_sse {
using L = simd::Sse;
#include SURFSTREAM_ROWS
}  // namespace k_sse
#pragma GCC push_options
#pragma GCC target("avx2")
namespace k_avx2 {
using L = simd::Avx2;
#include SURFSTREAM_ROWS
}  // namespace k_avx2
#pragma GCC pop_options
#ifdef SURFSTREAM_ROWS_AVX512
#pragma GCC push_options
#pragma GCC target("avx512f,avx512vl,avx512bw,avx512dq")
#pragma GCC diagnostic push
// GCC 12: _mm512_undefined_ps() inside the unmasked intrinsics reads as "maybe uninitialized".
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
namespace k_avx512 {
using L = simd::Avx512;
#define SURFSTREAM_LANES_AVX512
#include SURFSTREAM_ROWS
#undef SURFSTREAM_LANES_AVX512
}  // namespace k_avx512
#pragma GCC diagnostic pop
#pragma GCC pop_options
#undef SURFSTREAM_ROWS_AVX512
#endif
#undef SURFSTREAM_ROWS
