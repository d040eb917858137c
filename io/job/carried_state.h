// carried_state.h — the job's persisted cross-frame state: named sections of bytes (one per
// carrier: the --temporal position filter, later spray hysteresis, ...) written after a frame's
// bricks and before the manifest marks the frame complete, as OUTDIR/state/frame_<index>.state
// (header: magic, frame index, hash of the parameters the state depends on, sizes, xxh64 of the
// zstd payload). Replaced atomically; the previous frame's file goes only once the new frame is
// complete, so --resume always finds the state of the last completed frame. Cost: one zstd pass
// and one fsync per frame. A damaged or missing file is a one-line Error(Stage::resume).
#pragma once
#include <cstdint>
#include <filesystem>
#include <map>
#include <span>
#include <string>
#include <vector>

namespace surfstream {

inline constexpr const char* kStateDirName = "state";

/// The state carried from frame `frame` to the next one.
struct CarriedState {
  int64_t frame = 0;         ///< the frame whose end this state describes
  uint64_t params_hash = 0;  ///< hash of the parameters the state depends on
  std::map<std::string, std::vector<uint8_t>> sections;  ///< carrier name → its bytes
  /// Uncompressed bytes of all sections.
  uint64_t raw_bytes() const;
};

/// OUTDIR/state/frame_<frame>.state
std::filesystem::path carried_state_path(const std::filesystem::path& outdir, int64_t frame);

/// The file's bytes (deterministic: sections in name order, zstd level 3).
std::vector<uint8_t> encode_carried_state(const CarriedState& s);
/// Parses and checks a file's bytes; Error(Stage::resume) "<what>: …" when damaged.
CarriedState decode_carried_state(std::span<const uint8_t> bytes, const std::string& what);

/// Writes OUTDIR/state/frame_<s.frame>.state atomically and durably (fsync before return);
/// returns the file's size.
uint64_t write_carried_state(const std::filesystem::path& outdir, const CarriedState& s);

/// Reads frame `frame`'s state; Error(Stage::resume) naming the file when it is missing,
/// damaged, of another frame or of other parameters (`params_hash`).
CarriedState read_carried_state(const std::filesystem::path& outdir, int64_t frame,
                                uint64_t params_hash);

/// Removes every state file (and stale temp file) in OUTDIR/state except frame `keep`'s.
void remove_other_carried_states(const std::filesystem::path& outdir, int64_t keep);

/// Removes the state files (frame_<k>.state, nothing else) of the frames k < `keep` (shards:
/// other shards' files of later frames and their temp files stay).
void remove_older_carried_states(const std::filesystem::path& outdir, int64_t keep);

/// Disk the state directory can need at once for `raw_bytes` of state: two frames' files,
/// uncompressed bound (for the free-space check).
inline uint64_t carried_state_disk_bound(uint64_t raw_bytes) { return 2 * raw_bytes + 8192; }

}  // namespace surfstream
