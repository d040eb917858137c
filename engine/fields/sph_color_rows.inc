// SPH colour scatter, included once per lane type L (simd_lanes.h) by sph_color.cpp: every active
// particle adds weight · P(q) to the nodes of its support rows, q = |x_j − x|/h_c, P the cubic
// spline (sph_kernel.h); for q ≥ 1 the clamped u = max(1 − q, 0) is 0 and the term is +0, so
// nodes outside the support are unchanged. The rows come from for_each_sphere_row_lanes; the
// row body is inlined there and the constants are set once per particle (not per row).
#include "engine/fields/sphere_rows_lanes.inc"

inline void sph_scatter(float* __restrict c, const scatter::NodeAxes& nodes,
                        const LatticeParticles& p, const std::vector<uint32_t>& active, float R2,
                        float Rn, float invH) {
  const L::V vinv = L::set1(invH), one = L::set1(1.0f), two = L::set1(2.0f),
             six = L::set1(6.0f), half = L::set1(0.5f), zero = L::zero();
  const float* __restrict nodeX = nodes.x.data();
  for (const uint32_t q : active) {
    const float px = p.x[q], py = p.y[q], pz = p.z[q];
    const L::V vpx = L::set1(px), vw = L::set1(p.quantities[q]);
    for_each_sphere_row_lanes(
        nodes, px, py, pz, R2, Rn,
        [&](size_t row, int i0, int i1, float, float, float a2) {
          float* __restrict cr = c + row;
          const L::V va = L::set1(a2);
          for (int i = i0; i <= i1; i += L::kLanes) {
            const L::V ddx = L::sub(vpx, L::load(nodeX + i));
            const L::V qv = L::mul(L::sqrt(L::add(L::mul(ddx, ddx), va)), vinv);
            const L::V inner = L::add(L::mul(L::mul(six, L::mul(qv, qv)), L::sub(qv, one)), one);
            const L::V u = L::max(L::sub(one, qv), zero);
            const L::V outer = L::mul(two, L::mul(L::mul(u, u), u));
            const L::V pv = L::select_le(qv, half, inner, outer);
            L::store(cr + i, L::add(L::load(cr + i), L::mul(vw, pv)));
          }
        });
  }
}
