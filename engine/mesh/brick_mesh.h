// brick_mesh.h — the triangle mesh one brick owns, in canonical order.
// Vertices are keyed by the global edge key of the lattice edge they lie on (lattice.h), sorted
// strictly ascending; triangles index into them, oriented outward (counter-clockwise seen from
// outside, i.e. from larger field values), sorted lexicographically after rotating each so its
// smallest index comes first. Equal input gives equal arrays, whatever threads or brick split.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace surfstream {

/// A named per-vertex float attribute ("velocity": 3 components, "density": 1), `components`
/// floats per vertex in vertex order (vertex_attributes.h interpolates them from particles).
struct VertexAttribute {
  std::string name;
  int components = 1;
  std::vector<float> values;
  bool operator==(const VertexAttribute&) const = default;
};

struct BrickMesh {
  std::vector<uint64_t> keys;       ///< global edge key per vertex, strictly ascending
  std::vector<float> positions;     ///< 3 floats (x, y, z) per vertex, world units
  std::vector<float> normals;       ///< empty, or 3 floats per vertex (unit length)
  std::vector<uint32_t> triangles;  ///< 3 vertex indices per triangle, outward orientation
  std::vector<VertexAttribute> attributes;  ///< empty, or each with components floats/vertex

  size_t vertex_count() const { return keys.size(); }
  size_t triangle_count() const { return triangles.size() / 3; }
  bool empty() const { return triangles.empty(); }
  void clear() {
    keys.clear(); positions.clear(); normals.clear(); triangles.clear(); attributes.clear();
  }
};

}  // namespace surfstream
