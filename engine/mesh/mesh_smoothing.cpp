// Mesh smoothing and the quantization collapse rule. See mesh_smoothing.h.
// This work is based on:
//   G. Taubin, "A signal processing approach to fair surface design", SIGGRAPH 1995.
//   F. Löschner, T. Böttcher, S. R. Jeske, J. Bender, "Weighted Laplacian smoothing for surface
//   reconstruction of particle-based fluids", VMV 2023 (splashsurf's weighted smoothing).
#include "engine/mesh/mesh_smoothing.h"

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <string>
#if defined(__x86_64__)
#include <immintrin.h>
#elif defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "engine/mesh/vertex_adjacency.h"

namespace surfstream {

bool needs_mesh_pass(const MeshSmoothingSettings& s) {
  return s.iterations > 0 || s.area_normals || s.normal_smoothing > 0;
}

bool uses_neighbor_counts(const MeshSmoothingSettings& s) {
  return s.iterations > 0 && (s.method == MeshSmoothingMethod::weighted ||
                              s.method == MeshSmoothingMethod::chebyshev);
}

int64_t exact_position_rings(const MeshSmoothingSettings& s) {
  return s.area_normals ? std::max(0, s.normal_smoothing) + 1 : 0;
}

int64_t collapse_margin_cells(const MeshSmoothingSettings& s) {
  return int64_t(std::ceil(2.0 * s.max_displacement_cells)) + 1 + exact_position_rings(s);
}

int64_t mesh_ring_cells(const MeshSmoothingSettings& s) {
  if (!needs_mesh_pass(s)) return 0;
  const int64_t k = std::max(0, s.normal_smoothing);
  if (s.iterations <= 0) return std::max(exact_position_rings(s), k) + 1;
  return std::max(int64_t(s.iterations) + collapse_margin_cells(s) + 1, k + 1);
}

int64_t mesh_ring_bricks(const MeshSmoothingSettings& s, int brick_cells) {
  const int64_t d = mesh_ring_cells(s);
  return (d + brick_cells - 1) / brick_cells;
}

bool coarse_fit_on(const MeshSmoothingSettings& s) {
  return s.iterations > 0 && s.coarse.on();
}

int64_t coarse_ring_cells(const MeshSmoothingSettings& s) {
  if (!coarse_fit_on(s)) return 0;
  return collapse_margin_cells(s) + s.iterations + 1 + coarse_fit_reach_cells(s.coarse);
}

int64_t mesh_pass_reach_bricks(const MeshSmoothingSettings& s, int brick_cells) {
  const int64_t c = (coarse_ring_cells(s) + brick_cells - 1) / brick_cells;
  return std::max(mesh_ring_bricks(s, brick_cells), c);
}

namespace {

/// SURFSTREAM_SIMD as the kernel picks read it: "sse" or "scalar" hold the kernels of this file
/// below AVX2 (and "scalar" below SSE2); anything else lets the CPU decide.
std::string simd_override() {
  const char* e = std::getenv("SURFSTREAM_SIMD");
  return e ? e : "";
}

/// Whether this file's AVX2 kernels run.
[[maybe_unused]] bool avx2_kernels() {
#if defined(__x86_64__)
  const std::string mode = simd_override();
  return mode != "sse" && mode != "scalar" && __builtin_cpu_supports("avx2");
#else
  return false;
#endif
}

// One particle's weights onto the binned vertices [b, e): for each, d² = (vertex − particle)²
// summed x, y, z, and w = 1 − d²/R² added to sum[q] when d² < R² and w > 0. The arrays hold
// three readable entries past the last vertex (the AVX2 form reads whole registers).
void count_run_scalar(uint32_t b, uint32_t e, const double* bx, const double* by,
                      const double* bz, const double* x, double r2, double* sum) {
  for (uint32_t q = b; q < e; ++q) {
    // Exactly the per-vertex form: vertex minus particle, d² summed x, y, z.
    const double dx = bx[q] - x[0], dy = by[q] - x[1], dz = bz[q] - x[2];
    const double d2 = dx * dx + dy * dy + dz * dz;
    // d² < R² is necessary for w > 0 (the quotient of d² ≥ R² is ≥ 1).
    if (!(d2 < r2)) continue;
    const double w = 1.0 - d2 / r2;
    if (w > 0) sum[q] += w;
  }
}

#if defined(__x86_64__)
#pragma GCC push_options
#pragma GCC target("avx2")
// Four vertices per step, branch-free: the same IEEE operations per lane as the scalar form
// (no FMA); a lane that adds nothing adds +0.0, which leaves a sum of non-negative terms
// unchanged bit for bit (it starts at +0.0). Lanes past e are masked off.
void count_run_avx2(uint32_t b, uint32_t e, const double* bx, const double* by,
                    const double* bz, const double* x, double r2, double* sum) {
  const __m256d px = _mm256_set1_pd(x[0]), py = _mm256_set1_pd(x[1]), pz = _mm256_set1_pd(x[2]);
  const __m256d vr2 = _mm256_set1_pd(r2), one = _mm256_set1_pd(1.0), zero = _mm256_setzero_pd();
  const __m256i lane = _mm256_set_epi64x(3, 2, 1, 0);
  for (uint32_t q = b; q < e; q += 4) {
    const __m256d dx = _mm256_sub_pd(_mm256_loadu_pd(bx + q), px);
    const __m256d dy = _mm256_sub_pd(_mm256_loadu_pd(by + q), py);
    const __m256d dz = _mm256_sub_pd(_mm256_loadu_pd(bz + q), pz);
    const __m256d d2 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
                                     _mm256_mul_pd(dz, dz));
    const __m256d w = _mm256_sub_pd(one, _mm256_div_pd(d2, vr2));
    const __m256i left = _mm256_set1_epi64x(int64_t(e - q));
    const __m256d in = _mm256_castsi256_pd(_mm256_cmpgt_epi64(left, lane));
    const __m256d keep = _mm256_and_pd(
        in, _mm256_and_pd(_mm256_cmp_pd(d2, vr2, _CMP_LT_OQ), _mm256_cmp_pd(w, zero, _CMP_GT_OQ)));
    if (_mm256_movemask_pd(keep) == 0) continue;
    _mm256_storeu_pd(sum + q, _mm256_add_pd(_mm256_loadu_pd(sum + q), _mm256_and_pd(keep, w)));
  }
}
#pragma GCC pop_options
#endif

using CountRun = void (*)(uint32_t, uint32_t, const double*, const double*, const double*,
                          const double*, double, double*);
CountRun pick_count_run() {
#if defined(__x86_64__)
  if (avx2_kernels()) return count_run_avx2;
#endif
  return count_run_scalar;
}

}  // namespace

