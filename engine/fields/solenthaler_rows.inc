// SSP07 row kernel, included once per lane type L (simd_lanes.h) by solenthaler.cpp.
// acc[0..12] point at one node row of S, Dx, Dy, Dz, Gx, Gy, Gz, Mxx, Mxy, Mxz, Myy, Myz, Mzz.
// With d = x_j − x, t = max(0, 1 − |d|²/R²): k = t³, ∇k = g·d with g = 6t²/R²; we add
// S += k, D += k·d, G += g·d, M += g·d⊗d. Outside the support t = 0 and every term is +0.
inline void ssp_row(float* const* acc, const float* __restrict nodeX, int i0, int i1, float px,
                    float dy, float dz, float a, float invR2, float sixInvR2) {
  const L::V vpx = L::set1(px), vdy = L::set1(dy), vdz = L::set1(dz), va = L::set1(a);
  const L::V vinv = L::set1(invR2), v6 = L::set1(sixInvR2), one = L::set1(1.0f);
  const L::V zero = L::zero();
  float* __restrict S = acc[0];
  float* __restrict Dx = acc[1];
  float* __restrict Dy = acc[2];
  float* __restrict Dz = acc[3];
  float* __restrict Gx = acc[4];
  float* __restrict Gy = acc[5];
  float* __restrict Gz = acc[6];
  float* __restrict Mxx = acc[7];
  float* __restrict Mxy = acc[8];
  float* __restrict Mxz = acc[9];
  float* __restrict Myy = acc[10];
  float* __restrict Myz = acc[11];
  float* __restrict Mzz = acc[12];
  for (int i = i0; i <= i1; i += L::kLanes) {
    const L::V ddx = L::sub(vpx, L::load(nodeX + i));
    const L::V d2 = L::add(L::mul(ddx, ddx), va);
    const L::V t = L::max(L::sub(one, L::mul(d2, vinv)), zero);
    const L::V t2 = L::mul(t, t);
    const L::V w = L::mul(t2, t);
    const L::V g = L::mul(t2, v6);
    const L::V gx = L::mul(g, ddx), gy = L::mul(g, vdy), gz = L::mul(g, vdz);
    L::store(S + i, L::add(L::load(S + i), w));
    L::store(Dx + i, L::add(L::load(Dx + i), L::mul(w, ddx)));
    L::store(Dy + i, L::add(L::load(Dy + i), L::mul(w, vdy)));
    L::store(Dz + i, L::add(L::load(Dz + i), L::mul(w, vdz)));
    L::store(Gx + i, L::add(L::load(Gx + i), gx));
    L::store(Gy + i, L::add(L::load(Gy + i), gy));
    L::store(Gz + i, L::add(L::load(Gz + i), gz));
    L::store(Mxx + i, L::add(L::load(Mxx + i), L::mul(gx, ddx)));
    L::store(Mxy + i, L::add(L::load(Mxy + i), L::mul(gx, vdy)));
    L::store(Mxz + i, L::add(L::load(Mxz + i), L::mul(gx, vdz)));
    L::store(Myy + i, L::add(L::load(Myy + i), L::mul(gy, vdy)));
    L::store(Myz + i, L::add(L::load(Myz + i), L::mul(gy, vdz)));
    L::store(Mzz + i, L::add(L::load(Mzz + i), L::mul(gz, vdz)));
  }
}

