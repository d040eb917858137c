// cache_test_meshes.h — small closed/open test meshes for the cache tests (cube grid, torus,
// icosphere-free UV-less sphere via subdivided cube, bowtie, open square).
// Reference: closed surfaces of genus g have χ = 2 − 2g. Limits: test-only, O(n²) grids.
#pragma once
#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <vector>

#include "engine/mesh/brick_mesh.h"

namespace surfstream::cachetest {

struct SimpleMesh {
  std::vector<float> positions;
  std::vector<uint32_t> triangles;
};

/// Surface of the box [lo, lo+size]^3 subdivided into n×n quads per face (2 triangles each),
/// outward oriented, vertices shared between faces (closed, χ = 2).
inline SimpleMesh cube_grid(int n, std::array<float, 3> lo = {0, 0, 0}, float size = 1.f) {
  SimpleMesh m;
  std::map<std::array<int, 3>, uint32_t> ids;
  auto vid = [&](std::array<int, 3> g) {
    auto it = ids.find(g);
    if (it != ids.end()) return it->second;
    uint32_t id = uint32_t(m.positions.size() / 3);
    for (int a = 0; a < 3; ++a) m.positions.push_back(lo[a] + size * float(g[a]) / float(n));
    ids.emplace(g, id);
    return id;
  };
  for (int axis = 0; axis < 3; ++axis) {
    for (int side = 0; side < 2; ++side) {
      const int u = (axis + 1) % 3, v = (axis + 2) % 3;
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
          auto g = [&](int di, int dj) {
            std::array<int, 3> p{};
            p[axis] = side * n;
            p[u] = i + di;
            p[v] = j + dj;
            return vid(p);
          };
          uint32_t a = g(0, 0), b = g(1, 0), c = g(1, 1), d = g(0, 1);
          // (u, v, axis) is right-handed; on the +axis side CCW in (u,v) faces outward.
          if (side == 1) m.triangles.insert(m.triangles.end(), {a, b, c, a, c, d});
          else m.triangles.insert(m.triangles.end(), {a, c, b, a, d, c});
        }
    }
  }
  return m;
}

/// Unit sphere-like closed mesh: cube_grid projected to radius r around c (χ = 2).
inline SimpleMesh sphere(int n, float r, std::array<float, 3> c) {
  SimpleMesh m = cube_grid(n, {-1, -1, -1}, 2.f);
  for (size_t v = 0; v < m.positions.size(); v += 3) {
    double x = m.positions[v], y = m.positions[v + 1], z = m.positions[v + 2];
    double l = std::sqrt(x * x + y * y + z * z);
    m.positions[v] = float(c[0] + r * x / l);
    m.positions[v + 1] = float(c[1] + r * y / l);
    m.positions[v + 2] = float(c[2] + r * z / l);
  }
  return m;
}

/// Torus from an nu×nv periodic grid (χ = 0), outward oriented.
inline SimpleMesh torus(int nu, int nv, float R = 2.f, float r = 0.5f) {
  SimpleMesh m;
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      double u = 2 * M_PI * i / nu, v = 2 * M_PI * j / nv;
      m.positions.push_back(float((R + r * std::cos(v)) * std::cos(u)));
      m.positions.push_back(float((R + r * std::cos(v)) * std::sin(u)));
      m.positions.push_back(float(r * std::sin(v)));
    }
  auto id = [&](int i, int j) { return uint32_t(((i + nu) % nu) * nv + (j + nv) % nv); };
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      uint32_t a = id(i, j), b = id(i + 1, j), c = id(i + 1, j + 1), d = id(i, j + 1);
      m.triangles.insert(m.triangles.end(), {a, b, c, a, c, d});
    }
  return m;
}

inline BrickMesh to_brick(const SimpleMesh& s) {
  BrickMesh b;
  b.positions = s.positions;
  b.triangles = s.triangles;
  b.keys.resize(s.positions.size() / 3);
  for (size_t i = 0; i < b.keys.size(); ++i) b.keys[i] = i;
  return b;
}

/// Keeps triangles [first, last) and only the vertices they use (renumbered in first-use
/// order), as a brick would own them.
inline BrickMesh sub_mesh(const SimpleMesh& s, size_t first, size_t last) {
  BrickMesh b;
  std::map<uint32_t, uint32_t> remap;
  for (size_t t = first; t < last; ++t)
    for (int c = 0; c < 3; ++c) {
      uint32_t v = s.triangles[3 * t + c];
      auto [it, fresh] = remap.emplace(v, uint32_t(remap.size()));
      if (fresh)
        for (int a = 0; a < 3; ++a) b.positions.push_back(s.positions[3 * v + a]);
      b.triangles.push_back(it->second);
    }
  b.keys.resize(b.positions.size() / 3);
  for (size_t i = 0; i < b.keys.size(); ++i) b.keys[i] = i;
  return b;
}

}  // namespace surfstream::cachetest
