// eigen3.h — cyclic Jacobi eigen-decomposition of a symmetric 3×3 matrix (anisotropic kernels,
// Extended Marching Cubes' QEF). Deterministic: fixed sweep order and stopping rule, plain IEEE
// double operations, so equal input gives equal bits. Cost: at most 32 sweeps of 3 rotations.
#pragma once
#include <algorithm>
#include <cmath>

namespace surfstream {

// Cyclic Jacobi for a symmetric 3×3 matrix: eigenvalues ev (descending) and eigenvectors as the
// columns of V. Deterministic (fixed sweep order, fixed stopping rule).
inline void jacobi3(double A[3][3], double V[3][3], double ev[3]) {
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) V[a][b] = a == b ? 1.0 : 0.0;
  for (int sweep = 0; sweep < 32; ++sweep) {
    const double off = A[0][1] * A[0][1] + A[0][2] * A[0][2] + A[1][2] * A[1][2];
    const double diag = A[0][0] * A[0][0] + A[1][1] * A[1][1] + A[2][2] * A[2][2];
    if (!(off > 1e-30 * diag)) break;
    static constexpr int P[3] = {0, 0, 1}, Q[3] = {1, 2, 2};
    for (int r = 0; r < 3; ++r) {
      const int p = P[r], q = Q[r];
      if (A[p][q] == 0.0) continue;
      const double theta = (A[q][q] - A[p][p]) / (2.0 * A[p][q]);
      const double t = (theta >= 0 ? 1.0 : -1.0) / (std::abs(theta) + std::sqrt(theta * theta + 1.0));
      const double c = 1.0 / std::sqrt(t * t + 1.0), s = t * c;
      for (int k = 0; k < 3; ++k) {  // A ← A J (columns p, q)
        const double akp = A[k][p], akq = A[k][q];
        A[k][p] = c * akp - s * akq;
        A[k][q] = s * akp + c * akq;
      }
      for (int k = 0; k < 3; ++k) {  // A ← Jᵀ A (rows p, q)
        const double apk = A[p][k], aqk = A[q][k];
        A[p][k] = c * apk - s * aqk;
        A[q][k] = s * apk + c * aqk;
      }
      for (int k = 0; k < 3; ++k) {
        const double vkp = V[k][p], vkq = V[k][q];
        V[k][p] = c * vkp - s * vkq;
        V[k][q] = s * vkp + c * vkq;
      }
    }
  }
  int order[3] = {0, 1, 2};
  std::sort(order, order + 3, [&](int a, int b) {
    return A[a][a] > A[b][b] || (A[a][a] == A[b][b] && a < b);
  });
  double W[3][3];
  for (int k = 0; k < 3; ++k) {
    ev[k] = A[order[k]][order[k]];
    for (int a = 0; a < 3; ++a) W[a][k] = V[a][order[k]];
  }
  for (int a = 0; a < 3; ++a)
    for (int k = 0; k < 3; ++k) V[a][k] = W[a][k];
}

}  // namespace surfstream