// The node finish of one row, in float, kLanes nodes per step over [0, n) (the padded row has
// room for the last step): from the 13 sums to φ = min(|D|/S − r·f(EVmax), far), far where
// S = 0. EVmax = largest eigenvalue of sym(J) by the trigonometric formula, with
// cos(acos(ρ)/3) = H(s), s = √((1 + ρ)/2), H(s) = cos((2/3)·acos s) evaluated as a degree-8
// polynomial (Chebyshev fit on [0, 1], max error 1e-7 in float). f = 1 − u³ with
// u = clamp((EVmax − t_low)/(t_high − t_low), 0, 1), which equals γ³ − 3γ² + 3γ clamped.
inline void ssp_finish_row(const float* const* acc, float* __restrict out, int n, float r,
                           float far, float tLow, float invSpan) {
  const L::V one = L::set1(1.0f), half = L::set1(0.5f), zero = L::zero();
  const L::V third = L::set1(1.0f / 3.0f), sixth = L::set1(1.0f / 6.0f), two = L::set1(2.0f);
  const L::V tiny = L::set1(1e-30f), vr = L::set1(r), vfar = L::set1(far);
  const L::V vtl = L::set1(tLow), vinvspan = L::set1(invSpan), minus1 = L::set1(-1.0f);
  static constexpr float kH[9] = {5.000000000e-01f,  5.773496628e-01f,  -1.110944897e-01f,
                                  5.327935144e-02f,  -3.192541376e-02f, 1.960032061e-02f,
                                  -1.023750845e-02f, 3.654119559e-03f,  -6.260453374e-04f};
  for (int i = 0; i < n; i += L::kLanes) {
    const L::V S = L::load(acc[0] + i);
    const L::V inv = L::div(one, L::max(S, tiny));
    const L::V xb = L::mul(L::load(acc[1] + i), inv), yb = L::mul(L::load(acc[2] + i), inv),
               zb = L::mul(L::load(acc[3] + i), inv);
    const L::V gx = L::mul(L::load(acc[4] + i), inv), gy = L::mul(L::load(acc[5] + i), inv),
               gz = L::mul(L::load(acc[6] + i), inv);
    // sym(J) = M/S − ((D/S)(G/S)ᵀ + (G/S)(D/S)ᵀ)/2.
    const L::V sxx = L::sub(L::mul(L::load(acc[7] + i), inv), L::mul(xb, gx));
    const L::V syy = L::sub(L::mul(L::load(acc[10] + i), inv), L::mul(yb, gy));
    const L::V szz = L::sub(L::mul(L::load(acc[12] + i), inv), L::mul(zb, gz));
    const L::V sxy = L::sub(L::mul(L::load(acc[8] + i), inv),
                            L::mul(half, L::add(L::mul(xb, gy), L::mul(yb, gx))));
    const L::V sxz = L::sub(L::mul(L::load(acc[9] + i), inv),
                            L::mul(half, L::add(L::mul(xb, gz), L::mul(zb, gx))));
    const L::V syz = L::sub(L::mul(L::load(acc[11] + i), inv),
                            L::mul(half, L::add(L::mul(yb, gz), L::mul(zb, gy))));
    const L::V q = L::mul(L::add(L::add(sxx, syy), szz), third);
    const L::V axx = L::sub(sxx, q), ayy = L::sub(syy, q), azz = L::sub(szz, q);
    const L::V p1 = L::add(L::add(L::mul(sxy, sxy), L::mul(sxz, sxz)), L::mul(syz, syz));
    const L::V p2 = L::add(L::add(L::add(L::mul(axx, axx), L::mul(ayy, ayy)), L::mul(azz, azz)),
                           L::mul(two, p1));
    const L::V p = L::sqrt(L::mul(p2, sixth));
    const L::V ip = L::div(one, L::max(p, tiny));
    const L::V bxx = L::mul(axx, ip), byy = L::mul(ayy, ip), bzz = L::mul(azz, ip);
    const L::V bxy = L::mul(sxy, ip), bxz = L::mul(sxz, ip), byz = L::mul(syz, ip);
    const L::V det = L::add(
        L::sub(L::mul(bxx, L::sub(L::mul(byy, bzz), L::mul(byz, byz))),
               L::mul(bxy, L::sub(L::mul(bxy, bzz), L::mul(byz, bxz)))),
        L::mul(bxz, L::sub(L::mul(bxy, byz), L::mul(byy, bxz))));
    const L::V rho = L::min(L::max(L::mul(det, half), minus1), one);
    const L::V s = L::sqrt(L::mul(L::add(one, rho), half));
    L::V h = L::set1(kH[8]);
    for (int k = 7; k >= 0; --k) h = L::add(L::mul(h, s), L::set1(kH[k]));
    const L::V ev = L::add(q, L::mul(L::mul(two, p), h));
    const L::V u = L::min(L::max(L::mul(L::sub(ev, vtl), vinvspan), zero), one);
    const L::V f = L::sub(one, L::mul(L::mul(u, u), u));
    const L::V len = L::sqrt(L::add(L::add(L::mul(xb, xb), L::mul(yb, yb)), L::mul(zb, zb)));
    const L::V v = L::min(L::sub(len, L::mul(vr, f)), vfar);
    L::store(out + i, L::select_le(S, zero, vfar, v));
  }
}

