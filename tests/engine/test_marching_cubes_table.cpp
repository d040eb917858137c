// The generated marching cubes table: face consistency across neighbours, closed loops, and
// outward orientation, for all 256 cases.
#include <catch2/catch.hpp>

#include <map>
#include <set>

#include "engine/mesh/marching_cubes_table.h"

using namespace surfstream;

namespace {

// For a case and a face (axis, side), the set of face-edge pairs that triangle boundary
// segments connect on that face, each pair expressed in lattice terms so the neighbour cell
// can be compared: an edge is identified by (axis, offset along the two other axes) in the
// face's plane.
using FaceEdge = std::tuple<int, int, int>;  // edge axis, coord u, coord v in the face plane

std::set<std::pair<FaceEdge, FaceEdge>> face_segments(int cs, int axis, int side) {
  const mc::CaseTable& t = mc::case_table();
  auto on_face = [&](int e) {
    const mc::EdgeDef& d = t.edge[e];
    if (d.axis == axis) return false;
    return ((d.lower >> axis) & 1) == side;
  };
  auto label = [&](int e) {
    const mc::EdgeDef& d = t.edge[e];
    int c = d.lower;
    return FaceEdge{d.axis, (c >> ((axis + 1) % 3)) & 1, (c >> ((axis + 2) % 3)) & 1};
  };
  // Count triangle edges lying on the face: a boundary segment appears exactly once.
  std::map<std::pair<int, int>, int> count;
  for (int k = 0; k < t.count[cs]; ++k)
    for (int s = 0; s < 3; ++s) {
      int a = t.tri[cs][3 * k + s], b = t.tri[cs][3 * k + (s + 1) % 3];
      if (on_face(a) && on_face(b)) count[{std::min(a, b), std::max(a, b)}]++;
    }
  std::set<std::pair<FaceEdge, FaceEdge>> out;
  for (auto& [ab, n] : count) {
    REQUIRE(n == 1);  // a segment on a face, never a face diagonal used twice
    auto la = label(ab.first), lb = label(ab.second);
    out.insert({std::min(la, lb), std::max(la, lb)});
  }
  return out;
}

int face_corner_mask(int cs, int axis, int side) {
  int m = 0, bit = 0;
  for (int c = 0; c < 8; ++c)
    if (((c >> axis) & 1) == side) m |= ((cs >> c) & 1) << bit++;
  return m;
}

}  // namespace

TEST_CASE("marching cubes table: every case is consistent with its neighbour on all 6 faces",
          "[mc]") {
  for (int a = 0; a < 256; ++a)
    for (int axis = 0; axis < 3; ++axis) {
      // Neighbour b across the +axis face: b's -axis face corners equal a's +axis corners.
      for (int b = 0; b < 256; ++b) {
        if (face_corner_mask(a, axis, 1) != face_corner_mask(b, axis, 0)) continue;
        REQUIRE(face_segments(a, axis, 1) == face_segments(b, axis, 0));
      }
    }
}

TEST_CASE("marching cubes table: triangles form closed loops and face outward", "[mc]") {
  const mc::CaseTable& t = mc::case_table();
  REQUIRE(t.count[0] == 0);
  REQUIRE(t.count[255] == 0);
  for (int cs = 1; cs < 255; ++cs) {
    // Each crossing edge is used; each directed triangle edge within the cell pairs with its
    // reverse unless it lies on a cube face (boundary segment).
    std::map<std::pair<int, int>, int> directed;
    std::set<int> used;
    for (int k = 0; k < t.count[cs]; ++k)
      for (int s = 0; s < 3; ++s) {
        int a = t.tri[cs][3 * k + s], b = t.tri[cs][3 * k + (s + 1) % 3];
        directed[{a, b}]++;
        used.insert(a);
      }
    for (int e = 0; e < 12; ++e) {
      const mc::EdgeDef& d = t.edge[e];
      bool crosses = ((cs >> d.lower) & 1) != ((cs >> (d.lower | (1 << d.axis))) & 1);
      REQUIRE(crosses == (used.count(e) == 1));
    }
    for (auto& [ab, n] : directed) REQUIRE(n == 1);
    // Orientation: with edge midpoints as vertices, each triangle's normal points from the
    // inside corners toward the outside ones (checked against the corner-sign gradient).
    for (int k = 0; k < t.count[cs]; ++k) {
      double p[3][3];
      for (int s = 0; s < 3; ++s) {
        const mc::EdgeDef& d = t.edge[t.tri[cs][3 * k + s]];
        for (int a = 0; a < 3; ++a) p[s][a] = ((d.lower >> a) & 1) + (a == d.axis ? 0.5 : 0.0);
      }
      double u[3], v[3], n[3], c[3];
      for (int a = 0; a < 3; ++a) {
        u[a] = p[1][a] - p[0][a];
        v[a] = p[2][a] - p[0][a];
        c[a] = (p[0][a] + p[1][a] + p[2][a]) / 3;
      }
      n[0] = u[1] * v[2] - u[2] * v[1];
      n[1] = u[2] * v[0] - u[0] * v[2];
      n[2] = u[0] * v[1] - u[1] * v[0];
      // Outward = toward increasing field: sum over outside corners minus inside corners,
      // weighted by proximity to the triangle.
      double g[3] = {0, 0, 0};
      for (int cr = 0; cr < 8; ++cr) {
        double sgn = ((cs >> cr) & 1) ? -1.0 : 1.0;
        double q[3] = {double(cr & 1), double((cr >> 1) & 1), double((cr >> 2) & 1)};
        double d2 = 0;
        for (int a = 0; a < 3; ++a) d2 += (q[a] - c[a]) * (q[a] - c[a]);
        for (int a = 0; a < 3; ++a) g[a] += sgn * (q[a] - c[a]) / (d2 * d2);
      }
      double dot = n[0] * g[0] + n[1] * g[1] + n[2] * g[2];
      INFO("case " << cs << " triangle " << k);
      REQUIRE(dot > 0);
    }
  }
}