void weighted_neighbor_counts(const Lattice& lattice, const LatticeParticles& p, double radius,
                              std::span<const float> positions, std::vector<float>& out) {
  const size_t nv = positions.size() / 3, np = p.size();
  out.assign(nv, 0.0f);
  if (nv == 0 || np == 0) return;
  // Scatter from the particles onto binned vertices: the particles are visited in their given
  // (global) order and each adds its weight to the vertices within R, so every vertex sums its
  // hits in particle order without sorting them (the same float as a sorted per-vertex sum).
  // The vertices sit in dense bins over their own box, R/2 wide (widened while far sparser
  // than the vertices), in bin order (counting sort); a particle scans the rows of bins its
  // R-ball reaches, one contiguous run per row, skipping rows the ball misses. The bins only
  // find candidates, so the result does not depend on the binning.
  std::vector<double> vx(nv), vy(nv), vz(nv);
  double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (size_t v = 0; v < nv; ++v) {
    const double x = double(positions[3 * v]) - lattice.anchor[0];
    const double y = double(positions[3 * v + 1]) - lattice.anchor[1];
    const double z = double(positions[3 * v + 2]) - lattice.anchor[2];
    vx[v] = x;
    vy[v] = y;
    vz[v] = z;
    lo[0] = std::min(lo[0], x), hi[0] = std::max(hi[0], x);
    lo[1] = std::min(lo[1], y), hi[1] = std::max(hi[1], y);
    lo[2] = std::min(lo[2], z), hi[2] = std::max(hi[2], z);
  }
  double cs = 0.5 * radius;
  int64_t dim[3];
  auto cells = [&] {
    double total = 1.0;
    for (int a = 0; a < 3; ++a) {
      dim[a] = int64_t(std::floor((hi[a] - lo[a]) / cs)) + 1;
      total *= double(dim[a]);
    }
    return total;
  };
  while (cells() > 2.0 * double(nv) + 64.0) cs *= 1.5;
  const double inv_cs = 1.0 / cs;
  auto bin_of = [&](int a, double x) {
    const double f = std::floor((x - lo[a]) * inv_cs);
    return f < 0.0 ? int64_t(-1) : f >= double(dim[a]) ? dim[a] : int64_t(f);
  };
  std::vector<uint32_t> begin(size_t(dim[0] * dim[1] * dim[2]) + 1, 0), bin(nv);
  const std::vector<double>* vc[3] = {&vx, &vy, &vz};
  for (size_t v = 0; v < nv; ++v) {
    int64_t b[3];
    for (int a = 0; a < 3; ++a)
      b[a] = std::clamp<int64_t>(bin_of(a, (*vc[a])[v]), 0, dim[a] - 1);
    bin[v] = uint32_t((b[2] * dim[1] + b[1]) * dim[0] + b[0]);
    ++begin[bin[v] + 1];
  }
  for (size_t b = 1; b < begin.size(); ++b) begin[b] += begin[b - 1];
  std::vector<uint32_t> index(nv);
  // Three entries of padding (count_run_avx2 reads whole registers; they are never summed).
  std::vector<double> bx(nv + 3, 0.0), by(nv + 3, 0.0), bz(nv + 3, 0.0), sum(nv + 3, 0.0);
  {
    std::vector<uint32_t> fill(begin.begin(), begin.end() - 1);
    for (size_t v = 0; v < nv; ++v) {
      const uint32_t at = fill[bin[v]]++;
      index[at] = uint32_t(v);
      bx[at] = vx[v];
      by[at] = vy[v];
      bz[at] = vz[v];
    }
  }
  vx = {};
  vy = {};
  vz = {};
  bin = {};
  const double r2 = radius * radius;
  // The ball's bin range per axis, widened by a hair so that rounding never drops a vertex
  // whose coordinate differs from the particle's by less than R.
  const double reach = radius * (1.0 + 1e-9) + 1e-12;
  static const CountRun run = pick_count_run();
  constexpr int64_t kMaxSpan = 8;  // bins per axis a query spans at cs = R/2 (5); wider: no pruning
  for (size_t i = 0; i < np; ++i) {
    const double x[3] = {double(p.x[i]), double(p.y[i]), double(p.z[i])};
    int64_t b0[3], b1[3];
    bool outside = false;
    for (int a = 0; a < 3; ++a) {
      b0[a] = std::max<int64_t>(bin_of(a, x[a] - reach), 0);
      b1[a] = std::min<int64_t>(bin_of(a, x[a] + reach), dim[a] - 1);
      outside |= b0[a] > b1[a];
    }
    if (outside) continue;
    // Squared distance from x to each bin slab along y and z (0 inside it); slabs widened by a
    // hair so rounding never puts a binned vertex outside its slab.
    double g2[2][kMaxSpan];
    bool narrow = true;
    for (int a = 1; a < 3; ++a) {
      if (b1[a] - b0[a] + 1 > kMaxSpan) narrow = false;
      for (int64_t k = b0[a]; narrow && k <= b1[a]; ++k) {
        const double base = lo[a] + double(k) * cs, e = 1e-9 * (std::abs(base) + cs);
        const double l = base - e, h = base + cs + e;
        const double g = x[a] < l ? l - x[a] : x[a] > h ? x[a] - h : 0.0;
        g2[a - 1][k - b0[a]] = g * g;
      }
    }
    for (int64_t k = b0[2]; k <= b1[2]; ++k)
      for (int64_t j = b0[1]; j <= b1[1]; ++j) {
        if (narrow && !(g2[1][k - b0[2]] + g2[0][j - b0[1]] < r2)) continue;
        const size_t row = size_t((k * dim[1] + j) * dim[0]);
        run(begin[row + size_t(b0[0])], begin[row + size_t(b1[0]) + 1], bx.data(), by.data(),
            bz.data(), x, r2, sum.data());
      }
  }
  for (size_t q = 0; q < nv; ++q) out[index[q]] = float(sum[q]);
}

