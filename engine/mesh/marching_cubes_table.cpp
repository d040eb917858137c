// Generation of the consistent marching cubes table. See marching_cubes_table.h.
#include "engine/mesh/marching_cubes_table.h"

#include <cassert>
#include <stdexcept>
#include <vector>

namespace surfstream::mc {
namespace {

int corner_bit(int c, int axis) { return (c >> axis) & 1; }

struct Face {
  int axis, side;
  std::array<int, 4> corner;  // counter-clockwise seen from outside the cube
  std::array<int, 4> edge;    // edge[i] joins corner[i] and corner[(i+1)%4]
};

CaseTable build() {
  CaseTable t;
  // Edges: for each axis, the four corners whose axis bit is 0 are lower endpoints.
  int n = 0;
  for (int axis = 0; axis < 3; ++axis)
    for (int c = 0; c < 8; ++c)
      if (!corner_bit(c, axis)) t.edge[n++] = {axis, c};
  auto edge_of = [&](int a, int b) {
    for (int e = 0; e < 12; ++e) {
      int lo = t.edge[e].lower, hi = lo | (1 << t.edge[e].axis);
      if ((lo == a && hi == b) || (lo == b && hi == a)) return e;
    }
    throw std::logic_error("mc: no edge");
  };
  // Faces: corners with coordinate `side` on `axis`, ordered CCW seen from outside.
  std::vector<Face> faces;
  for (int axis = 0; axis < 3; ++axis)
    for (int side = 0; side < 2; ++side) {
      int u = (axis + 1) % 3, v = (axis + 2) % 3;  // (u, v, axis) is right-handed
      auto corner = [&](int cu, int cv) { return (side << axis) | (cu << u) | (cv << v); };
      Face f{axis, side, {corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)}, {}};
      if (side == 0) std::swap(f.corner[1], f.corner[3]);  // outward normal is -axis
      for (int i = 0; i < 4; ++i) f.edge[i] = edge_of(f.corner[i], f.corner[(i + 1) % 4]);
      faces.push_back(f);
    }
  auto share_face = [&](int e0, int e1) {
    for (const Face& f : faces) {
      bool a = false, b = false;
      for (int e : f.edge) { a |= e == e0; b |= e == e1; }
      if (a && b) return true;
    }
    return false;
  };

  for (int cs = 0; cs < 256; ++cs) {
    auto inside = [&](int c) { return (cs >> c) & 1; };
    // Directed face segments: walking CCW (seen from outside), a segment starts at the edge
    // where an inside run begins and ends at the edge where it ends. The neighbour cell sees
    // the face from the other side, so it traverses the same segment the other way round.
    std::array<int, 12> next;
    next.fill(-1);
    for (const Face& f : faces) {
      for (int i = 0; i < 4; ++i) {
        int c = f.corner[i], prev = f.corner[(i + 3) % 4];
        if (!inside(c) || inside(prev)) continue;  // c starts an inside run
        int start = f.edge[(i + 3) % 4];
        int j = i;
        while (inside(f.corner[(j + 1) % 4])) j = (j + 1) % 4;
        int end = f.edge[j];
        if (next[start] != -1) throw std::logic_error("mc: edge starts two segments");
        next[start] = end;
      }
    }
    std::array<bool, 12> used{};
    int ntri = 0;
    for (int e0 = 0; e0 < 12; ++e0) {
      if (next[e0] == -1 || used[e0]) continue;
      std::vector<int> loop;
      for (int e = e0; !used[e]; e = next[e]) {
        if (next[e] == -1) throw std::logic_error("mc: open loop");
        used[e] = true;
        loop.push_back(e);
      }
      const int m = int(loop.size());
      // Fan from an apex whose diagonals never lie on a cube face, so no lattice-face
      // diagonal can be produced by both cells that share that face.
      int apex = -1;
      for (int a = 0; a < m && apex < 0; ++a) {
        bool ok = true;
        for (int k = 2; k < m - 1 && ok; ++k) ok = !share_face(loop[a], loop[(a + k) % m]);
        if (ok) apex = a;
      }
      if (apex < 0) throw std::logic_error("mc: no face-free fan");
      for (int k = 1; k + 1 < m; ++k) {
        // Segments run so that the loop is counter-clockwise seen from outside the surface
        // (from larger field values), so the fan keeps the loop's order.
        t.tri[cs][3 * ntri + 0] = int8_t(loop[apex]);
        t.tri[cs][3 * ntri + 1] = int8_t(loop[(apex + k) % m]);
        t.tri[cs][3 * ntri + 2] = int8_t(loop[(apex + k + 1) % m]);
        ++ntri;
      }
    }
    if (ntri > 5) throw std::logic_error("mc: more than 5 triangles");
    t.count[cs] = uint8_t(ntri);
    for (int k = 3 * ntri; k < 16; ++k) t.tri[cs][k] = -1;
  }
  return t;
}

}  // namespace

const CaseTable& case_table() {
  static const CaseTable table = build();
  return table;
}

}  // namespace surfstream::mc
