// radix_sort.h — stable LSD radix sort by a bit range of a 64-bit key (marching cubes' edge
// keys, particle_bins' cell ranks). Cost: ⌈bits / 11⌉ histogram + scatter passes over n.
// Elements equal in the sorted bits keep their order: the result is the stable sort by them.
#pragma once
#include <algorithm>
#include <cstddef>
#include <cstdint>

namespace surfstream {

/// Stable sort of a[0, n) by bits [lo_bit, hi_bit) of key(a[i]) (tmp: n scratch elements).
/// Values built in ascending order of their bits below lo_bit come out as std::sort puts them.
template <class T, class Key>
void radix_sort_bits(T* a, T* tmp, size_t n, int lo_bit, int hi_bit, Key&& key) {
  constexpr int kMaxDigit = 11;
  const int bits = hi_bit - lo_bit;
  if (bits <= 0 || n < 2) return;
  const int passes = (bits + kMaxDigit - 1) / kMaxDigit;
  const int width = (bits + passes - 1) / passes;
  const uint64_t mask = (uint64_t(1) << width) - 1;
  uint32_t count[size_t(1) << kMaxDigit];
  T* src = a;
  T* dst = tmp;
  for (int p = 0; p < passes; ++p) {
    const int shift = lo_bit + p * width;
    std::fill(count, count + (mask + 1), 0u);
    for (size_t i = 0; i < n; ++i) ++count[(key(src[i]) >> shift) & mask];
    uint32_t sum = 0;
    for (uint64_t d = 0; d <= mask; ++d) {
      const uint32_t c = count[d];
      count[d] = sum;
      sum += c;
    }
    for (size_t i = 0; i < n; ++i) dst[count[(key(src[i]) >> shift) & mask]++] = src[i];
    std::swap(src, dst);
  }
  if (src != a) std::copy(src, src + n, a);
}

}  // namespace surfstream