void stitch_mesh_parts(const MeshParts& parts, bool with_normals, bool with_counts, LocalMesh& out) {
  out.keys.clear();
  out.positions.clear();
  out.neighbor_counts.clear();
  out.normals.clear();
  out.triangles.clear();
  const std::vector<uint32_t>& begin = parts.begin;
  const size_t n_parts = begin.empty() ? 0 : begin.size() - 1;
  const size_t refs = parts.mesh.keys.size();
  const uint64_t* key = parts.mesh.keys.data();
  const float* pos = parts.mesh.positions.data();
  const float* nrm = parts.mesh.normals.data();
  const float* cnt = parts.counts.data();
  // Min-heap of the parts' heads by (key, part): equal keys leave in part order, so a key's
  // first reference is that of the first part holding it.
  std::vector<uint32_t> head(n_parts), heap;
  heap.reserve(n_parts);
  for (size_t p = 0; p < n_parts; ++p) {
    head[p] = begin[p];
    if (begin[p] < begin[p + 1]) heap.push_back(uint32_t(p));
  }
  auto before = [&](uint32_t a, uint32_t b) {
    const uint64_t ka = key[head[a]], kb = key[head[b]];
    return ka < kb || (ka == kb && a < b);
  };
  auto sift_down = [&](size_t i) {
    const size_t n = heap.size();
    const uint32_t x = heap[i];
    for (;;) {
      size_t c = 2 * i + 1;
      if (c >= n) break;
      if (c + 1 < n && before(heap[c + 1], heap[c])) ++c;
      if (!before(heap[c], x)) break;
      heap[i] = heap[c];
      i = c;
    }
    heap[i] = x;
  };
  for (size_t i = heap.size() / 2; i-- > 0;) sift_down(i);
  std::vector<uint32_t> remap(refs);
  out.keys.reserve(refs);
  out.positions.reserve(3 * refs);
  if (with_normals) out.normals.reserve(3 * refs);
  if (with_counts) out.neighbor_counts.reserve(refs);
  uint64_t last = 0;
  while (!heap.empty()) {
    const uint32_t p = heap[0];
    const uint32_t r = head[p];
    const uint64_t k = key[r];
    if (out.keys.empty() || k != last) {
      out.keys.push_back(k);
      last = k;
      out.positions.insert(out.positions.end(), pos + 3 * size_t(r), pos + 3 * size_t(r) + 3);
      if (with_normals)
        out.normals.insert(out.normals.end(), nrm + 3 * size_t(r), nrm + 3 * size_t(r) + 3);
      if (with_counts) out.neighbor_counts.push_back(cnt[r]);
    }
    remap[r] = uint32_t(out.keys.size() - 1);
    if (++head[p] == begin[p + 1]) {
      heap[0] = heap.back();
      heap.pop_back();
      if (heap.empty()) break;
    }
    sift_down(0);
  }
  // Renumbered into an array of the exact size (the parts' grew geometrically).
  const std::vector<uint32_t>& tris = parts.mesh.triangles;
  out.triangles.resize(tris.size());
  for (size_t i = 0; i < tris.size(); ++i) out.triangles[i] = remap[tris[i]];
}

