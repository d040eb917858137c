// CSR vertex neighbourhoods. See vertex_adjacency.h.
#include "engine/mesh/vertex_adjacency.h"

#include <algorithm>

namespace surfstream {

void build_vertex_neighbours(size_t nv, std::span<const uint32_t> triangles, VertexLists& out) {
  std::vector<uint32_t>& first = out.first;
  std::vector<uint32_t>& nbr = out.items;
  first.assign(nv + 1, 0);
  const size_t nt = triangles.size() / 3;
  for (size_t i = 0; i < 3 * nt; ++i) first[triangles[i] + 1] += 2;
  for (size_t v = 0; v < nv; ++v) first[v + 1] += first[v];
  nbr.resize(first[nv]);
  {
    std::vector<uint32_t> fill(first.begin(), first.end() - 1);
    for (size_t t = 0; t < nt; ++t) {
      const uint32_t* c = &triangles[3 * t];
      for (int e = 0; e < 3; ++e) {
        nbr[fill[c[e]]++] = c[(e + 1) % 3];
        nbr[fill[c[e]]++] = c[(e + 2) % 3];
      }
    }
  }
  // Sort and dedupe each short list in place, compacting as we go.
  uint32_t at = 0;
  for (size_t v = 0; v < nv; ++v) {
    const uint32_t b = first[v], e = first[v + 1];
    std::sort(nbr.begin() + b, nbr.begin() + e);
    first[v] = at;
    for (uint32_t q = b; q < e; ++q)
      if ((q == b || nbr[q] != nbr[q - 1]) && nbr[q] != v) nbr[at++] = nbr[q];
  }
  first[nv] = at;
  nbr.resize(at);
  nbr.shrink_to_fit();  // the bucket fill held every corner twice
}

void build_vertex_triangles(size_t nv, std::span<const uint32_t> triangles, VertexLists& out) {
  out.first.assign(nv + 1, 0);
  const size_t nt = triangles.size() / 3;
  for (size_t i = 0; i < 3 * nt; ++i) out.first[triangles[i] + 1] += 1;
  for (size_t v = 0; v < nv; ++v) out.first[v + 1] += out.first[v];
  out.items.resize(out.first[nv]);
  std::vector<uint32_t> fill(out.first.begin(), out.first.end() - 1);
  // Triangles in ascending order, so every list comes out ascending.
  for (size_t t = 0; t < nt; ++t)
    for (int c = 0; c < 3; ++c) out.items[fill[triangles[3 * t + c]]++] = uint32_t(t);
}

void build_vertex_rings(const VertexLists& nbr, std::span<const uint8_t> seed, int max_rings,
                        VertexRings& out) {
  const size_t nv = nbr.vertices();
  constexpr uint32_t kFar = UINT32_MAX;
  out.dist.assign(nv, kFar);
  out.order.clear();
  out.ring_end.clear();
  for (size_t v = 0; v < nv; ++v)
    if (seed.empty() || seed[v]) {
      out.dist[v] = 0;
      out.order.push_back(uint32_t(v));
    }
  out.ring_end.push_back(out.order.size());
  size_t head = 0;
  for (int d = 0; d < max_rings; ++d) {
    const size_t end = out.order.size();
    for (; head < end; ++head) {
      const uint32_t v = out.order[head];
      for (uint32_t q = nbr.begin(v); q < nbr.end(v); ++q)
        if (out.dist[nbr.items[q]] == kFar) {
          out.dist[nbr.items[q]] = uint32_t(d + 1);
          out.order.push_back(nbr.items[q]);
        }
    }
    out.ring_end.push_back(out.order.size());
  }
}

}  // namespace surfstream
