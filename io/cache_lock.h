// cache_lock.h — the cache's writer lock: an exclusive POSIX record lock (fcntl F_SETLKW) on
// OUTDIR/.manifest.lock, held while a writer re-reads manifest.json, adds its frame and renames
// the new manifest over it. fcntl locks work across processes and across machines on NFS (v3
// with lockd, v4 natively) and on Lustre/GPFS mounted with locking; flock() is not used (it
// is local-only on some NFS clients). The lock file is empty and never removed. Cost: one
// open + lock syscall per manifest write.
#pragma once
#include <filesystem>

namespace surfstream {

class CacheLock {
 public:
  /// Blocks until the lock on `outdir`/.manifest.lock is held; Error(Stage::output) on failure.
  explicit CacheLock(const std::filesystem::path& outdir);
  ~CacheLock();
  CacheLock(const CacheLock&) = delete;
  CacheLock& operator=(const CacheLock&) = delete;

 private:
  int fd_ = -1;
};

inline constexpr const char* kCacheLockFileName = ".manifest.lock";

}  // namespace surfstream
