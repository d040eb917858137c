// Anisotropic colour row kernel, included once per lane type L (simd_lanes.h) by
// anisotropic.cpp. With d = x̄_j − x (ddx varying along the row; dy, dz fixed),
// v = Q d = Q[:,0]·ddx + (c0, c1, c2), q = |v|, c += a·P(q), P the cubic spline with support 1
// (Q = G/2). For q ≥ 1 the clamped 1 − q is 0 and the term is +0.
inline void aniso_row(float* __restrict c, const float* __restrict nodeX, int i0, int i1,
                      float cx, float q0, float q1, float q2, float c0, float c1, float c2,
                      float weight) {
  const L::V vcx = L::set1(cx), vq0 = L::set1(q0), vq1 = L::set1(q1), vq2 = L::set1(q2);
  const L::V vc0 = L::set1(c0), vc1 = L::set1(c1), vc2 = L::set1(c2), vw = L::set1(weight);
  const L::V one = L::set1(1.0f), two = L::set1(2.0f), six = L::set1(6.0f), half = L::set1(0.5f);
  const L::V zero = L::zero();
  for (int i = i0; i <= i1; i += L::kLanes) {
    const L::V ddx = L::sub(vcx, L::load(nodeX + i));
    const L::V v0 = L::add(L::mul(vq0, ddx), vc0);
    const L::V v1 = L::add(L::mul(vq1, ddx), vc1);
    const L::V v2 = L::add(L::mul(vq2, ddx), vc2);
    const L::V q = L::sqrt(L::add(L::add(L::mul(v0, v0), L::mul(v1, v1)), L::mul(v2, v2)));
    const L::V inner = L::add(L::mul(L::mul(six, L::mul(q, q)), L::sub(q, one)), one);
    const L::V u = L::max(L::sub(one, q), zero);
    const L::V outer = L::mul(two, L::mul(L::mul(u, u), u));
    const L::V p = L::select_le(q, half, inner, outer);
    L::store(c + i, L::add(L::load(c + i), L::mul(vw, p)));
  }
}
