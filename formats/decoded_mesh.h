// decoded_mesh.h — a plain indexed triangle mesh as read back from the cache (flat arrays).
// Reference: layout matches BrickMesh without edge keys (positions/normals xyz, 3 indices/tri).
// Limits: uint32 indices (< 2^32 vertices); 12 B/vertex (+12 with normals) + 12 B/triangle.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "engine/mesh/brick_mesh.h"

namespace surfstream {

struct DecodedMesh {
  std::vector<float> positions;     ///< 3 floats per vertex
  std::vector<float> normals;       ///< empty, or 3 floats per vertex
  std::vector<uint32_t> triangles;  ///< 3 indices per triangle
  /// Generic attributes named by Draco attribute metadata ("velocity", "density"), in the
  /// chunk's order; decoded (dequantized) values, components floats per vertex.
  std::vector<VertexAttribute> attributes;
  size_t vertex_count() const { return positions.size() / 3; }
  size_t triangle_count() const { return triangles.size() / 3; }
};

/// A point set (spray particles) as stored in a point chunk: positions (the frame's grid),
/// radius, and velocity / id when the input carries them (empty otherwise).
struct PointSet {
  std::vector<float> positions;  ///< 3 floats per point
  std::vector<float> radius;     ///< 1 float per point
  std::vector<float> velocity;   ///< empty, or 3 floats per point
  std::vector<int64_t> id;       ///< empty, or 1 per point
  size_t size() const { return positions.size() / 3; }
};

}  // namespace surfstream
