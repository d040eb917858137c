// ZB05 scatter, included once per lane type L (simd_lanes.h) by zhu_bridson.cpp: every particle,
// in the global order, adds k = max(0, 1 − d²/R²)³ to S and k·(x_j − x) to D at the nodes of its
// support rows (for_each_sphere_row_lanes, the row body inlined there; constants set once per
// scatter, px once per particle). Outside the support k is exactly 0 and the terms are +0.
#include "engine/fields/sphere_rows_lanes.inc"

inline void zb_scatter(float* __restrict S, float* __restrict Dx, float* __restrict Dy,
                       float* __restrict Dz, const scatter::NodeAxes& nodes,
                       const LatticeParticles& p, float R2, float Rn, float invR2) {
  const L::V vinv = L::set1(invR2), one = L::set1(1.0f), zero = L::zero();
  const float* __restrict nodeX = nodes.x.data();
  for (size_t q = 0; q < p.size(); ++q) {
    const float px = p.x[q], py = p.y[q], pz = p.z[q];
    const L::V vpx = L::set1(px);
    for_each_sphere_row_lanes(
        nodes, px, py, pz, R2, Rn, [&](size_t row, int i0, int i1, float dy, float dz, float a) {
          float* __restrict s = S + row;
          float* __restrict ax = Dx + row;
          float* __restrict ay = Dy + row;
          float* __restrict az = Dz + row;
          const L::V vdy = L::set1(dy), vdz = L::set1(dz), va = L::set1(a);
          for (int i = i0; i <= i1; i += L::kLanes) {
            const L::V ddx = L::sub(vpx, L::load(nodeX + i));
            const L::V d2 = L::add(L::mul(ddx, ddx), va);
            const L::V t = L::max(L::sub(one, L::mul(d2, vinv)), zero);
            const L::V w = L::mul(L::mul(t, t), t);
            L::store(s + i, L::add(L::load(s + i), w));
            L::store(ax + i, L::add(L::load(ax + i), L::mul(w, ddx)));
            L::store(ay + i, L::add(L::load(ay + i), L::mul(w, vdy)));
            L::store(az + i, L::add(L::load(az + i), L::mul(w, vdz)));
          }
        });
  }
}