namespace {

double smoothstep01(double x) { return x * x * (3.0 - 2.0 * x); }

// One Jacobi step over the first `count` compact vertices: nxt_i = (1 − w)·cur_i + w·(Σ cur_j)/d
// over the neighbour list nbr[first[i] .. first[i + 1]) (d entries, summed in list order), w =
// weight[i] or step_w; a vertex without neighbours is left as it is. Positions are three
// doubles per vertex (x, y, z), the buffers one double longer than the vertices need (a vector
// load of a vertex reads the next vertex's x, or that pad, into a lane whose result is never
// stored). Every variant does per coordinate the same IEEE double operations in the same order
// (no FMA), so they agree bit for bit.
constexpr size_t kStride = 3;

// Σ cur_j over the neighbour list nbr[b .. e), per coordinate in list order.
inline void ring_sum(const uint32_t* nbr, uint32_t b, uint32_t e, const double* cur, double* m) {
  m[0] = m[1] = m[2] = 0.0;
  for (uint32_t q = b; q < e; ++q) {
    const double* p = cur + kStride * size_t(nbr[q]);
    m[0] += p[0];
    m[1] += p[1];
    m[2] += p[2];
  }
}

void jacobi_step_scalar(size_t count, const uint32_t* first, const uint32_t* nbr,
                        const double* weight, double step_w, const double* cur, double* nxt) {
  for (size_t i = 0; i < count; ++i) {
    const uint32_t b = first[i], e = first[i + 1];
    if (b == e) continue;
    const double w = weight ? weight[i] : step_w;
    const double deg = double(e - b);
    double m[3];
    ring_sum(nbr, b, e, cur, m);
    for (int a = 0; a < 3; ++a) {
      const double mean = m[a] / deg;
      nxt[kStride * i + a] = (1.0 - w) * cur[kStride * i + a] + w * mean;
    }
  }
}

#if defined(__x86_64__)
#pragma GCC push_options
#pragma GCC target("avx2")
// x, y, z (and the next vertex's x, unused) in the four lanes of one register; x, y and z are
// stored (two stores: the fourth lane would overwrite the next vertex).
void jacobi_step_avx2(size_t count, const uint32_t* first, const uint32_t* nbr,
                      const double* weight, double step_w, const double* cur, double* nxt) {
  for (size_t i = 0; i < count; ++i) {
    const uint32_t b = first[i], e = first[i + 1];
    if (b == e) continue;
    const double w = weight ? weight[i] : step_w;
    __m256d sum = _mm256_setzero_pd();
    for (uint32_t q = b; q < e; ++q)
      sum = _mm256_add_pd(sum, _mm256_loadu_pd(cur + kStride * size_t(nbr[q])));
    const __m256d vd = _mm256_set1_pd(double(e - b)), keep = _mm256_set1_pd(1.0 - w),
                  vw = _mm256_set1_pd(w);
    const __m256d r = _mm256_add_pd(_mm256_mul_pd(keep, _mm256_loadu_pd(cur + kStride * i)),
                                    _mm256_mul_pd(vw, _mm256_div_pd(sum, vd)));
    _mm_storeu_pd(nxt + kStride * i, _mm256_castpd256_pd128(r));
    _mm_store_sd(nxt + kStride * i + 2, _mm256_extractf128_pd(r, 1));
  }
}
#pragma GCC pop_options
#endif

#if defined(__SSE2__)
// x, y in two lanes, z in a third.
void jacobi_step_sse2(size_t count, const uint32_t* first, const uint32_t* nbr,
                      const double* weight, double step_w, const double* cur, double* nxt) {
  for (size_t i = 0; i < count; ++i) {
    const uint32_t b = first[i], e = first[i + 1];
    if (b == e) continue;
    const double w = weight ? weight[i] : step_w;
    const double deg = double(e - b);
    __m128d sxy = _mm_setzero_pd(), sz = _mm_setzero_pd();
    for (uint32_t q = b; q < e; ++q) {
      const double* p = cur + kStride * size_t(nbr[q]);
      sxy = _mm_add_pd(sxy, _mm_loadu_pd(p));
      sz = _mm_add_sd(sz, _mm_load_sd(p + 2));
    }
    const __m128d vd = _mm_set1_pd(deg), keep = _mm_set1_pd(1.0 - w), vw = _mm_set1_pd(w);
    const double* c = cur + kStride * i;
    _mm_storeu_pd(nxt + kStride * i, _mm_add_pd(_mm_mul_pd(keep, _mm_loadu_pd(c)),
                                                _mm_mul_pd(vw, _mm_div_pd(sxy, vd))));
    _mm_store_sd(nxt + kStride * i + 2, _mm_add_sd(_mm_mul_sd(keep, _mm_load_sd(c + 2)),
                                                   _mm_mul_sd(vw, _mm_div_sd(sz, vd))));
  }
}
#endif

using JacobiStep = void (*)(size_t, const uint32_t*, const uint32_t*, const double*, double,
                            const double*, double*);
JacobiStep pick_jacobi_step() {
#if defined(__x86_64__)
  if (avx2_kernels()) return jacobi_step_avx2;
#endif
#if defined(__SSE2__)
  if (simd_override() != "scalar") return jacobi_step_sse2;
#endif
  return jacobi_step_scalar;
}

}  // namespace

void smooth_mesh(const LocalMesh& mesh, const MeshSmoothingSettings& s, double dx,
                 std::span<const uint8_t> target, std::vector<float>& out) {
  VertexLists nbr;
  if (s.iterations > 0) build_vertex_neighbours(mesh.keys.size(), mesh.triangles, nbr);
  MeshSmoothingWorkspace ws;
  smooth_mesh(mesh, nbr, s, dx, target, out, ws);
}

namespace {

// One Chebyshev semi-iteration step (docs/methods.md, constrained smoothing): over the first
// `count` compact vertices nxt = a·Z(cur) − b·prev with Z(y) = (k_c·y + 2·mean(1-ring))/(2 − k_c),
// the k-th step of the polynomial T_k(Z)/T_k(σ) (σ = Z at k = 0) of the umbrella operator
// K = I − mean(1-ring), scaled per vertex by weight (diag(w)·K, eigenvalues still in [0, 2]);
// per coordinate the same IEEE operations in the same order for every vertex (no FMA).
void chebyshev_step(size_t count, const uint32_t* first, const uint32_t* nbr, const double* weight,
                    double kc, double a, double b, const double* prev, const double* cur,
                    double* nxt) {
  const double zd = 2.0 - kc;
  for (size_t i = 0; i < count; ++i) {
    const uint32_t q0 = first[i], q1 = first[i + 1];
    const double* c = cur + kStride * i;
    double* o = nxt + kStride * i;
    if (q0 == q1) {
      for (int k = 0; k < 3; ++k) o[k] = c[k];
      continue;
    }
    const double deg = double(q1 - q0);
    double m[3];
    ring_sum(nbr, q0, q1, cur, m);
    const double w = weight ? weight[i] : 1.0;
    for (int k = 0; k < 3; ++k) {
      const double mean = c[k] + w * (m[k] / deg - c[k]);  // the operator diag(w)·K
      const double z = (kc * c[k] + 2.0 * mean) / zd;
      o[k] = a * z - b * prev[kStride * i + k];
    }
  }
}

}  // namespace

