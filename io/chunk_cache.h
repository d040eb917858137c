// chunk_cache.h — the on-disk mesh cache OUTDIR: frames/<6-digit index>/b_<i>_<j>_<k>.drc Draco
// chunks plus manifest.json (io/manifest.h), written crash-safely, read back hash-verified.
// Limits: manifest rewritten per completed frame; load_frame_welded holds the whole frame.
#pragma once
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <mutex>
#include <span>
#include <string>
#include <vector>

#include "formats/decoded_mesh.h"
#include "io/manifest.h"

namespace surfstream {

/// Relative chunk path: "frames/000036/b_1_-2_3.drc" (negative frames: "frames/-00001/...").
std::string chunk_file_name(int64_t frame, const Index3& brick);
/// Relative path of a chunk's level of detail (reconstruct --lod): "frames/000036/b_1_-2_3.l2.drc".
std::string lod_file_name(int64_t frame, const Index3& brick, int level);
/// Relative path of a merged region's level (reconstruct --lod-region): "frames/000036/r_0_-1_0.l2.drc".
std::string region_file_name(int64_t frame, const Index3& region, int level);
/// Relative spray point chunk path: "frames/000036/p_1_-2_3.drc".
std::string point_file_name(int64_t frame, const Index3& brick);

/// The bytes of OUTDIR/rec.file; Error(Stage::input, "<file>: ...") when unreadable, when the
/// size differs from rec.bytes or the XXH64 differs from rec.xxh64.
std::vector<uint8_t> read_chunk_file_verified(const std::filesystem::path& outdir,
                                              const ChunkRecord& rec);
/// The mesh chunk OUTDIR/rec.file read (read_chunk_file_verified) and decoded; a decode error
/// is Error(Stage::input, "<file>: ...") too.
DecodedMesh read_mesh_chunk(const std::filesystem::path& outdir, const ChunkRecord& rec);

class ManifestLock;  // io/cache_lock.h

class ChunkCacheWriter {
 public:
  /// Opens (creating if needed) OUTDIR and writes an initial manifest with no frames, so the
  /// directory is recognisable as a cache from the start. Errors, all Error(Stage::output):
  ///  "<dir>: exists and is not a directory"; "<dir>: cannot create directory: ...";
  ///  "<dir>: not writable: ..."; "<dir>: already holds a surfstream cache (use --overwrite)"
  /// when manifest.json exists and !overwrite. With overwrite only the cache's own files are
  /// deleted (manifest.json, frames/<n>/b_*.drc, *.tmp.* temp files, then empty frame dirs).
  ///  With `resume`, an existing cache made with the same parameters (hash, method, lattice,
  ///  brick size) is reopened with its frames kept; other parameters → Error(Stage::resume).
  ///  `shared`: other processes may write this cache at the same time (--shard, job arrays):
  ///  the leftover temp files of an interrupted run are not removed on reopening (they may be
  ///  another writer's), and the initial manifest is written only where none exists.
  ///  Every manifest write, shared or not, happens under ManifestLock (io/cache_lock.h) and
  ///  first takes the frames another writer added to manifest.json meanwhile.
  ChunkCacheWriter(std::filesystem::path outdir, bool overwrite, ManifestHeader header,
                   bool resume = false, bool shared = false);

  /// Writes one chunk atomically and returns its record (file, bytes, xxh64, counts, bbox).
  /// Thread-safe: may be called concurrently for different bricks.
  ChunkRecord write_chunk(int64_t frame, Index3 brick, std::span<const uint8_t> drc,
                          uint64_t vertices, uint64_t triangles, const BBox& bbox,
                          std::string file = {});

  /// Writes one spray point chunk atomically (file point_file_name, vertices = points).
  ChunkRecord write_points(int64_t frame, Index3 brick, std::span<const uint8_t> drc,
                           uint64_t points, const BBox& bbox);

  /// Adds or replaces the frame rec.index: checks every chunk file exists with rec's byte size
  /// (Error(Stage::output) naming the file otherwise), sorts chunks/empty bricks, sets
  /// complete = true, removes chunk files of a replaced record that rec no longer lists, and
  /// rewrites manifest.json atomically. Thread-safe (serialised).
  void complete_frame(FrameRecord rec);
  /// As complete_frame with the record `compose` returns, called while the cache lock is held
  /// (so it sees every shard fragment written before); nullopt: nothing written, false.
  bool complete_frame_from(const std::function<std::optional<FrameRecord>()>& compose);

  const Manifest& manifest() const { return manifest_; }
  const std::filesystem::path& outdir() const { return outdir_; }

 private:
  std::filesystem::path outdir_;
  Manifest manifest_;
  std::mutex mutex_;
  /// Under the cache lock: manifest_.frames = manifest.json's (another writer's frames kept).
  void reload_frames_locked(const ManifestLock& lock);
};

class ChunkCacheReader {
 public:
  ChunkCacheReader() = default;
  /// Same as open(outdir).
  explicit ChunkCacheReader(const std::filesystem::path& outdir);
  /// Reads OUTDIR/manifest.json; Error(Stage::input) when missing or malformed.
  void open(const std::filesystem::path& outdir);

  const Manifest& manifest() const { return manifest_; }
  const std::filesystem::path& outdir() const { return outdir_; }
  /// From now on every mesh chunk record is its level `level` (lod_chunk; 0: unchanged), so
  /// loads and exports read that level; in a frame with merged regions (--lod-region) the
  /// records are the regions' chunks of that level (region_view). Error(Stage::input) when a
  /// chunk or region lacks it.
  void select_lod(int level);

  /// The chunk's bytes; Error(Stage::input, "<file>: ...") when unreadable, when the size
  /// differs from rec.bytes or the XXH64 differs from rec.xxh64.
  std::vector<uint8_t> read_chunk_verified(const ChunkRecord& rec) const;
  /// Decodes every chunk of a complete frame (in parallel), concatenates them in brick order
  /// and welds bit-identical positions; normals kept only when every chunk has them.
  /// Error(Stage::input) when the frame is absent or incomplete.
  DecodedMesh load_frame_welded(int64_t index) const;

  /// The spray points of a complete frame (every point chunk decoded, in brick order; empty
  /// when the frame has none). Error(Stage::input) like load_frame_welded.
  PointSet load_frame_points(int64_t index) const;

 private:
  std::filesystem::path outdir_;
  Manifest manifest_;
};

/// The chunks `parts` (decoded, in order) concatenated and welded by bit-identical position:
/// normals kept only when every part has them, attributes those every part carries (a welded
/// vertex keeps its first occurrence's values), triangles canonical (canonicalize_triangles).
/// Empties `parts`.
DecodedMesh weld_decoded_parts(std::vector<DecodedMesh>& parts);

/// Rotates each triangle so its smallest index comes first (orientation kept) and sorts them:
/// welded exports of the same surface are byte-identical whatever the brick split.
void canonicalize_triangles(std::vector<uint32_t>& triangles);

}  // namespace surfstream
