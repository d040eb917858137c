// cache_lock.h — the cache's writer lock: an exclusive POSIX record lock (fcntl F_SETLKW) on
// OUTDIR/manifest.json itself, held while a writer re-reads it, adds its frame and renames the
// new manifest over it. Writers replace the file while holding the lock, so a lock is valid
// only once the locked file is still the one the name points to (same device and inode; else
// it retries on the new file). fcntl locks work across processes and machines on NFS (v3 with
// lockd, v4) and on Lustre/GPFS mounted with locking; flock() is not used. No extra file.
// POSIX locks belong to the process and go with ANY close of the file: while locked, the
// manifest is read only through read(). Cost: open + lock + two stats per manifest write.
#pragma once
#include <filesystem>

#include "io/manifest.h"

namespace surfstream {

class ManifestLock {
 public:
  /// Blocks until `manifest` (which must exist) is locked; Error(Stage::output) on failure.
  explicit ManifestLock(const std::filesystem::path& manifest);
  ~ManifestLock();
  ManifestLock(const ManifestLock&) = delete;
  ManifestLock& operator=(const ManifestLock&) = delete;
  /// The locked manifest, parsed through the locked descriptor (opening the file again and
  /// closing it would release the process's fcntl locks on it). Error(Stage::input) if bad.
  Manifest read() const;

 private:
  int fd_ = -1;
};

/// Writes `m` to `path` only if no file is there (a complete temp file hard-linked to the name:
/// atomic on NFS too). False when `path` already existed (nothing written).
bool create_manifest_exclusive(const std::filesystem::path& path, const Manifest& m);

}  // namespace surfstream