double chebyshev_cutoff(int degree) {
  // T_n(1 + ε) = 1/δ at ε ≈ (acosh(1/δ)/n)²/2: the band [k_c, 2] is damped to δ = kChebyshevDamping.
  const double g = std::acosh(1.0 / kChebyshevDamping) / double(std::max(degree, 1));
  return 0.5 * g * g;
}

namespace {
// Feature vertices (edge-key axis 3, sharp_features.h) keep their position so smoothing cannot
// round a crease away: their neighbour lists are emptied (a vertex without neighbours is left
// as it is by every step). A pure function of the keys: bricked == monolithic still holds.
void pin_feature_vertices(const LocalMesh& mesh, MeshSmoothingWorkspace& ws) {
  const std::vector<uint32_t>& order = ws.rings.order;
  const size_t moving = ws.first.size() - 1;
  bool any = false;
  for (size_t i = 0; i < moving && !any; ++i) any = edge_key_axis(mesh.keys[order[i]]) == 3;
  if (!any) return;
  uint32_t w = 0, b = ws.first[0];
  for (size_t i = 0; i < moving; ++i) {
    const uint32_t e = ws.first[i + 1];
    ws.first[i] = w;
    if (edge_key_axis(mesh.keys[order[i]]) != 3)
      for (uint32_t q = b; q < e; ++q) ws.nbr[w++] = ws.nbr[q];
    b = e;
  }
  ws.first[moving] = w;
  ws.nbr.resize(w);
}
}  // namespace

