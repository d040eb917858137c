// The raw-mesh spill file. See record_spill_file.h.
#include "io/record_spill_file.h"

#include <cerrno>
#include <cstring>
#include <fcntl.h>
#include <unistd.h>
#include <xxhash.h>
#include <zstd.h>

#include "engine/error.h"

namespace surfstream {
namespace fs = std::filesystem;

RecordSpillFile::RecordSpillFile(fs::path work_dir, size_t bricks, int zstd_level,
                                   bool keep_work, std::string file_name)
    : dir_(std::move(work_dir)), level_(zstd_level), keep_(keep_work), extents_(bricks) {
  path_ = dir_ / file_name;
}

RecordSpillFile::~RecordSpillFile() {
  if (fd_ >= 0) ::close(fd_);
  if (fd_ >= 0 && !keep_) {
    std::error_code ec;
    fs::remove(path_, ec);
    if (created_dir_) fs::remove(dir_, ec);  // only if empty: never deletes a user's files
  }
}

uint64_t RecordSpillFile::write(size_t i, std::span<const uint8_t> record) {
  std::vector<uint8_t> comp(ZSTD_compressBound(record.size()));
  const size_t c = ZSTD_compress(comp.data(), comp.size(), record.data(), record.size(), level_);
  if (ZSTD_isError(c)) throw Error(Stage::output, std::string("zstd: ") + ZSTD_getErrorName(c));
  Extent e;
  e.size = c;
  e.raw_size = record.size();
  e.hash = XXH64(record.data(), record.size(), 0);
  std::lock_guard<std::mutex> lock(mutex_);
  if (fd_ < 0) {
    std::error_code ec;
    if (!fs::exists(dir_, ec)) {
      fs::create_directories(dir_, ec);
      if (ec) throw Error(Stage::output, dir_.string() + ": cannot create work directory: " +
                                             ec.message());
      created_dir_ = true;
    }
    fd_ = ::open(path_.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd_ < 0)
      throw Error(Stage::output, path_.string() + ": cannot create spill file: " +
                                     std::strerror(errno));
  }
  e.offset = end_;
  size_t done = 0;
  while (done < c) {
    const ssize_t w = ::pwrite(fd_, comp.data() + done, c - done, off_t(e.offset + done));
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0)
      throw Error(Stage::output, path_.string() + ": spill write failed: " +
                                     std::strerror(w < 0 ? errno : EIO));
    done += size_t(w);
  }
  end_ += c;
  extents_[i] = e;
  return c;
}

void RecordSpillFile::read(size_t i, std::vector<uint8_t>& record) const {
  const Extent& e = extents_[i];
  std::vector<uint8_t> comp(e.size);
  size_t done = 0;
  while (done < e.size) {
    const ssize_t r = ::pread(fd_, comp.data() + done, e.size - done, off_t(e.offset + done));
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0)
      throw Error(Stage::input, path_.string() + ": spill read failed at byte " +
                                    std::to_string(e.offset));
    done += size_t(r);
  }
  record.resize(e.raw_size);
  const size_t d = ZSTD_decompress(record.data(), record.size(), comp.data(), comp.size());
  if (ZSTD_isError(d) || d != e.raw_size || XXH64(record.data(), record.size(), 0) != e.hash)
    throw Error(Stage::input, path_.string() + ": corrupt spill record at byte " +
                                  std::to_string(e.offset));
}

}  // namespace surfstream
