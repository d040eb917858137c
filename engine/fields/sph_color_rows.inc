// SPH colour row kernel, included once per lane type L (simd_lanes.h) by sph_color.cpp.
// c += a · P(q), q = |x_j − x|/h_c, P the cubic spline (sph_kernel.h): for q ≥ 1 the clamped
// u = max(1 − q, 0) is 0 and the term is +0, so nodes outside the support are unchanged.
inline void sph_row(float* __restrict c, const float* __restrict nodeX, int i0, int i1, float px,
                    float a2, float invH, float weight) {
  const L::V vpx = L::set1(px), va = L::set1(a2), vinv = L::set1(invH), vw = L::set1(weight);
  const L::V one = L::set1(1.0f), two = L::set1(2.0f), six = L::set1(6.0f), half = L::set1(0.5f);
  const L::V zero = L::zero();
  for (int i = i0; i <= i1; i += L::kLanes) {
    const L::V ddx = L::sub(vpx, L::load(nodeX + i));
    const L::V q = L::mul(L::sqrt(L::add(L::mul(ddx, ddx), va)), vinv);
    const L::V inner = L::add(L::mul(L::mul(six, L::mul(q, q)), L::sub(q, one)), one);
    const L::V u = L::max(L::sub(one, q), zero);
    const L::V outer = L::mul(two, L::mul(L::mul(u, u), u));
    const L::V p = L::select_le(q, half, inner, outer);
    L::store(c + i, L::add(L::load(c + i), L::mul(vw, p)));
  }
}
