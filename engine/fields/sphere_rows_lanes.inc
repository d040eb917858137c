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
  scatter::SphereBounds b;
  if (!scatter::sphere_bounds(n, px, py, pz, Rn, b)) return;
  constexpr int W = L::kLanes;
  static_assert(W <= scatter::kRowBlockPad);
  alignas(64) float A[W], DY[W], LO[W], HI[W];
  const L::V vpy = L::set1(py), vux = L::set1(b.ux), vR2 = L::set1(R2),
                      vinv = L::set1(n.inv_dx), one = L::set1(1.0f), zero = L::zero(),
                      vhi = L::set1(float(n.nx - 1));
  for (int64_t k = b.k0; k <= b.k1; ++k) {
    float dz, dz2;
    int64_t jj0, jj1;
    if (!scatter::sphere_slab(n, b, pz, R2, k, dz, dz2, jj0, jj1)) continue;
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

