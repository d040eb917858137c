// brick_mesh_codec.h — a compact, lossless byte encoding of a raw marching-cubes BrickMesh (and
// optional per-vertex floats) for the mesh pass's RawMeshStore: varint counts, edge keys as
// ascending deltas, one float per vertex along its edge axis (the other two are recomputed from
// the lattice), triangles as small relative varints, normals, extras and attributes as raw
// floats, and a z-plane index so a cut decode reads only the planes its box keeps. Decoding
// gives back the identical arrays. Typically ~12 bytes per vertex (1M-particle dam break)
// instead of 44. Cost: O(vertices + triangles) each way. Layout in full: docs/methods.md.
#pragma once
#include <cstdint>
#include <span>
#include <vector>

#include "engine/lattice.h"
#include "engine/mesh/brick_mesh.h"

namespace surfstream {

/// Appends the encoding of (mesh, extra) to out (cleared first). extra: empty or one float per
/// vertex.
void encode_brick_mesh(const Lattice& lattice, const BrickMesh& mesh, std::span<const float> extra,
                       std::vector<uint8_t>& out);

/// Decodes what encode_brick_mesh wrote. Throws Error(Stage::mesh) on a malformed buffer.
void decode_brick_mesh(const Lattice& lattice, std::span<const uint8_t> in, BrickMesh& mesh,
                       std::vector<float>& extra);

/// Decodes only what a cell box keeps of a record: the triangles whose smallest lower-node
/// index over their three vertices' edge keys (edge_key_node) lies in [lo, hi] on every axis,
/// in stored order, and the vertices they use (ascending, as stored), renumbered. Normals when
/// `normals` and the record has them (else empty); extra when `with_extra` and the record has
/// it (else empty); attributes are not decoded (left empty). The same arrays as
/// decode_brick_mesh followed by that cut, without building the rest (positions are read only
/// for the kept vertices). scratch: reused buffers. Throws as decode_brick_mesh.
struct BrickMeshCutScratch {
  std::vector<uint64_t> keys;
  std::vector<uint32_t> flags;
};
void decode_brick_mesh_cut(const Lattice& lattice, std::span<const uint8_t> in, const Index3& lo,
                           const Index3& hi, bool normals, bool with_extra, BrickMesh& mesh,
                           std::vector<float>& extra, BrickMeshCutScratch& scratch);
/// The same cut appended to mesh and extra (for stitching several records without a copy per
/// record): keys, positions and triangles (indices offset by the vertex count before) are
/// appended; normals when `normals` and extra when `with_extra`, zero-filled for the kept
/// vertices where the record has none (so every array stays one entry per vertex). Returns
/// bit 0: the record had normals (when asked for), bit 1: it had extra (when asked for).
unsigned append_brick_mesh_cut(const Lattice& lattice, std::span<const uint8_t> in,
                               const Index3& lo, const Index3& hi, bool normals, bool with_extra,
                               BrickMesh& mesh, std::vector<float>& extra,
                               BrickMeshCutScratch& scratch);

}  // namespace surfstream
