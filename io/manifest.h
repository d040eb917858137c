// manifest.h — OUTDIR/manifest.json of the mesh cache: versioned JSON describing lattice,
// method, parameters (+ xxh64), quantization and, per frame, every Draco chunk with its hash.
// Limits: whole manifest in memory and rewritten per frame (~200 B per chunk record).
#pragma once
#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/lattice.h"
#include "engine/quantization.h"

namespace surfstream {

inline constexpr const char* kManifestFormat = "surfstream-mesh-cache";
inline constexpr int kManifestVersion = 1;
/// Written when a frame lists point chunks ("points"); version 1 caches are read as before.
inline constexpr int kManifestVersionPoints = 2;
inline constexpr const char* kManifestFileName = "manifest.json";

using BBox = std::array<std::array<double, 3>, 2>;  ///< {{x0,y0,z0},{x1,y1,z1}}

/// A coarser level of a mesh chunk (reconstruct --lod, engine/mesh/mesh_lod.h): the same
/// brick simplified, vertices a subset of level 0's, brick-face border kept exactly.
/// JSON: an entry of the chunk's "lod" array (omitted when the chunk has none).
struct LodRecord {
  int level = 1;       ///< 1..N, the array sorted by level
  std::string file;    ///< lod_file_name(frame, brick, level): "frames/000036/b_1_-2_3.l1.drc"
  uint64_t vertices = 0, triangles = 0, bytes = 0;
  BBox bbox{};
  uint64_t xxh64 = 0;
  double error_dx = 0;  ///< measured sampled two-sided Hausdorff distance to level 0, in Δx
  bool operator==(const LodRecord&) const = default;
};

struct ChunkRecord {
  Index3 brick{0, 0, 0};
  std::string file;  ///< relative to OUTDIR, '/'-separated: "frames/000036/b_1_-2_3.drc"
  uint64_t vertices = 0, triangles = 0, bytes = 0;
  BBox bbox{};         ///< of the chunk's input float positions (values are floats)
  uint64_t xxh64 = 0;  ///< XXH64 (seed 0) of the file bytes; JSON: 16 lowercase hex digits
  std::vector<LodRecord> lod;  ///< coarser levels 1..N (mesh chunks with --lod only)
  bool operator==(const ChunkRecord&) const = default;
};

/// Coarser levels of a region of R×R×R bricks merged into one chunk per level (reconstruct
/// --lod N --lod-region R, io/job/lod_regions.h): bricks region·R .. region·R+R−1 per axis,
/// welded from their decoded level-0 chunks and simplified with only the region's outer border
/// kept, so any level welds with any level of a neighbouring region and with level-0 bricks.
/// JSON: an entry of the frame's "lod_regions" array (omitted when empty; readers that do not
/// know it draw level 0). A region's level k stands for all of its bricks' chunks.
struct RegionRecord {
  Index3 region{0, 0, 0};
  int bricks = 2;              ///< R, bricks per axis
  std::vector<LodRecord> lod;  ///< levels 1..N, files region_file_name(frame, region, level)
  bool operator==(const RegionRecord&) const = default;
};

struct FrameRecord {
  int64_t index = 0;
  std::string source;  ///< input path
  bool complete = false;
  std::optional<double> time;  ///< the input's time of the frame (.pvd timestep); JSON "time", omitted when none
  uint64_t particles = 0, dropped_outside_clip = 0, dropped_invalid = 0;
  /// The frame's grid. In memory always the effective one (read_manifest fills it from the
  /// top level when the JSON frame omits it); nullopt only for a frame that never had one.
  std::optional<Quantization> quantization;
  /// Vertex attributes every chunk of the frame carries (Draco generic attributes named by
  /// metadata), with the frame's quantization of each. JSON "attributes": omitted when empty
  /// (manifests without it read as no attributes).
  std::vector<AttributeQuantization> attributes;
  std::vector<ChunkRecord> chunks;   ///< sorted by brick, lexicographic (i, j, k)
  std::vector<Index3> empty_bricks;  ///< sorted lexicographic (i, j, k)
  /// Spray point chunks (--spray), one per owner brick holding spray: `vertices` is the point
  /// count, `triangles` 0, file "frames/<frame>/p_i_j_k.drc". JSON "points" (version 2),
  /// omitted when empty.
  std::vector<ChunkRecord> points;
  /// --lod-region: the merged coarser levels, sorted by region; mesh chunks then have no "lod".
  std::vector<RegionRecord> regions;
};

/// The region (floor(brick / R) per axis) holding `brick`.
Index3 region_of(const Index3& brick, int bricks);

/// Calls file(name) for every file a frame lists: each mesh chunk then its levels of detail,
/// the point chunks (and their levels), then the merged regions' levels.
template <class File>
void for_each_frame_file(const FrameRecord& f, File&& file) {
  for (const std::vector<ChunkRecord>* list : {&f.chunks, &f.points})
    for (const ChunkRecord& c : *list) {
      file(c.file);
      for (const LodRecord& l : c.lod) file(l.file);
    }
  for (const RegionRecord& r : f.regions)
    for (const LodRecord& l : r.lod) file(l.file);
}

/// The frame's mesh chunks with each region of f.regions at its level `levels[r]` (parallel to
/// f.regions; 0: the region's brick chunks themselves): a region at level k is one record
/// (brick = the region index, its level's file, counts, bbox and hash). `extent` (optional)
/// gets each record's bricks per axis (1 or R). Error(Stage::input) for a missing level.
std::vector<ChunkRecord> region_view(const FrameRecord& f, const std::vector<int>& levels,
                                     std::vector<int>* extent = nullptr);

/// Level `level` of chunk c as a plain record (brick and level's file, counts, bbox, hash; no
/// levels); level 0 is c itself without its levels. Error(Stage::input) when c lacks it.
ChunkRecord lod_chunk(const ChunkRecord& c, int level);
/// The coarsest level every mesh chunk (or, with regions, every region) of the frame has (0
/// without --lod).
int frame_lod_levels(const FrameRecord& f);

/// Everything in the manifest but the frames.
struct ManifestHeader {
  std::optional<std::string> units;    ///< e.g. "m"; JSON null when unknown
  std::optional<std::string> up_axis;  ///< "x" | "y" | "z"; JSON null when unknown
  std::optional<double> fps;           ///< JSON null when unknown
  Lattice lattice;
  int brick_cells = 32;
  std::string method;
  nlohmann::json parameters = nlohmann::json::object();  ///< any JSON object
};

struct Manifest {
  ManifestHeader header;
  std::vector<FrameRecord> frames;  ///< sorted by index, unique indices

  const FrameRecord* find_frame(int64_t index) const;
  /// The quantization every frame that has one shares (written top-level); nullopt otherwise.
  std::optional<Quantization> shared_quantization() const;
};

/// "<16 lowercase hex>" of XXH64(parameters.dump(), seed 0); dump() sorts keys -> canonical.
std::string parameters_hash(const nlohmann::json& parameters);
std::string hex16(uint64_t v);

/// nlohmann ADL hooks. from_json throws Error(Stage::input, "manifest: <field>: <problem>")
/// for a wrong format/version, missing or mistyped fields, bad hashes or unsafe chunk paths.
void to_json(nlohmann::json& j, const Manifest& m);
void from_json(const nlohmann::json& j, Manifest& m);

/// Reads and validates; errors are Error(Stage::input, "<path>: <problem>") on one line.
Manifest read_manifest(const std::filesystem::path& path);
/// Serializes (sorted frames/chunks) and writes with write_file_atomic.
void write_manifest_atomic(const std::filesystem::path& path, const Manifest& m);

}  // namespace surfstream