namespace {
// The N steps on the compact copy (ws.rings.order / ring_end, ws.first / ws.nbr renumbered),
// then the clamp into out.
void cone_jacobi(const LocalMesh& mesh, const MeshSmoothingSettings& s, double dx,
                 MeshSmoothingWorkspace& ws, std::vector<float>& out) {
  const int n_iter = s.iterations;
  const std::vector<uint32_t>& order = ws.rings.order;
  const std::vector<size_t>& ring_end = ws.rings.ring_end;
  const size_t reach = ring_end[size_t(n_iter)], moving = ring_end[size_t(n_iter - 1)];
  // Two buffers (Jacobi): step t reads the one step t − 1 wrote, for every vertex it reads
  // (within N − t + 1 rings, all written at step t − 1), so no copy-back is needed. Three
  // doubles per vertex and one pad (a 4-lane load of the last vertex): AVX2 loads x, y, z and
  // an unused lane, SSE2 x, y in two lanes and z in one; per lane the same IEEE operations in
  // the same order as the scalar form (SURFSTREAM_SIMD=sse or scalar picks those).
  ws.a.resize(kStride * reach + 1);
  double* cur = ws.a.data();
  // x: the raw positions, plus the coarse stage's offsets when given (coarse_fit.h).
  const double* off = ws.offsets && !ws.offsets->empty() ? ws.offsets->data() : nullptr;
  auto start = [&](double* dst, size_t count) {
    for (size_t i = 0; i < count; ++i)
      for (int c = 0; c < 3; ++c) {
        const size_t v = 3 * size_t(order[i]) + c;
        dst[kStride * i + c] = off ? double(mesh.positions[v]) + off[v] : mesh.positions[v];
      }
  };
  start(cur, reach);
  cur[kStride * reach] = 0.0;
  ws.b.assign(ws.a.begin(), ws.a.end());
  double* nxt = ws.b.data();
  ws.weight.clear();
  if (uses_neighbor_counts(s)) {
    ws.weight.resize(moving, 0.0);
    for (size_t i = 0; i < moving; ++i) {
      const size_t v = order[i];
      const double n = v < mesh.neighbor_counts.size() ? double(mesh.neighbor_counts[v]) : 0.0;
      ws.weight[i] =
          s.method == MeshSmoothingMethod::chebyshev
              ? smoothstep01(std::clamp((n - kChebyshevCountZero) / kChebyshevCountRamp, 0.0, 1.0))
              : s.lambda * smoothstep01(std::min(std::max(n, 0.0) / s.count_normalization, 1.0));
    }
  }
  static const JacobiStep step = pick_jacobi_step();
  const uint32_t* first = ws.first.data();
  const uint32_t* nbr = ws.nbr.data();
  const double* weight = ws.weight.empty() ? nullptr : ws.weight.data();
  // Constrained: every moving vertex's candidates from its raw position (constrained_smoothing.h).
  const bool envelope = ws.envelope && constrained_smoothing(s);
  if (envelope) {
    // With offsets the stepwise (non-Chebyshev) forms start from raw + offset projected into
    // the band (else a vertex the first step cannot bring in would fall back to a start
    // outside it): every vertex a step reads, so that a vertex's start does not depend on
    // whether it moves in this mesh.
    const bool pre = off && s.method != MeshSmoothingMethod::chebyshev;
    const size_t held = pre ? reach : moving;
    ws.raw.assign(cur, cur + kStride * held);
    if (off)  // the envelope's box and fall-back stay at the raw positions
      for (size_t i = 0; i < held; ++i)
        for (int c = 0; c < 3; ++c) ws.raw[kStride * i + c] = mesh.positions[3 * size_t(order[i]) + c];
    build_envelope_state(*ws.envelope, ws.raw, held, ws.envelope_state);
    if (pre) {
      project_into_envelope(*ws.envelope, ws.envelope_state, ws.raw, reach, ws.raw.data(), cur);
      std::copy(cur, cur + kStride * reach, nxt);
    }
  }
  if (s.method == MeshSmoothingMethod::chebyshev) {
    // Twiced Chebyshev low-pass q = 2p − p² = p(2x − p(x)): pass 1 (n1 = N/2 steps) gives
    // y = p(x); pass 2 (N − n1 steps) smooths 2x − y, its last step projected into the
    // envelope. A third buffer holds the recurrence's previous iterate.
    ws.c.assign(ws.a.begin(), ws.a.end());
    double* prev = ws.c.data();
    const int n1 = n_iter / 2;
    int t = 0;
    for (int pass = 0; pass < 2; ++pass) {
      const int deg = pass == 0 ? n1 : n_iter - n1;
      if (deg == 0) continue;
      if (pass == 1) {
        // 2x − y for the vertices pass 2 reads (within N − n1 rings; x = the raw copy in prev).
        const size_t count = ring_end[size_t(n_iter - t)];
        for (size_t i = 0; i < kStride * count; ++i) cur[i] = 2.0 * prev[i] - cur[i];
      }
      const double kc = chebyshev_cutoff(deg);
      const double sigma = (2.0 + kc) / (2.0 - kc);
      double c_prev = 1.0, c_cur = sigma;  // T_{k−1}(σ), T_k(σ)
      for (int k = 0; k < deg; ++k) {
        ++t;
        const size_t count = ring_end[size_t(n_iter - t)];
        // Step 1: y_1 = Z(y_0)/σ; then y_{k+1} = (2c_k/c_{k+1})·Z(y_k) − (c_{k−1}/c_{k+1})·y_{k−1}.
        double a, b;
        if (k == 0) {
          a = 1.0 / sigma;
          b = 0.0;
        } else {
          const double c_next = 2.0 * sigma * c_cur - c_prev;
          a = 2.0 * c_cur / c_next;
          b = c_prev / c_next;
          c_prev = c_cur;
          c_cur = c_next;
        }
        chebyshev_step(count, first, nbr, weight, kc, a, b, prev, cur, nxt);
        // The envelope projection only after the last step: projecting the iterates of the
        // recurrence (its momentum carries every correction on) left 1.5× the bumps.
        // A vertex the projection cannot bring in (its box) falls back to its raw position.
        if (envelope && t == n_iter)
          project_into_envelope(*ws.envelope, ws.envelope_state, ws.raw, count, ws.raw.data(),
                                nxt);
        // Rotate: prev ← cur, cur ← nxt (nxt's old contents, two steps back, are not read again).
        double* old_prev = prev;
        prev = cur;
        cur = nxt;
        nxt = old_prev;
      }
      if (pass == 0) {
        // Pass 2 needs x again: the compact raw copy (the positions of the mesh).
        start(prev, ring_end[size_t(n_iter - t)]);
      }
    }
  } else {
    for (int t = 1; t <= n_iter; ++t) {
      const size_t count = ring_end[size_t(n_iter - t)];
      const double step_w = s.method == MeshSmoothingMethod::taubin && t % 2 == 0 ? s.mu : s.lambda;
      step(count, first, nbr, weight, step_w, cur, nxt);
      if (envelope) project_into_envelope(*ws.envelope, ws.envelope_state, ws.raw, count, cur, nxt);
      std::swap(cur, nxt);
    }
  }
  ws.envelope_state = EnvelopeState();
  ws.raw = {};
  // Non-targets keep their raw positions (allocated only now: lower peak memory).
  out.assign(mesh.positions.begin(), mesh.positions.end());
  const double lim = s.max_displacement_cells * dx;
  for (size_t i = 0; i < ring_end[0]; ++i) {
    const size_t v = order[i];
    for (int a = 0; a < 3; ++a) {
      const double raw = mesh.positions[3 * v + a];
      out[3 * v + a] = float(std::clamp(cur[kStride * i + a], raw - lim, raw + lim));
    }
  }
}

}  // namespace

void smooth_mesh(const LocalMesh& mesh, VertexLists& adj, const MeshSmoothingSettings& s,
                 double dx, std::span<const uint8_t> target, std::vector<float>& out,
                 MeshSmoothingWorkspace& ws, bool release_adjacency) {
  const size_t nv = mesh.keys.size();
  const int n_iter = s.iterations;
  if (nv == 0 || n_iter <= 0) {
    out.assign(mesh.positions.begin(), mesh.positions.end());
    return;
  }
  // Breadth-first rings around the targets: step t updates only the vertices within N − t
  // rings, which is exactly what the targets' N-step results read; those read N rings.
  build_vertex_rings(adj, target, n_iter, ws.rings);
  const std::vector<uint32_t>& order = ws.rings.order;
  const std::vector<size_t>& ring_end = ws.rings.ring_end;
  // Work on a compact copy of those vertices, numbered in ring order (targets first), with
  // their neighbour lists renumbered (same order: ascending key) for the vertices that move.
  const size_t reach = ring_end[size_t(n_iter)], moving = ring_end[size_t(n_iter - 1)];
  std::vector<uint32_t>& cid = ws.local;
  cid.resize(nv);
  for (size_t i = 0; i < reach; ++i) cid[order[i]] = uint32_t(i);
  ws.first.resize(moving + 1);
  ws.nbr.clear();
  for (size_t i = 0; i < moving; ++i) {
    ws.first[i] = uint32_t(ws.nbr.size());
    const uint32_t v = order[i];
    for (uint32_t q = adj.begin(v); q < adj.end(v); ++q) ws.nbr.push_back(cid[adj.items[q]]);
  }
  ws.first[moving] = uint32_t(ws.nbr.size());
  pin_feature_vertices(mesh, ws);
  // The per-vertex maps of the whole local mesh are not needed any more (nor, when the caller
  // says so, its adjacency): free them before the position buffers exist.
  ws.local = {};
  ws.rings.dist = {};
  if (release_adjacency) adj = VertexLists();
  cone_jacobi(mesh, s, dx, ws, out);
}

