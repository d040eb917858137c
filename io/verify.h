// verify.h — offline integrity check of a mesh cache OUTDIR (manifest + Draco chunks):
// hashes, decodability, counts, bounds, completeness, orphans and bit-exact brick seams.
// Reference: io/manifest.h (records), io/chunk_cache.h (layout), engine/quantization.h (grid).
// Limits: bricks tile the lattice from cell 0 (BrickPlan::brick_origin = 0, what every run
// writes); memory ~ one decoded chunk per thread + the on-face vertices of one frame.
#pragma once
#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

namespace surfstream {

struct VerifyFault {
  /// Relative to OUTDIR, '/'-separated: a chunk "frames/000036/b_1_0_2.drc", "manifest.json",
  /// or a frame directory "frames/000036". Seam faults name the lower brick's chunk here and
  /// the other chunk in `what`.
  std::string file;
  /// One line, starting with a short kind: "manifest: ...", "missing: ...", "size: ...",
  /// "checksum: ...", "decode: ...", "count: ...", "bbox: ...", "owned box: ...", "name: ...",
  /// "orphan: ...", "seam: ...", "frame: ...", "attributes: ...".
  std::string what;
};

struct VerifyReport {
  size_t frames = 0;           ///< frames listed in the manifest
  size_t chunks = 0;           ///< chunk records checked (all frames)
  size_t seams_checked = 0;    ///< face-adjacent pairs of decoded chunks compared
  size_t shared_vertices = 0;  ///< on-face vertices found in both chunks, summed over pairs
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
///  * a frame with chunks has a quantization;
///  * no b_*.drc file under frames/<n>/ that no frame lists ("orphan");
///  * seams: for each pair of face-adjacent chunks, the decoded vertices lying exactly on the
///    shared face plane (the float the plane's coordinate decodes to on the frame's grid) form
///    the same multiset in both chunks (fault: the number unmatched, naming both files), and
///    carry bit-identical vertex attribute values and normals in both; a
///    chunk with vertices on the face toward a brick the manifest lists as empty is a fault.
/// Chunks of one frame are read and decoded in parallel (TBB); threads_hint > 0 caps the
/// thread count, 0 uses the default. Only non-filesystem programmer errors may throw.
VerifyReport verify_cache(const std::filesystem::path& outdir, int threads_hint = 0);

}  // namespace surfstream
