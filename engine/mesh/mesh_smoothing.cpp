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

namespace surfstream {

int64_t mesh_ring_cells(const MeshSmoothingSettings& s) {
  if (s.iterations <= 0) return 0;
  const int64_t m = int64_t(std::ceil(2.0 * s.max_displacement_cells)) + 1;
  return int64_t(s.iterations) + m + 1;
}

int64_t mesh_ring_bricks(const MeshSmoothingSettings& s, int brick_cells) {
  const int64_t d = mesh_ring_cells(s);
  return (d + brick_cells - 1) / brick_cells;
}

void weighted_neighbor_counts(const Lattice& lattice, const LatticeParticles& p, double radius,
                              std::span<const float> positions, std::vector<float>& out) {
  const size_t nv = positions.size() / 3, np = p.size();
  out.assign(nv, 0.0f);
  if (nv == 0 || np == 0) return;
  // Dense bins of edge ≥ R over the particles' box: the 27 bins around a vertex hold every
  // particle within R. Bins keep particles in their given order (counting sort).
  const std::vector<float>* c[3] = {&p.x, &p.y, &p.z};
  double lo[3], hi[3];
  for (int a = 0; a < 3; ++a) {
    auto [mn, mx] = std::minmax_element(c[a]->begin(), c[a]->end());
    lo[a] = *mn;
    hi[a] = *mx;
  }
  double cs = radius;
  for (int a = 0; a < 3; ++a) cs = std::max(cs, (hi[a] - lo[a]) / 128.0);
  int64_t dim[3];
  for (int a = 0; a < 3; ++a) dim[a] = int64_t(std::floor((hi[a] - lo[a]) / cs)) + 1;
  auto bin_of = [&](int a, double x) { return int64_t(std::floor((x - lo[a]) / cs)); };
  std::vector<uint32_t> begin(size_t(dim[0] * dim[1] * dim[2]) + 1, 0), order(np);
  std::vector<uint32_t> bin(np);
  for (size_t i = 0; i < np; ++i) {
    int64_t b[3];
    for (int a = 0; a < 3; ++a)
      b[a] = std::clamp<int64_t>(bin_of(a, (*c[a])[i]), 0, dim[a] - 1);
    bin[i] = uint32_t((b[2] * dim[1] + b[1]) * dim[0] + b[0]);
    ++begin[bin[i] + 1];
  }
  for (size_t b = 1; b < begin.size(); ++b) begin[b] += begin[b - 1];
  {
    std::vector<uint32_t> fill(begin.begin(), begin.end() - 1);
    for (size_t i = 0; i < np; ++i) order[fill[bin[i]]++] = uint32_t(i);
  }
  const double r2 = radius * radius;
  std::vector<std::pair<uint32_t, double>> hits;
  for (size_t v = 0; v < nv; ++v) {
    double x[3];
    int64_t b[3];
    for (int a = 0; a < 3; ++a) {
      x[a] = double(positions[3 * v + a]) - lattice.anchor[a];
      b[a] = bin_of(a, x[a]);
    }
    hits.clear();
    for (int64_t k = std::max<int64_t>(b[2] - 1, 0); k <= std::min(b[2] + 1, dim[2] - 1); ++k)
      for (int64_t j = std::max<int64_t>(b[1] - 1, 0); j <= std::min(b[1] + 1, dim[1] - 1); ++j)
        for (int64_t i = std::max<int64_t>(b[0] - 1, 0); i <= std::min(b[0] + 1, dim[0] - 1);
             ++i) {
          const size_t cell = size_t((k * dim[1] + j) * dim[0] + i);
          for (uint32_t q = begin[cell]; q < begin[cell + 1]; ++q) {
            const uint32_t pi = order[q];
            const double dx = x[0] - double(p.x[pi]), dy = x[1] - double(p.y[pi]),
                         dz = x[2] - double(p.z[pi]);
            const double w = 1.0 - (dx * dx + dy * dy + dz * dz) / r2;
            if (w > 0) hits.push_back({pi, w});
          }
        }
    // Sum in the particles' (global) order: the same set in every brick gives the same float.
    std::sort(hits.begin(), hits.end());
    double n = 0;
    for (auto& h : hits) n += h.second;
    out[v] = float(n);
  }
}

void stitch_meshes(std::span<const BrickMesh* const> meshes,
                   std::span<const std::vector<float>* const> counts,
                   const KeepTriangle& keep_triangle, LocalMesh& out) {
  out.keys.clear();
  out.positions.clear();
  out.neighbor_counts.clear();
  out.triangles.clear();
  struct Ref {
    uint64_t key;
    uint32_t mesh, vertex;
  };
  std::vector<Ref> refs;
  std::vector<size_t> run_begin;                      // refs of mesh m: one ascending run
  std::vector<std::pair<uint32_t, uint32_t>> kept;    // (mesh, triangle)
  std::vector<std::vector<uint32_t>> remap(meshes.size());
  for (size_t m = 0; m < meshes.size(); ++m) {
    const BrickMesh& bm = *meshes[m];
    std::vector<uint32_t>& used = remap[m];
    used.assign(bm.vertex_count(), 0);
    for (size_t t = 0; t < bm.triangle_count(); ++t) {
      const uint32_t* tri = &bm.triangles[3 * t];
      if (keep_triangle && !keep_triangle(bm.keys[tri[0]], bm.keys[tri[1]], bm.keys[tri[2]]))
        continue;
      kept.push_back({uint32_t(m), uint32_t(t)});
      for (int c = 0; c < 3; ++c) used[tri[c]] = 1;
    }
    run_begin.push_back(refs.size());
    for (size_t v = 0; v < bm.vertex_count(); ++v)
      if (used[v]) refs.push_back({bm.keys[v], uint32_t(m), uint32_t(v)});
  }
  run_begin.push_back(refs.size());
  // Merge the per-mesh ascending runs pairwise (stable: equal keys stay in mesh order).
  auto by_key = [](const Ref& a, const Ref& b) { return a.key < b.key; };
  while (run_begin.size() > 2) {
    std::vector<size_t> next{0};
    for (size_t r = 0; r + 1 < run_begin.size(); r += 2) {
      const size_t lo = run_begin[r], mid = run_begin[r + 1];
      const size_t hi = r + 2 < run_begin.size() ? run_begin[r + 2] : mid;
      std::inplace_merge(refs.begin() + lo, refs.begin() + mid, refs.begin() + hi, by_key);
      next.push_back(hi);
    }
    if (next.back() != refs.size()) next.push_back(refs.size());
    run_begin.swap(next);
  }
  const bool with_counts = !counts.empty();
  out.keys.reserve(refs.size());
  out.positions.reserve(3 * refs.size());
  for (size_t i = 0; i < refs.size(); ++i) {
    const Ref& r = refs[i];
    if (i == 0 || r.key != refs[i - 1].key) {
      out.keys.push_back(r.key);
      const float* p = &meshes[r.mesh]->positions[3 * size_t(r.vertex)];
      out.positions.insert(out.positions.end(), p, p + 3);
      if (with_counts) out.neighbor_counts.push_back((*counts[r.mesh])[r.vertex]);
    }
    remap[r.mesh][r.vertex] = uint32_t(out.keys.size() - 1);
  }
  out.triangles.resize(3 * kept.size());
  for (size_t i = 0; i < kept.size(); ++i) {
    const uint32_t* tri = &meshes[kept[i].first]->triangles[3 * size_t(kept[i].second)];
    for (int c = 0; c < 3; ++c) out.triangles[3 * i + c] = remap[kept[i].first][tri[c]];
  }
}

namespace {

double smoothstep01(double x) { return x * x * (3.0 - 2.0 * x); }

}  // namespace

void smooth_mesh(const LocalMesh& mesh, const MeshSmoothingSettings& s, double dx,
                 std::span<const uint8_t> target, std::vector<float>& out) {
  const size_t nv = mesh.keys.size();
  out.assign(mesh.positions.begin(), mesh.positions.end());
  const int n_iter = s.iterations;
  if (nv == 0 || n_iter <= 0) return;
  // 1-ring adjacency, neighbours ascending by local index (= ascending edge key): bucket the
  // two other corners of every triangle per vertex, then sort and dedupe each short list.
  std::vector<uint32_t> first(nv + 1, 0), nbr;
  const size_t nt = mesh.triangles.size() / 3;
  for (size_t i = 0; i < 3 * nt; ++i) first[mesh.triangles[i] + 1] += 2;
  for (size_t v = 0; v < nv; ++v) first[v + 1] += first[v];
  nbr.resize(first[nv]);
  {
    std::vector<uint32_t> fill(first.begin(), first.end() - 1);
    for (size_t t = 0; t < nt; ++t) {
      const uint32_t* c = &mesh.triangles[3 * t];
      for (int e = 0; e < 3; ++e) {
        nbr[fill[c[e]]++] = c[(e + 1) % 3];
        nbr[fill[c[e]]++] = c[(e + 2) % 3];
      }
    }
  }
  uint32_t w_at = 0;
  for (size_t v = 0; v < nv; ++v) {
    const uint32_t b = first[v], e = first[v + 1];
    std::sort(nbr.begin() + b, nbr.begin() + e);
    first[v] = w_at;
    for (uint32_t q = b; q < e; ++q)
      if ((q == b || nbr[q] != nbr[q - 1]) && nbr[q] != v) nbr[w_at++] = nbr[q];
  }
  first[nv] = w_at;
  nbr.resize(w_at);

  // Breadth-first rings around the targets: step t updates only vertices within N − t rings,
  // which is exactly what the targets' N-step results read.
  constexpr uint32_t kFar = UINT32_MAX;
  std::vector<uint32_t> dist(nv, kFar), order;
  order.reserve(nv);
  for (size_t v = 0; v < nv; ++v)
    if (target.empty() || target[v]) {
      dist[v] = 0;
      order.push_back(uint32_t(v));
    }
  std::vector<size_t> ring_end{order.size()};  // ring_end[d] = vertices in order within d rings
  size_t head = 0;
  for (int d = 0; d + 1 < n_iter; ++d) {
    const size_t end = order.size();
    for (; head < end; ++head) {
      const uint32_t v = order[head];
      for (uint32_t q = first[v]; q < first[v + 1]; ++q)
        if (dist[nbr[q]] == kFar) {
          dist[nbr[q]] = uint32_t(d + 1);
          order.push_back(nbr[q]);
        }
    }
    ring_end.push_back(order.size());
  }

  std::vector<double> cur(mesh.positions.begin(), mesh.positions.end()), nxt(cur);
  std::vector<double> weight;
  if (s.method == MeshSmoothingMethod::weighted) {
    weight.resize(nv, 0.0);
    for (size_t v = 0; v < nv; ++v) {
      const double n = v < mesh.neighbor_counts.size() ? double(mesh.neighbor_counts[v]) : 0.0;
      weight[v] = s.lambda * smoothstep01(std::min(std::max(n, 0.0) / s.count_normalization, 1.0));
    }
  }
  for (int t = 1; t <= n_iter; ++t) {
    const size_t count = ring_end[size_t(n_iter - t)];
    const double step_w = s.method == MeshSmoothingMethod::taubin && t % 2 == 0 ? s.mu : s.lambda;
    for (size_t i = 0; i < count; ++i) {
      const uint32_t v = order[i];
      const uint32_t b = first[v], e = first[v + 1];
      if (b == e) continue;
      double m[3] = {0, 0, 0};
      for (uint32_t q = b; q < e; ++q)
        for (int a = 0; a < 3; ++a) m[a] += cur[3 * size_t(nbr[q]) + a];
      const double w = weight.empty() ? step_w : weight[v];
      for (int a = 0; a < 3; ++a) {
        const double mean = m[a] / double(e - b);
        nxt[3 * size_t(v) + a] = (1.0 - w) * cur[3 * size_t(v) + a] + w * mean;
      }
    }
    for (size_t i = 0; i < count; ++i)
      for (int a = 0; a < 3; ++a) cur[3 * size_t(order[i]) + a] = nxt[3 * size_t(order[i]) + a];
  }
  const double lim = s.max_displacement_cells * dx;
  for (size_t i = 0; i < ring_end[0]; ++i) {
    const size_t v = order[i];
    for (int a = 0; a < 3; ++a) {
      const double raw = mesh.positions[3 * v + a];
      out[3 * v + a] = float(std::clamp(cur[3 * v + a], raw - lim, raw + lim));
    }
  }
}

int32_t draco_quantize(const Quantization& q, int axis, float x) {
  const float inverse_delta = float((uint32_t(1) << q.bits) - 1) / q.range;
  float val = x - q.origin[axis];
  val *= inverse_delta;
  return int32_t(std::floor(val + 0.5f));
}

size_t resolve_quantization_collisions(const LocalMesh& mesh, std::span<const float> smoothed,
                                       const Quantization& q, std::span<const uint8_t> candidate,
                                       std::span<const uint8_t> decide, std::vector<float>& out) {
  const size_t nv = mesh.keys.size();
  out.assign(smoothed.begin(), smoothed.end());
  using Q = std::array<int32_t, 3>;
  // Component-wise comparisons (std::array's == goes through memcmp, a call per compare).
  auto same = [](const Q& a, const Q& b) { return a[0] == b[0] && a[1] == b[1] && a[2] == b[2]; };
  struct Entry {
    Q q;
    uint32_t v;
    bool operator<(const Entry& o) const {
      if (q[0] != o.q[0]) return q[0] < o.q[0];
      if (q[1] != o.q[1]) return q[1] < o.q[1];
      if (q[2] != o.q[2]) return q[2] < o.q[2];
      return v < o.v;
    }
  };
  auto quant = [&](std::span<const float> p, size_t v) {
    return Q{draco_quantize(q, 0, p[3 * v]), draco_quantize(q, 1, p[3 * v + 1]),
             draco_quantize(q, 2, p[3 * v + 2])};
  };
  std::vector<Entry> raw(nv), smooth;
  for (size_t v = 0; v < nv; ++v) raw[v] = {quant(mesh.positions, v), uint32_t(v)};
  std::sort(raw.begin(), raw.end());
  // (a): no other vertex's raw position on s(v)'s grid point.
  auto free_of_raw = [&](size_t v, const Q& qs) {
    for (auto it = std::lower_bound(raw.begin(), raw.end(), Entry{qs, 0});
         it != raw.end() && same(it->q, qs); ++it)
      if (it->v != v) return false;
    return true;
  };
  for (size_t v = 0; v < nv; ++v)
    if (candidate.empty() || candidate[v]) {
      const Q qs = quant(smoothed, v);
      if (free_of_raw(v, qs)) smooth.push_back({qs, uint32_t(v)});
    }
  std::sort(smooth.begin(), smooth.end());
  size_t reverted = 0;
  for (size_t v = 0; v < nv; ++v) {
    if (!decide.empty() && !decide[v]) continue;
    assert(candidate.empty() || candidate[v]);
    // (b): v satisfies (a) and has the smallest key among the (a)-vertices on its grid point.
    const Q qs = quant(smoothed, v);
    auto it = std::lower_bound(smooth.begin(), smooth.end(), Entry{qs, 0});
    const bool keep = it != smooth.end() && same(it->q, qs) && it->v == v;
    if (!keep) {
      ++reverted;
      for (int a = 0; a < 3; ++a) out[3 * v + a] = mesh.positions[3 * v + a];
    }
  }
  return reverted;
}

}  // namespace surfstream
