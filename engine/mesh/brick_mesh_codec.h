// brick_mesh_codec.h — a compact, lossless byte encoding of a raw marching-cubes BrickMesh (and
// optional per-vertex floats), for the mesh-smoothing pass's RawMeshStore.
// Layout: varint counts; keys as ascending deltas (varint); one float per vertex for the
// coordinate along the vertex's edge axis (the other two are float(lattice.world(a, node)),
// which marching_cubes.cpp writes, recomputed on decode; a mesh where that does not hold is
// stored with all three floats); triangles in their stored order: canonical ones (smallest
// index first, sorted) as the delta of the first index and the other two relative to it, any
// other order (marching cubes writes them cell by cell) as the smallest corner against the
// previous triangle's (zigzag, ×3 + its position in the triangle) and the next two corners in
// cyclic order relative to it (varints, ~6 bytes per vertex instead of ~11.5 as plain indices);
// normals and extras as raw floats; vertex attributes (name, components, raw floats). The header
// carries a z-plane index (per plane: first vertex and key offset, the triangle range whose
// smallest corner can lie at or beyond it, the largest corner below it; ~16 bytes per plane) so
// that the cut decode reads only the planes its box can keep. Decoding gives back the identical
// arrays. Typically ~12 bytes per vertex (1M-particle dam break) instead of 44. Cost:
// O(vertices + triangles) each way.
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
