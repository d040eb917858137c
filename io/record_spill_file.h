// record_spill_file.h — the engine's record spill (RecordSpill, engine/record_spill.h) as a
// file: the mesh pass's raw-mesh records and the per-particle quantities' records are each
// zstd-compressed and appended to one file in the work directory, with an xxh64 of the record,
// located by an in-memory index. Reads are pread()s, so any number of threads may read at
// once; writes take a lock. The file is removed on destruction (unless keep_work). Cost: one
// zstd frame per spilled record each way.
#pragma once
#include <filesystem>
#include <mutex>
#include <string>
#include <vector>

#include "engine/record_spill.h"

namespace surfstream {

class RecordSpillFile final : public RecordSpill {
 public:
  /// The file is created in work_dir (made if missing) on the first write.
  /// `file_name`: the spill file's name in work_dir (distinct for stores alive at once).
  RecordSpillFile(std::filesystem::path work_dir, size_t bricks, int zstd_level = 1,
                   bool keep_work = false, std::string file_name = "raw_meshes.smr");
  ~RecordSpillFile() override;
  uint64_t write(size_t i, std::span<const uint8_t> record) override;
  void read(size_t i, std::vector<uint8_t>& record) const override;

 private:
  struct Extent {
    uint64_t offset = 0, size = 0, raw_size = 0, hash = 0;
  };
  std::filesystem::path dir_, path_;
  int level_;
  bool keep_;
  bool created_dir_ = false;
  int fd_ = -1;
  uint64_t end_ = 0;
  std::vector<Extent> extents_;
  std::mutex mutex_;
};

}  // namespace surfstream
