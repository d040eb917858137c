// APKG07 row kernel, included once per lane type L (simd_lanes.h) by adams.cpp: ZB05's
// accumulators plus E = Σ k d_j, k = max(0, 1 − |x − x_j|²/R²)³. Outside the support k = +0, so
// the padded tail of a step leaves those nodes unchanged.
inline void adams_row(float* __restrict s, float* __restrict ax, float* __restrict ay,
                      float* __restrict az, float* __restrict ae, const float* __restrict nodeX,
                      int i0, int i1, float px, float dy, float dz, float a, float invR2,
                      float dq) {
  const L::V vpx = L::set1(px), va = L::set1(a), vinv = L::set1(invR2), vdy = L::set1(dy),
             vdz = L::set1(dz), vdq = L::set1(dq), one = L::set1(1.0f), zero = L::zero();
  for (int i = i0; i <= i1; i += L::kLanes) {
    const L::V ddx = L::sub(vpx, L::load(nodeX + i));
    const L::V d2 = L::add(L::mul(ddx, ddx), va);
    const L::V t = L::max(L::sub(one, L::mul(d2, vinv)), zero);
    const L::V w = L::mul(L::mul(t, t), t);
    L::store(s + i, L::add(L::load(s + i), w));
    L::store(ax + i, L::add(L::load(ax + i), L::mul(w, ddx)));
    L::store(ay + i, L::add(L::load(ay + i), L::mul(w, vdy)));
    L::store(az + i, L::add(L::load(az + i), L::mul(w, vdz)));
    L::store(ae + i, L::add(L::load(ae + i), L::mul(w, vdq)));
  }
}
