// Anisotropic colour scatter, included once per lane type L (simd_lanes.h) by anisotropic.cpp,
// so the whole per-particle loop (row bounds and row kernel) is compiled per instruction set:
// no call per row, the per-particle lane constants set once. Every particle j, in the order
// given, adds a·P(|Q (x̄_j − x)|) to the nodes of its ellipsoid. With d = x̄_j − x (ddx varying
// along a row; dy, dz fixed), v = Q d = Q[:,0]·ddx + (c0, c1, c2), q = |v|, P the cubic spline
// with support 1 (Q = G/2). For q ≥ 1 the clamped 1 − q is 0 and the term is +0, so the lanes
// a row step covers beyond its range change nothing. Every node's value is the same sequence of
// correctly rounded float operations on either lane width, so both copies are bit-identical.
struct AnisoLanes {
  L::V cx, q0, q1, q2, w;  // centre x, Q[:,0], weight a
};

SURFSTREAM_ROW_STEP void aniso_row(float* __restrict c, const float* __restrict nodeX, int i0,
                                   int i1, const AnisoLanes& k, float c0, float c1, float c2) {
  const L::V vc0 = L::set1(c0), vc1 = L::set1(c1), vc2 = L::set1(c2);
  const L::V one = L::set1(1.0f), two = L::set1(2.0f), six = L::set1(6.0f), half = L::set1(0.5f);
  const L::V zero = L::zero();
  for (int i = i0; i <= i1; i += L::kLanes) {
    const L::V ddx = L::sub(k.cx, L::load(nodeX + i));
    const L::V v0 = L::add(L::mul(k.q0, ddx), vc0);
    const L::V v1 = L::add(L::mul(k.q1, ddx), vc1);
    const L::V v2 = L::add(L::mul(k.q2, ddx), vc2);
    const L::V q = L::sqrt(L::add(L::add(L::mul(v0, v0), L::mul(v1, v1)), L::mul(v2, v2)));
    const L::V inner = L::add(L::mul(L::mul(six, L::mul(q, q)), L::sub(q, one)), one);
    const L::V u = L::max(L::sub(one, q), zero);
    const L::V outer = L::mul(two, L::mul(L::mul(u, u), u));
    const L::V p = L::select_le(q, half, inner, outer);
    L::store(c + i, L::add(L::load(c + i), L::mul(k.w, p)));
  }
}

// Scatters the gathered particles p (kernel records, in the global order) into the padded node
// accumulator c of the box with axes `nodes`. A particle whose ellipsoid misses the box is
// skipped by the range tests: it would add exactly +0.
inline void aniso_scatter(const scatter::NodeAxes& nodes, const LatticeParticles& p, float* c) {
  for (size_t j = 0; j < p.size(); ++j) {
    KernelRec rec;
    std::memcpy(&rec, p.quantities.data() + j * kKernelChannels, sizeof rec);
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
    for (int64_t k = k0; k <= k1; ++k) {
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
      for (int64_t jj = ja; jj <= jb; ++jj) {
        const float dy = cy - nodes.y[size_t(jj)];
        const float c0 = Q[1] * dy + qz0, c1 = Q[4] * dy + qz1, c2 = Q[7] * dy + qz2;
        const float B = Q[0] * c0 + Q[3] * c1 + Q[6] * c2;
        const float C = c0 * c0 + c1 * c1 + c2 * c2;
        const float disc = B * B - A * (C - 1.0f);
        if (!(disc > 0.0f)) continue;
        // Nodes X with ddx = cx − X in [(−B − √disc)/A, (−B + √disc)/A].
        int64_t i0, i1;
        scatter::node_range((cx + B * invA) * nodes.inv_dx - nodes.lo_n[0],
                            std::sqrt(disc) * invA * nodes.inv_dx, nodes.nx, i0, i1);
        if (i0 > i1) continue;
        aniso_row(c + nodes.row_offset(jj, k), nodes.x.data(), int(i0), int(i1), lanes, c0, c1,
                  c2);
      }
    }
  }
}
