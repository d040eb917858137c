// draco_chunk.h — one brick mesh <-> one Draco (.drc) chunk, Edgebreaker, explicit quantization.
// Reference: Draco 1.5.5 ExpertEncoder / Decoder; positions use the frame's shared Quantization;
// vertex attributes (BrickMesh::attributes) are GENERIC float attributes named by attribute
// metadata entry "name" ("velocity", "density"), each with the frame's AttributeQuantization.
// Limits: non-empty meshes only; seam-exact only between chunks sharing a Quantization. Cost
// (kDracoMeshEncoder, dam break 036): ~4.7 M triangles/s per thread, ~1.0 byte per triangle
// (bench/draco_sweep, docs/performance.md).
#pragma once
#include <cstdint>
#include <span>
#include <vector>

#include "engine/mesh/brick_mesh.h"
#include "engine/quantization.h"
#include "formats/decoded_mesh.h"

namespace surfstream {

/// Draco encoding speed of point chunks (0 = best compression, 10 = fastest).
inline constexpr int kDracoPointSpeed = 7;
/// Octahedral quantization bits for normals.
inline constexpr int kDracoNormalBits = 11;

/// Draco encoder choices for a mesh chunk (what the bitstream looks like; every decoder reads
/// every combination). -1 keeps Draco's choice for `speed`.
struct DracoEncoderSettings {
  int speed = 7;                 ///< 0..9 (Draco's encoding and decoding speed)
  int edgebreaker = -1;          ///< 0 standard, 2 valence (MeshEdgebreakerConnectivityEncodingMethod)
  int position_prediction = -1;  ///< POSITION's PredictionSchemeMethod: 0 difference,
                                 ///< 1 parallelogram, 4 constrained multi-parallelogram
};

/// The mesh chunks' encoder: speed 9 with valence edgebreaker and difference prediction of
/// positions on the lattice-aligned grid (quantization.h). Constrained multi-parallelogram ({9, 2,
/// 4}) is ~9 % smaller for ~2× the encoder's CPU: not taken (docs/performance.md).
inline constexpr DracoEncoderSettings kDracoMeshEncoder{9, 2, 0};

/// Encodes positions (explicit quantization q), normals when present, every mesh attribute
/// (explicit quantization: the entry of `attributes` with its name, which must exist with the
/// same component count, and hold every value) and triangles with Edgebreaker.
/// Deterministic: the same mesh, q, attributes and speed give the same bytes. Every vertex
/// must lie inside q's box. Throws Error(Stage::encode) for an empty/invalid mesh or a failure.
/// `encoded_vertices` (optional) receives the vertex count the chunk decodes to: the mesh's,
/// plus a copy per extra fan of a vertex whose triangles are not one fan (edgebreaker splits
/// it; the copies decode to the same position).
std::vector<uint8_t> encode_draco_chunk(const BrickMesh& mesh, const Quantization& q,
                                        const DracoEncoderSettings& settings = kDracoMeshEncoder,
                                        std::span<const AttributeQuantization> attributes = {},
                                        size_t* encoded_vertices = nullptr);
/// The same at Draco's own choices for `speed` (0..9).
std::vector<uint8_t> encode_draco_chunk(const BrickMesh& mesh, const Quantization& q, int speed,
                                        std::span<const AttributeQuantization> attributes = {},
                                        size_t* encoded_vertices = nullptr);

/// Draco attribute unique ids as stored in a chunk's bitstream (what glTF's
/// KHR_draco_mesh_compression "attributes" map refers to); -1 when the attribute is absent.
struct DracoAttributeIds {
  int position = -1;
  int normal = -1;
  std::vector<int> generic;  ///< per DecodedMesh::attributes entry
};

/// Decodes a chunk written by encode_draco_chunk (or any Draco triangle mesh). Vertex and
/// triangle order are Draco's (not the BrickMesh's). Throws Error(Stage::input) for data that
/// is too short, lacks the "DRACO" header, is not a mesh, or fails to decode. When `ids` is
/// given it receives the decoded POSITION / NORMAL / named generic attributes' unique ids.
/// GENERIC attributes without a metadata "name" entry are skipped.
DecodedMesh decode_draco_chunk(std::span<const uint8_t> bytes, DracoAttributeIds* ids = nullptr);

/// Encodes a point set as a Draco point cloud (sequential coding, which keeps the point order):
/// POSITION with the explicit quantization q (every point inside q's box), GENERIC float
/// "radius" and "velocity" stored exactly, "id" as four uint16 words (low first) without
/// prediction; names in attribute metadata. Deterministic. Error(Stage::encode) for an empty
/// set (Draco 1.5.5 cannot code 0 points), inconsistent sizes or a point outside q.
std::vector<uint8_t> encode_draco_points(const PointSet& points, const Quantization& q);

/// Decodes a chunk written by encode_draco_points, in its point order. Error(Stage::input) for
/// data that is too short, lacks the header, is not a point cloud or fails to decode. `ids`
/// (optional) receives POSITION's and the named generics' unique ids (radius, velocity).
PointSet decode_draco_points(std::span<const uint8_t> bytes, DracoAttributeIds* ids = nullptr);

}  // namespace surfstream
