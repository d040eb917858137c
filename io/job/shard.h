// shard.h — one frame split across processes (--shard I/N, Slurm arrays, mpirun ranks) into one
// cache, byte-identical to a single process. Every shard reads and bins the whole frame (same
// bins, quantization and counts everywhere), orders the source's bricks by Morton code and cuts
// them into N contiguous ranges balanced by binned particles plus a per-brick share (meshing
// and encoding follow the surface), computes only its
// range, and writes its chunks plus a fragment OUTDIR/shards/<frame>.<I>-of-<N>.json (a
// manifest holding the frame with its own chunks). The writer that finds all N fragments under
// the cache lock (cache_lock.h) composes the frame into manifest.json; `surfstream merge` does
// the same by hand. Cost per shard: the whole read + bin, 1/N of the bricks (docs/cluster.md).
#pragma once
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "io/chunk_cache.h"
#include "io/job/settings.h"

namespace surfstream {

class SpillBins;

struct ShardSpec {
  int index = 0, count = 0;  ///< count 0: not sharded
  bool on() const { return count > 0; }
  /// The shard's journal tag: ".I-of-N".
  std::string tag() const;
};

/// "I/N" (0 ≤ I < N ≤ 65536), or "auto": the Slurm array task ((ID − MIN) / STEP of
/// SLURM_ARRAY_TASK_COUNT), else the mpirun rank (OMPI_COMM_WORLD_RANK / _SIZE, PMI_RANK /
/// PMI_SIZE). Error(Stage::settings) on anything else.
ShardSpec parse_shard(const std::string& text);

/// The job's shard: --shard, else under mpirun with more than one rank the rank's; refuses
/// (one line, Error(Stage::settings)) what cannot be sharded: cross-frame state (--temporal,
/// --spray hysteresis, apkg07's carry over several frames), --field-vdb, --merged, --overwrite.
ShardSpec resolve_shard(const ReconstructOptions& o, const JobSettings& s);

/// The partition itself: per brick of `bricks` (ascending by pack_index3), the shard of
/// `count` computing it, from the bins' keys (ascending) and particle totals.
std::vector<int> brick_shards(const std::vector<Index3>& bricks,
                              const std::vector<uint64_t>& keys,
                              const std::vector<uint32_t>& totals, int count);
/// Per brick of bins.bricks(): whether `shard` computes it. The same on every shard.
std::vector<bool> shard_bricks(const SpillBins& bins, const ShardSpec& shard);

/// OUTDIR/shards/<frame 6 digits>.<I>-of-<N>.json
std::filesystem::path fragment_path(const std::filesystem::path& outdir, int64_t frame,
                                    const ShardSpec& shard);
/// Whether the shard's fragment of `frame` exists and was made with `header`'s parameters.
bool fragment_done(const std::filesystem::path& outdir, const ManifestHeader& header,
                   int64_t frame, const ShardSpec& shard);
/// Writes the shard's fragment (atomically), then completes the frame in manifest.json when
/// every shard's fragment is there. Returns whether this call completed it. `region_budget`:
/// the bytes the composer's merged levels (--lod-region) may take in flight.
bool complete_shard_frame(ChunkCacheWriter& cache, const FrameRecord& rec,
                          const ShardSpec& shard, uint64_t region_budget);
/// After the shard's fragment of `frame` is written (or found on resuming): under MPI every
/// rank meets at a barrier and rank 0 composes; else compose_shard_frame.
bool finish_shard_frame(ChunkCacheWriter& cache, int64_t frame, const ShardSpec& shard,
                        uint64_t region_budget);
/// Completes `frame` from its N fragments if all are present (under the cache lock). With
/// --lod-region (the header's "lod_region") the composer builds the merged levels from the
/// composed frame's chunk files (a region needs bricks of several shards): they depend only on
/// those files, so they are the bytes one process writes.
bool compose_shard_frame(ChunkCacheWriter& cache, int64_t frame, int count,
                         uint64_t region_budget);

struct MergeReport {
  size_t frames = 0;                 ///< frames composed into manifest.json
  std::vector<std::string> missing;  ///< "frame F: shards a, b of N missing"
};
/// `surfstream merge OUTDIR`: composes every frame whose fragments are all present.
/// Error(Stage::input) when OUTDIR holds no fragment or fragments of other parameters.
MergeReport merge_shards(const std::filesystem::path& outdir);

}  // namespace surfstream