void smooth_mesh_from_triangles(LocalMesh& mesh, const MeshSmoothingSettings& s, double dx,
                                std::span<const uint8_t> target, std::vector<float>& out,
                                MeshSmoothingWorkspace& ws, bool release_triangles) {
  const size_t nv = mesh.keys.size();
  const int n_iter = s.iterations;
  if (nv == 0 || n_iter <= 0) {
    out.assign(mesh.positions.begin(), mesh.positions.end());
    return;
  }
  // The triangles around every vertex (ascending), from which the 1-ring of a vertex is taken
  // only when the breadth-first search reaches it within N − 1 rings (the vertices that move);
  // the list is that of build_vertex_neighbours: distinct, ascending, without the vertex.
  build_vertex_triangles(nv, mesh.triangles, ws.incident);
  constexpr uint32_t kFar = UINT32_MAX;
  std::vector<uint32_t>& dist = ws.rings.dist;
  std::vector<uint32_t>& order = ws.rings.order;
  std::vector<size_t>& ring_end = ws.rings.ring_end;
  std::vector<uint32_t>& seen = ws.local;  // seen[u] == v + 1: u is in v's list already
  dist.assign(nv, kFar);
  seen.assign(nv, 0);
  order.clear();
  order.reserve(nv);
  ring_end.clear();
  for (size_t v = 0; v < nv; ++v)
    if (target.empty() || target[v]) {
      dist[v] = 0;
      order.push_back(uint32_t(v));
    }
  ring_end.push_back(order.size());
  ws.first.clear();
  ws.nbr.clear();
  // The lists hold about one entry per incident corner of the vertices that move (a manifold
  // vertex has as many neighbours as incident triangles, one more on a boundary): reserving
  // the corner count avoids the growth steps (up to three times the lists while one moves).
  ws.nbr.reserve(mesh.triangles.size());
  const uint32_t* tri = mesh.triangles.data();
  const uint32_t* inc_first = ws.incident.first.data();
  const uint32_t* inc = ws.incident.items.data();
  size_t head = 0;
  std::vector<uint32_t> fan;  // one vertex's corners (3 per incident triangle)
  for (int d = 0; d < n_iter; ++d) {
    const size_t end = order.size();
    for (; head < end; ++head) {
      const uint32_t v = order[head];
      const uint32_t stamp = v + 1;
      seen[v] = stamp;
      const size_t b = ws.nbr.size();
      ws.first.push_back(uint32_t(b));
      // The distinct corners of v's triangles but v: each corner is written, the end advanced
      // only for a first sight (no branch on the stamp, which a fan of triangles, every
      // neighbour seen twice, made unpredictable); then sorted ascending (a vertex has few).
      const uint32_t qb = inc_first[v], qe = inc_first[v + 1];
      if (fan.size() < 3 * size_t(qe - qb)) fan.resize(3 * size_t(qe - qb));
      uint32_t* f = fan.data();
      size_t n = 0;
      for (uint32_t q = qb; q < qe; ++q) {
        const uint32_t* c = tri + 3 * size_t(inc[q]);
        for (int k = 0; k < 3; ++k) {
          const uint32_t u = c[k];
          f[n] = u;
          n += seen[u] != stamp;
          seen[u] = stamp;
        }
      }
      for (size_t i = 1; i < n; ++i) {
        const uint32_t u = f[i];
        size_t at = i;
        for (; at > 0 && f[at - 1] > u; --at) f[at] = f[at - 1];
        f[at] = u;
      }
      ws.nbr.insert(ws.nbr.end(), f, f + n);
      for (size_t q = 0; q < n; ++q) {
        const uint32_t u = f[q];
        if (dist[u] == kFar) {
          dist[u] = uint32_t(d + 1);
          order.push_back(u);
        }
      }
    }
    ring_end.push_back(order.size());
  }
  ws.incident = VertexLists();
  if (release_triangles) std::vector<uint32_t>().swap(mesh.triangles);
  if (ws.nbr.capacity() > ws.nbr.size() + ws.nbr.size() / 4) ws.nbr.shrink_to_fit();
  // Renumber the lists to the compact (ring-order) numbering.
  const size_t reach = ring_end[size_t(n_iter)];
  ws.first.push_back(uint32_t(ws.nbr.size()));
  pin_feature_vertices(mesh, ws);
  std::vector<uint32_t>& cid = seen;
  for (size_t i = 0; i < reach; ++i) cid[order[i]] = uint32_t(i);
  for (uint32_t& u : ws.nbr) u = cid[u];
  ws.local = {};
  ws.rings.dist = {};
  cone_jacobi(mesh, s, dx, ws, out);
}

int32_t draco_quantize(const Quantization& q, int axis, float x) {
  const float inverse_delta = float((uint32_t(1) << q.bits) - 1) / q.range;
  float val = x - q.origin[axis];
  val *= inverse_delta;
  return int32_t(std::floor(val + 0.5f));
}

