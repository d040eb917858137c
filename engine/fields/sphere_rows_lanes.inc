// sphere_rows_lanes.inc — included by a field's row-kernel file (so once per lane type L,
// row_kernels.inc, compiled for L's target): scatter::for_each_sphere_row with the x ranges of
// L::kLanes rows at a time.
/// scatter::for_each_sphere_row with the x ranges of L::kLanes rows (j) at a time in L's lanes
/// (simd_lanes.h): the same float operations per row (dy, a, the half-width's sqrt, floor/ceil,
/// the clamps, exact on integer-valued floats), so the same rows and ranges in the same order.
template <class Row>
__attribute__((always_inline)) inline void for_each_sphere_row_lanes(const scatter::NodeAxes& n,
                                                                     float px, float py, float pz,
                                                                     float R2, float Rn,
                                                                     Row&& row) {
  const float ux = px * n.inv_dx - n.lo_n[0], uy = py * n.inv_dx - n.lo_n[1],
              uz = pz * n.inv_dx - n.lo_n[2];
  int64_t j0, j1, k0, k1;
  scatter::node_range(uz, Rn, n.nz, k0, k1);
  scatter::node_range(uy, Rn, n.ny, j0, j1);
  if (j0 > j1 || k0 > k1 || ux + Rn + 1 < 0 || ux - Rn - 1 > float(n.nx)) return;
  constexpr int W = L::kLanes;
  static_assert(W <= scatter::kRowBlockPad);
  alignas(64) float A[W], DY[W], LO[W], HI[W];
  const L::V vpy = L::set1(py), vux = L::set1(ux), vR2 = L::set1(R2),
                      vinv = L::set1(n.inv_dx), one = L::set1(1.0f), zero = L::zero(),
                      vhi = L::set1(float(n.nx - 1));
  for (int64_t k = k0; k <= k1; ++k) {
    const float dz = pz - n.z[size_t(k)];
    const float dz2 = dz * dz;
    if (!(dz2 < R2)) continue;
    int64_t jj0, jj1;
    scatter::node_range(uy, std::sqrt(std::max(0.0f, R2 - dz2)) * n.inv_dx, n.ny, jj0, jj1);
    const L::V vdz2 = L::set1(dz2);
    for (int64_t jb = jj0; jb <= jj1; jb += W) {
      const L::V dy = L::sub(vpy, L::load(n.y.data() + jb));
      const L::V a = L::add(L::mul(dy, dy), vdz2);
      // Rows with a ≥ R² are skipped below; max(·, 0) only keeps their lanes finite.
      const L::V hw = L::mul(L::sqrt(L::max(L::sub(vR2, a), zero)), vinv);
      L::store(A, a);
      L::store(DY, dy);
      L::store(LO, L::max(L::sub(L::floor(L::sub(vux, hw)), one), zero));
      L::store(HI, L::min(L::add(L::ceil(L::add(vux, hw)), one), vhi));
      const int m = int(std::min<int64_t>(W, jj1 - jb + 1));
      for (int l = 0; l < m; ++l) {
        if (!(A[l] < R2)) continue;
        const int64_t i0 = int64_t(LO[l]), i1 = int64_t(HI[l]);
        if (i0 > i1) continue;
        row(n.row_offset(jb + l, k), int(i0), int(i1), DY[l], dz, A[l]);
      }
    }
  }
}

