// raw_mesh_spill.h — the mesh-smoothing pass's spill file (RawMeshSpill, mesh_smoothing_pass.h):
// each brick's raw-mesh record is zstd-compressed and appended to one file in the work
// directory, with an xxh64 of the record, located by an in-memory index. Reads are pread()s, so
// any number of threads may read at once; writes take a lock. The file is removed on
// destruction (unless keep_work). Cost: one zstd frame per spilled brick each way.
#pragma once
#include <filesystem>
#include <mutex>
#include <string>
#include <vector>

#include "engine/pipeline/mesh_smoothing_pass.h"

namespace surfstream {

class RawMeshSpillFile final : public RawMeshSpill {
 public:
  /// The file is created in work_dir (made if missing) on the first write.
  /// `file_name`: the spill file's name in work_dir (distinct for stores alive at once).
  RawMeshSpillFile(std::filesystem::path work_dir, size_t bricks, int zstd_level = 1,
                   bool keep_work = false, std::string file_name = "raw_meshes.smr");
  ~RawMeshSpillFile() override;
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