namespace {

// Open-addressing map from a quantized grid point (three int32) to a vertex index
// (power-of-two capacity, linear probing). A slot holds only a vertex index; its key is that
// vertex's grid point in `points` (one per vertex). Only lookups and first-writer inserts, so the
// result never depends on the table's layout.
class GridPointMap {
 public:
  using Q = std::array<int32_t, 3>;
  static constexpr uint32_t kSeveral = 0x80000000u;  ///< flag: more vertices share the point
  void reset(size_t entries, const std::vector<Q>& points, std::vector<uint32_t>& values) {
    size_t cap = 16;
    while (cap < 2 * entries) cap *= 2;
    values.assign(cap, kEmpty);
    points_ = points.data();
    values_ = values.data();
    mask_ = cap - 1;
  }
  /// The slot of key k (found or empty).
  size_t slot(const Q& k) const {
    uint64_t x = uint64_t(uint32_t(k[0])) * 0x9E3779B97F4A7C15ull;
    x ^= uint64_t(uint32_t(k[1])) * 0xC2B2AE3D27D4EB4Full;
    x ^= uint64_t(uint32_t(k[2])) * 0x165667B19E3779F9ull;
    size_t h = size_t(x ^ (x >> 29)) & mask_;
    while (values_[h] != kEmpty) {
      const Q& o = points_[values_[h] & ~kSeveral];
      if (o[0] == k[0] && o[1] == k[1] && o[2] == k[2]) break;
      h = (h + 1) & mask_;
    }
    return h;
  }
  bool found(size_t h) const { return values_[h] != kEmpty; }
  /// The first vertex stored at slot h (its point is the slot's key).
  uint32_t vertex(size_t h) const { return values_[h] & ~kSeveral; }
  bool several(size_t h) const { return (values_[h] & kSeveral) != 0; }
  void set(size_t h, uint32_t v) { values_[h] = v; }
  void mark_several(size_t h) { values_[h] |= kSeveral; }

 private:
  static constexpr uint32_t kEmpty = UINT32_MAX;
  const Q* points_ = nullptr;
  uint32_t* values_ = nullptr;
  size_t mask_ = 0;
};

}  // namespace

size_t resolve_quantization_collisions(const LocalMesh& mesh, std::span<const float> smoothed,
                                       const Quantization& q, std::span<const uint8_t> candidate,
                                       std::span<const uint8_t> decide, std::vector<float>& out) {
  CollisionWorkspace ws;
  return resolve_quantization_collisions(mesh, smoothed, q, candidate, decide, out, ws);
}

size_t resolve_quantization_collisions(const LocalMesh& mesh, std::span<const float> smoothed,
                                       const Quantization& q, std::span<const uint8_t> candidate,
                                       std::span<const uint8_t> decide, std::vector<float>& out,
                                       CollisionWorkspace& ws) {
  const size_t nv = mesh.keys.size();
  out.assign(smoothed.begin(), smoothed.end());
  using Q = std::array<int32_t, 3>;
  auto quant = [&](std::span<const float> p, size_t v) {
    return Q{draco_quantize(q, 0, p[3 * v]), draco_quantize(q, 1, p[3 * v + 1]),
             draco_quantize(q, 2, p[3 * v + 2])};
  };
  auto is_candidate = [&](size_t v) { return candidate.empty() || candidate[v] != 0; };
  // Grid points of the candidates' raw and smoothed positions (the keys of the two maps), one
  // entry per candidate in ascending vertex order: the maps hold candidate numbers, which
  // order like the vertices.
  size_t candidates = 0;
  for (size_t v = 0; v < nv; ++v) candidates += is_candidate(v);
  ws.raw_keys.clear();
  ws.smooth_keys.clear();
  ws.raw_keys.reserve(candidates);
  ws.smooth_keys.reserve(candidates);
  for (size_t v = 0; v < nv; ++v) {
    if (!is_candidate(v)) continue;
    ws.raw_keys.push_back(quant(mesh.positions, v));
    ws.smooth_keys.push_back(quant(smoothed, v));
  }
  const size_t n_cand = ws.raw_keys.size();
  // Raw grid points of the candidates (the caller guarantees that every vertex a decision
  // reads, i.e. within 2·max_displacement of a decided vertex, is a candidate): the vertex,
  // flagged where raw positions share a point.
  GridPointMap raw, smooth;
  raw.reset(n_cand, ws.raw_keys, ws.raw_values);
  for (size_t c = 0; c < n_cand; ++c) {
    const size_t h = raw.slot(ws.raw_keys[c]);
    if (raw.found(h)) raw.mark_several(h);
    else raw.set(h, uint32_t(c));
  }
  // (a): no other vertex's raw position on s(v)'s grid point; the (a)-vertices' smoothed grid
  // points, each with the smallest vertex index (= key) among them.
  smooth.reset(n_cand, ws.smooth_keys, ws.smooth_values);
  for (size_t c = 0; c < n_cand; ++c) {
    const Q& k = ws.smooth_keys[c];
    const size_t hr = raw.slot(k);
    if (raw.found(hr) && (raw.several(hr) || raw.vertex(hr) != uint32_t(c))) continue;
    const size_t h = smooth.slot(k);
    if (!smooth.found(h)) smooth.set(h, uint32_t(c));  // c ascending: the first is smallest
  }
  size_t reverted = 0;
  size_t c = 0;  // candidate number of v (candidates before v)
  for (size_t v = 0; v < nv; ++v) {
    const bool cand = is_candidate(v);
    if (decide.empty() || decide[v]) {
      assert(cand);
      // (b): v satisfies (a) and has the smallest key among the (a)-vertices on its grid point
      // (a non-candidate is on no map: it reverts).
      bool keep = false;
      if (cand) {
        const size_t h = smooth.slot(ws.smooth_keys[c]);
        keep = smooth.found(h) && smooth.vertex(h) == uint32_t(c);
      }
      if (!keep) {
        reverted += decide.empty() || decide[v] == 1;
        for (int a = 0; a < 3; ++a) out[3 * v + a] = mesh.positions[3 * v + a];
      }
    }
    c += cand;
  }
  return reverted;
}

}  // namespace surfstream
