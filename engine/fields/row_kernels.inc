// row_kernels.inc — instantiates a field's SIMD row-kernel file once per lane type
// (simd_lanes.h): namespace k_sse with L = simd::Sse, and namespace k_avx2 with L = simd::Avx2
// compiled for AVX2, so the caller picks one at run time (simd::use_avx2()). Define
// SURFSTREAM_ROWS as the quoted path of the kernel file, then include this inside the field's
// anonymous namespace; it undefines SURFSTREAM_ROWS.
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
#undef SURFSTREAM_ROWS
