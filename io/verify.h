// verify.h — offline integrity check of a mesh cache OUTDIR (manifest + Draco chunks):
// hashes, decodability, counts, bounds, completeness, orphans and bit-exact brick seams.
// Reference: io/manifest.h (records), io/chunk_cache.h (layout), engine/quantization.h (grid).
// Limits: bricks tile the lattice from cell 0 (BrickPlan::brick_origin = 0, what every run
// writes); memory ~ one decoded chunk (+ its edge list) per thread + the open edges (48 bytes
// each, ∝ seam length) of one frame.
#pragma once
#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

namespace surfstream {

struct VerifyFault {
  /// Relative to OUTDIR, '/'-separated: a chunk "frames/000036/b_1_0_2.drc", "manifest.json",
  /// or a frame directory "frames/000036". Seam faults name the chunk whose open edges are at
  /// fault here (attribute mismatches: the lower-listed chunk, the other one in `what`).
  std::string file;
  /// One line, starting with a short kind: "manifest: ...", "missing: ...", "size: ...",
  /// "checksum: ...", "decode: ...", "count: ...", "bbox: ...", "owned box: ...", "name: ...",
  /// "orphan: ...", "seam: ...", "frame: ...", "attributes: ...", "topology: ...".
  std::string what;
};

struct VerifyReport {
  size_t frames = 0;           ///< frames listed in the manifest
  size_t chunks = 0;           ///< chunk records checked (all frames)
  size_t lod_chunks = 0;       ///< level-of-detail chunk checks (every level, and the mixes)
  size_t point_chunks = 0;     ///< spray point chunks checked (all frames)
  uint64_t points = 0;         ///< points they list
  /// Printed as "seams": pairs of decoded chunks (any neighbours, diagonal ones included)
  /// sharing at least one open edge, summed over frames.
  size_t seams_checked = 0;
  /// Printed as "shared vertices": distinct decoded positions that are endpoints of matched
  /// open edges, summed over frames.
  size_t shared_vertices = 0;
  std::vector<VerifyFault> faults;  ///< in a deterministic order (frame, brick, check)
  bool ok() const { return faults.empty(); }
};

/// Checks the cache in outdir; never throws for a bad cache (every problem is a fault; an
/// unreadable or malformed manifest is a single fault and nothing else is checked):
///  * every chunk record: the file exists (a missing one is a fault only in a complete frame),
///    its size and XXH64 match the manifest, it decodes, its decoded vertex/triangle counts
///    equal the record's, every decoded position lies in the record's bbox widened by one
///    quantization step and in the brick's owned cell box widened by one cell, and its file
///    name is chunk_file_name(frame, brick);
///  * a chunk's vertex attributes are exactly the frame's recorded ones (name, components),
///    every value within the recorded quantization range (± one step);
///  * every spray point chunk ("points"): name, size, XXH64, decoding, count, and every point
///    inside its record's bbox and its owner brick's cells (± one quantization step);
///  * a frame with chunks has a quantization;
///  * no b_*.drc file under frames/<n>/ that no frame lists ("orphan");
///  * levels of detail (--lod): every chunk has as many as the others, each level passes the
///    chunk checks above (name lod_file_name) and the seam check as a frame of its own, and so
///    does a mix of levels in which face neighbours differ ("lod: ..." for the level counts);
///    merged regions (--lod-region) likewise: each region level passes the chunk checks (name
///    region_file_name, owned box the region's cells) and the seam check with every region at
///    that level and in a mix where face-neighbouring regions differ, level 0 being the
///    region's brick chunks;
///  * seams: a frame's surface is closed and each chunk holds its brick's cells' triangles, so
///    a chunk is open exactly along its seams. Every open edge of a chunk (used by one of its
///    non-degenerate triangles; endpoints keyed by exact decoded position) must be an open
///    edge of exactly one other chunk of the frame, and both chunks' endpoints must carry
///    bit-identical attribute values and normals. An edge in no other chunk is a crack (this
///    covers geometry toward a brick listed as empty, or toward a brick with no record); not
///    reported in an incomplete frame, nor within one cell of a listed chunk that did not
///    decode (its own fault says why). An edge open in three or more chunks is a fault. No
///    face planes are involved, so mesh-smoothed caches are checked like unsmoothed ones.
/// Chunks of one frame are read and decoded in parallel (TBB); threads_hint > 0 caps the
/// thread count, 0 uses the default. Only non-filesystem programmer errors may throw.
VerifyReport verify_cache(const std::filesystem::path& outdir, int threads_hint = 0);

}  // namespace surfstream
