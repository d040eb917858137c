// journal.h — the per-frame record of finished bricks that makes a run resumable.
// OUTDIR/journal/<frame>.jsonl gets one JSON line per finished brick (its chunk record, or
// "empty"), appended after the chunk file is in place; a resumed run skips every brick whose
// line parses and whose chunk still matches its size and xxh64. Removed once the frame is
// complete in the manifest. A torn last line (kill -9 mid-write) is ignored.
#pragma once
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>

#include "io/manifest.h"

namespace surfstream {

struct JournalEntry {
  Index3 brick{0, 0, 0};
  std::optional<ChunkRecord> chunk;  ///< nullopt: the brick produced no triangles
};

class FrameJournal {
 public:
  /// `tag` names a shard's own journal: journal/<frame><tag>.jsonl (io/job/shard.h).
  FrameJournal(const std::filesystem::path& outdir, int64_t frame, const std::string& tag = {});
  ~FrameJournal();
  FrameJournal(const FrameJournal&) = delete;
  FrameJournal& operator=(const FrameJournal&) = delete;

  /// Entries of an earlier run whose chunk files are intact, keyed by pack_index3(brick); a
  /// chunk line counts only when it names its brick's own file (chunk_file_name) with a finite
  /// bbox.
  std::map<uint64_t, JournalEntry> load_valid() const;
  /// Appends one line (opens the file on first use). Not fsynced: it is ordered after the
  /// chunk's rename, which is what a process crash needs; power loss is covered by the
  /// xxh64 check on resume.
  void append(const JournalEntry& e);
  /// Deletes the journal (after the frame is complete).
  void remove();
  size_t appended() const { return appended_; }

 private:
  std::filesystem::path outdir_, path_;
  int64_t frame_ = 0;
  int fd_ = -1;
  size_t appended_ = 0;
};

}  // namespace surfstream
