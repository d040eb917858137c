// Anisotropic colour scatter, included once per lane type L (simd_lanes.h) by anisotropic.cpp,
// so the whole per-particle loop (row bounds and row kernel) is compiled per instruction set:
// no call per row, the per-particle lane constants set once. Every particle j, in the order
// given, adds a·P(|Q (x̄_j − x)|) to the nodes of its ellipsoid. With d = x̄_j − x (ddx varying
// along a row; dy, dz fixed), v = Q d = Q[:,0]·ddx + (c0, c1, c2), q = |v|, P the cubic spline
// with support 1 (Q = G/2). For q ≥ 1 the clamped 1 − q is 0 and the term is +0, so the lanes
// a row step covers beyond its range change nothing (AVX-512 masks them off: the same sums).
// Every node's value is the same sequence of
// correctly rounded float operations on either lane width, so both copies are bit-identical.
struct AnisoLanes {
  L::V cx, q0, q1, q2, w;  // centre x, Q[:,0], weight a
};

// One step of a row: nodes [i, i + min(n, kLanes)) of the row starting at c[off], with the
// row's constants (c0, c1, c2) = Q[:,1]·dy + Q[:,2]·dz. Steps are collected per particle and
// evaluated in one loop without data-dependent branches (rows are short: one or two steps, so
// a loop per row spent most of its time on mispredicted exits and the sqrt latency of a single
// step); steps cover disjoint nodes, so their order changes no sum.
struct AnisoStep {
  int32_t off, i, n;
  float c0, c1, c2;
};

SURFSTREAM_ROW_STEP void aniso_steps(float* __restrict c, const float* __restrict nodeX,
                                     const AnisoStep* __restrict st, size_t count,
                                     const AnisoLanes& k) {
  const L::V one = L::set1(1.0f), two = L::set1(2.0f), six = L::set1(6.0f), half = L::set1(0.5f);
  const L::V zero = L::zero();
  for (size_t t = 0; t < count; ++t) {
    const AnisoStep& s = st[t];
    const typename L::M m = L::tail(s.n);
    const L::V ddx = L::sub(k.cx, L::load_m(nodeX + s.i, m));
    const L::V v0 = L::add(L::mul(k.q0, ddx), L::set1(s.c0));
    const L::V v1 = L::add(L::mul(k.q1, ddx), L::set1(s.c1));
    const L::V v2 = L::add(L::mul(k.q2, ddx), L::set1(s.c2));
    const L::V q = L::sqrt(L::add(L::add(L::mul(v0, v0), L::mul(v1, v1)), L::mul(v2, v2)));
    const L::V inner = L::add(L::mul(L::mul(six, L::mul(q, q)), L::sub(q, one)), one);
    const L::V u = L::max(L::sub(one, q), zero);
    const L::V outer = L::mul(two, L::mul(L::mul(u, u), u));
    const L::V p = L::select_le(q, half, inner, outer);
    float* at = c + s.off + s.i;
    L::store_m(at, m, L::add(L::load_m(at, m), L::mul(k.w, p)));
  }
}

