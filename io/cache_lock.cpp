// The cache's writer lock. See cache_lock.h.
#include "io/cache_lock.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "engine/error.h"

namespace surfstream {

CacheLock::CacheLock(const std::filesystem::path& outdir) {
  const std::filesystem::path p = outdir / kCacheLockFileName;
  fd_ = ::open(p.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0)
    throw Error(Stage::output, p.string() + ": cannot open lock file: " + std::strerror(errno));
  struct flock l {};
  l.l_type = F_WRLCK;
  l.l_whence = SEEK_SET;
  while (::fcntl(fd_, F_SETLKW, &l) != 0) {
    if (errno == EINTR) continue;
    const int e = errno;
    ::close(fd_);
    fd_ = -1;
    throw Error(Stage::output, p.string() + ": cannot lock: " + std::strerror(e));
  }
}

CacheLock::~CacheLock() {
  if (fd_ >= 0) ::close(fd_);  // closing releases the record lock
}

}  // namespace surfstream