// The row-major evaluation (solenthaler.cpp, evaluate_rows): the sums of one node row from the
// list of particles that touch the row (ascending particle index, each with its padded node
// range [i0, i1] and dy, dz, a as the scatter computes them), kLanes nodes at a time: each
// block's 13 sums live in registers while every particle touching the block is added in list
// order, then are stored once into out[0..12] (a row buffer of 13 rows). A node receives the
// same float operations in the same order as from ssp_row (lanes of a block outside a
// particle's [i0, i1] lie beyond its support plus one node, where t = +0 and every term is ±0,
// which leaves a sum unchanged), so the sums are bit-identical to the scatter's.
inline void ssp_row_blocks(const SspEntry* entries, size_t count, int n, const float* nodeX,
                           float* const* out, float invR2, float sixInvR2, SspRowScratch& sc) {
  const int nblocks = (n + L::kLanes - 1) / L::kLanes;
  // Each block's entries, ascending (entries are visited in order; block b's list holds at
  // most `count` of them, at list[b·count, …)).
  std::vector<uint32_t>& fill = sc.block_start;
  std::vector<uint32_t>& list = sc.list;
  fill.assign(size_t(nblocks), 0);
  if (list.size() < size_t(nblocks) * count) list.resize(size_t(nblocks) * count);
  for (size_t e = 0; e < count; ++e) {
    const unsigned b0 = unsigned(entries[e].i0) / unsigned(L::kLanes),
                   b1 = unsigned(entries[e].i1) / unsigned(L::kLanes);
    for (unsigned b = b0; b <= b1; ++b) list[b * count + fill[b]++] = uint32_t(e);
  }
  const L::V vinv = L::set1(invR2), v6 = L::set1(sixInvR2), one = L::set1(1.0f);
  const L::V zero = L::zero();
  for (int b = 0; b < nblocks; ++b) {
    const int i = b * L::kLanes;
    const L::V X = L::load(nodeX + i);
    L::V S = zero, Dx = zero, Dy = zero, Dz = zero, Gx = zero, Gy = zero, Gz = zero;
    L::V Mxx = zero, Mxy = zero, Mxz = zero, Myy = zero, Myz = zero, Mzz = zero;
    const uint32_t* bl = list.data() + size_t(b) * count;
    for (uint32_t t = 0; t < fill[size_t(b)]; ++t) {
      const SspEntry& en = entries[bl[t]];
      const L::V vdy = L::set1(en.dy), vdz = L::set1(en.dz);
      const L::V ddx = L::sub(L::set1(en.px), X);
      const L::V d2 = L::add(L::mul(ddx, ddx), L::set1(en.a));
      const L::V tt = L::max(L::sub(one, L::mul(d2, vinv)), zero);
      const L::V t2 = L::mul(tt, tt);
      const L::V w = L::mul(t2, tt);
      const L::V g = L::mul(t2, v6);
      const L::V gx = L::mul(g, ddx), gy = L::mul(g, vdy), gz = L::mul(g, vdz);
      S = L::add(S, w);
      Dx = L::add(Dx, L::mul(w, ddx));
      Dy = L::add(Dy, L::mul(w, vdy));
      Dz = L::add(Dz, L::mul(w, vdz));
      Gx = L::add(Gx, gx);
      Gy = L::add(Gy, gy);
      Gz = L::add(Gz, gz);
      Mxx = L::add(Mxx, L::mul(gx, ddx));
      Mxy = L::add(Mxy, L::mul(gx, vdy));
      Mxz = L::add(Mxz, L::mul(gx, vdz));
      Myy = L::add(Myy, L::mul(gy, vdy));
      Myz = L::add(Myz, L::mul(gy, vdz));
      Mzz = L::add(Mzz, L::mul(gz, vdz));
    }
    L::store(out[0] + i, S);
    L::store(out[1] + i, Dx);
    L::store(out[2] + i, Dy);
    L::store(out[3] + i, Dz);
    L::store(out[4] + i, Gx);
    L::store(out[5] + i, Gy);
    L::store(out[6] + i, Gz);
    L::store(out[7] + i, Mxx);
    L::store(out[8] + i, Mxy);
    L::store(out[9] + i, Mxz);
    L::store(out[10] + i, Myy);
    L::store(out[11] + i, Myz);
    L::store(out[12] + i, Mzz);
  }
}