// Scatters the gathered particles p (kernel records, in the global order) into the padded node
// accumulator c of the box with axes `nodes`. A particle whose ellipsoid misses the box is
// skipped by the range tests: it would add exactly +0.
inline void aniso_scatter(const scatter::NodeAxes& nodes, const LatticeParticles& p, float* c) {
  // Room for the steps of one z plane (every row, each at most sx / kLanes + 1 steps, plus the
  // unconditional second step) on top of the flush threshold.
  constexpr size_t kFlush = 64;
  const size_t plane_max = size_t(nodes.ny) * size_t(nodes.sx / L::kLanes + 3);
  std::vector<AnisoStep> steps(kFlush + plane_max);
  AnisoStep* st = steps.data();
  for (size_t j = 0; j < p.size(); ++j) {
    const KernelRec rec = load_rec(p.quantities.data() + j * kKernelChannels);
    const KernelRec* r = &rec;
    const float* Q = r->Q;
    const float cx = r->cx, cy = r->cy, cz = r->cz;
    const float ux = cx * nodes.inv_dx - nodes.lo_n[0];
    const float uy = cy * nodes.inv_dx - nodes.lo_n[1];
    const float uz = cz * nodes.inv_dx - nodes.lo_n[2];
    int64_t k0, k1, j0, j1;
    scatter::node_range(uz, r->e[2], nodes.nz, k0, k1);
    scatter::node_range(uy, r->e[1], nodes.ny, j0, j1);
    if (k0 > k1 || j0 > j1 || ux + r->e[0] + 1 < 0 || ux - r->e[0] - 1 > float(nodes.nx)) continue;
    const float A = Q[0] * Q[0] + Q[3] * Q[3] + Q[6] * Q[6];  // |Q[:,0]|²
    const float invA = 1.0f / A;
    const AnisoLanes lanes{L::set1(cx), L::set1(Q[0]), L::set1(Q[3]), L::set1(Q[6]),
                           L::set1(r->weight)};
    // The ellipsoid's shadow on the (y, z) plane, (dy, dz) S (dy, dz)ᵀ ≤ 1 with S the Schur
    // complement of M = QᵀQ: per z row only the y rows inside it (grown by 0.1 %, padded by a
    // node) can have disc > 0. Rows outside would add nothing, so this only saves work.
    double M[3][3];
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b)
        M[a][b] = double(Q[a]) * Q[b] + double(Q[3 + a]) * Q[3 + b] + double(Q[6 + a]) * Q[6 + b];
    const double Syy = M[1][1] - M[0][1] * M[0][1] / M[0][0];
    const double Syz = M[1][2] - M[0][1] * M[0][2] / M[0][0];
    const double Szz = M[2][2] - M[0][2] * M[0][2] / M[0][0];
    const bool shadow = Syy > 0.0 && std::isfinite(Syy) && std::isfinite(Syz) && std::isfinite(Szz);
    size_t ns = 0;
    for (int64_t k = k0; k <= k1; ++k) {
      if (ns >= kFlush) {
        aniso_steps(c, nodes.x.data(), st, ns, lanes);
        ns = 0;
      }
      const float dz = cz - nodes.z[size_t(k)];
      int64_t ja = j0, jb = j1;
      if (shadow) {
        const double D = Syz * Syz * double(dz) * dz - Syy * (Szz * double(dz) * dz - 1.002);
        if (D < 0.0) continue;
        int64_t y0, y1;
        scatter::node_range(float((double(cy) + Syz * dz / Syy) * nodes.inv_dx - nodes.lo_n[1]),
                            float(std::sqrt(D) / Syy * nodes.inv_dx) * 1.001f, nodes.ny, y0, y1);
        ja = std::max(ja, y0);
        jb = std::min(jb, y1);
      }
      const float qz0 = Q[2] * dz, qz1 = Q[5] * dz, qz2 = Q[8] * dz;
      // Steps of kLanes from i0 over n nodes (none when n ≤ 0); the second is written
      // unconditionally (kept only when the row needs it), so the common one- and two-step
      // rows take no branch here.
      auto emit = [&](int64_t jj, int32_t i0, int32_t n, float c0, float c1, float c2) {
        const int32_t off = int32_t(nodes.row_offset(jj, k));
        st[ns] = {off, i0, n, c0, c1, c2};
        st[ns + 1] = {off, i0 + L::kLanes, n - L::kLanes, c0, c1, c2};
        const int32_t nsteps = (std::max<int32_t>(n, 0) + L::kLanes - 1) / L::kLanes;
        ns += size_t(std::min<int32_t>(nsteps, 2));
        for (int32_t t = 2; t < nsteps; ++t)
          st[ns++] = {off, i0 + t * L::kLanes, n - t * L::kLanes, c0, c1, c2};
      };
      auto scalar_row = [&](int64_t jj) {
        const float dy = cy - nodes.y[size_t(jj)];
        const float c0 = Q[1] * dy + qz0, c1 = Q[4] * dy + qz1, c2 = Q[7] * dy + qz2;
        const float B = Q[0] * c0 + Q[3] * c1 + Q[6] * c2;
        const float C = c0 * c0 + c1 * c1 + c2 * c2;
        const float disc = B * B - A * (C - 1.0f);
        if (!(disc > 0.0f)) return;
        // Nodes X with ddx = cx − X in [(−B − √disc)/A, (−B + √disc)/A].
        int64_t i0, i1;
        scatter::node_range((cx + B * invA) * nodes.inv_dx - nodes.lo_n[0],
                            std::sqrt(disc) * invA * nodes.inv_dx, nodes.nx, i0, i1);
        if (i0 > i1) return;
        emit(jj, int32_t(i0), int32_t(i1 - i0 + 1), c0, c1, c2);
      };
#ifdef SURFSTREAM_LANES_AVX512
      // The same row bounds, 16 rows at a time: the same float operations lane by lane, floor
      // and ceil exact, the integer conversion exact for |v| ≤ 2^30; a lane outside that (or
      // not finite) takes scalar_row, so every row gets scalar_row's range.
      for (int64_t jb0 = ja; jb0 <= jb; jb0 += 16) {
        const int cnt = int(std::min<int64_t>(16, jb - jb0 + 1));
        const __mmask16 m = L::tail(cnt);
        const __m512 dy = _mm512_sub_ps(_mm512_set1_ps(cy),
                                        _mm512_maskz_loadu_ps(m, nodes.y.data() + jb0));
        const __m512 c0 = _mm512_add_ps(_mm512_mul_ps(_mm512_set1_ps(Q[1]), dy), _mm512_set1_ps(qz0));
        const __m512 c1 = _mm512_add_ps(_mm512_mul_ps(_mm512_set1_ps(Q[4]), dy), _mm512_set1_ps(qz1));
        const __m512 c2 = _mm512_add_ps(_mm512_mul_ps(_mm512_set1_ps(Q[7]), dy), _mm512_set1_ps(qz2));
        const __m512 B = _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(_mm512_set1_ps(Q[0]), c0),
                                                     _mm512_mul_ps(_mm512_set1_ps(Q[3]), c1)),
                                       _mm512_mul_ps(_mm512_set1_ps(Q[6]), c2));
        const __m512 C = _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(c0, c0), _mm512_mul_ps(c1, c1)),
                                       _mm512_mul_ps(c2, c2));
        const __m512 disc = _mm512_sub_ps(
            _mm512_mul_ps(B, B),
            _mm512_mul_ps(_mm512_set1_ps(A), _mm512_sub_ps(C, _mm512_set1_ps(1.0f))));
        __mmask16 valid = _mm512_mask_cmp_ps_mask(m, disc, _mm512_setzero_ps(), _CMP_GT_OQ);
        if (!valid) continue;
        const __m512 vinvA = _mm512_set1_ps(invA), vinv = _mm512_set1_ps(nodes.inv_dx);
        const __m512 u = _mm512_sub_ps(
            _mm512_mul_ps(_mm512_add_ps(_mm512_set1_ps(cx), _mm512_mul_ps(B, vinvA)), vinv),
            _mm512_set1_ps(nodes.lo_n[0]));
        const __m512 hw = _mm512_mul_ps(
            _mm512_mul_ps(_mm512_sqrt_ps(_mm512_maskz_mov_ps(valid, disc)), vinvA), vinv);
        const __m512 lof = _mm512_roundscale_ps(_mm512_sub_ps(u, hw),
                                                _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
        const __m512 hif = _mm512_roundscale_ps(_mm512_add_ps(u, hw),
                                                _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC);
        const __m512 lim = _mm512_set1_ps(1073741824.0f);
        const __mmask16 ok = _mm512_cmp_ps_mask(_mm512_abs_ps(lof), lim, _CMP_LE_OQ) &
                             _mm512_cmp_ps_mask(_mm512_abs_ps(hif), lim, _CMP_LE_OQ);
        const __mmask16 weird = __mmask16(valid & ~ok);
        valid = __mmask16(valid & ok);
        const __m512i lo = _mm512_max_epi32(
            _mm512_sub_epi32(_mm512_cvttps_epi32(_mm512_maskz_mov_ps(valid, lof)),
                             _mm512_set1_epi32(1)),
            _mm512_setzero_si512());
        const __m512i hi = _mm512_min_epi32(
            _mm512_add_epi32(_mm512_cvttps_epi32(_mm512_maskz_mov_ps(valid, hif)),
                             _mm512_set1_epi32(1)),
            _mm512_set1_epi32(int32_t(nodes.nx - 1)));
        const __m512i n = _mm512_maskz_add_epi32(valid, _mm512_sub_epi32(hi, lo),
                                                 _mm512_set1_epi32(1));
        alignas(64) float f0[16], f1[16], f2[16];
        alignas(64) int32_t li[16], ni[16];
        _mm512_store_ps(f0, c0);
        _mm512_store_ps(f1, c1);
        _mm512_store_ps(f2, c2);
        _mm512_store_si512(li, lo);
        _mm512_store_si512(ni, n);
        for (int l = 0; l < cnt; ++l) emit(jb0 + l, li[l], ni[l], f0[l], f1[l], f2[l]);
        for (unsigned w = weird; w; w &= w - 1) scalar_row(jb0 + __builtin_ctz(w));
      }
#else
      for (int64_t jj = ja; jj <= jb; ++jj) scalar_row(jj);
#endif
    }
    aniso_steps(c, nodes.x.data(), st, ns, lanes);
  }
}
