// The cache's writer lock. See cache_lock.h.
#include "io/cache_lock.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>

#include "engine/error.h"
#include "io/crash_point.h"

namespace surfstream {
namespace {
std::atomic<uint64_t> g_create_counter{0};
}

ManifestLock::ManifestLock(const std::filesystem::path& p) {
  for (;;) {
    fd_ = ::open(p.c_str(), O_RDWR | O_CLOEXEC);
    if (fd_ < 0)
      throw Error(Stage::output, p.string() + ": cannot open to lock: " + std::strerror(errno));
    struct flock l {};
    l.l_type = F_WRLCK;
    l.l_whence = SEEK_SET;
    int rc;
    while ((rc = ::fcntl(fd_, F_SETLKW, &l)) != 0 && errno == EINTR) {
    }
    if (rc != 0) {
      const int e = errno;
      ::close(fd_);
      fd_ = -1;
      throw Error(Stage::output, p.string() + ": cannot lock: " + std::strerror(e));
    }
    struct stat held {}, now {};
    if (::fstat(fd_, &held) == 0 && ::stat(p.c_str(), &now) == 0 && held.st_dev == now.st_dev &&
        held.st_ino == now.st_ino)
      return;  // the current manifest
    ::close(fd_);  // replaced while we waited: lock the new one
    fd_ = -1;
  }
}

Manifest ManifestLock::read() const {
  std::string text;
  char buf[1 << 16];
  for (off_t at = 0;;) {
    const ssize_t n = ::pread(fd_, buf, sizeof(buf), at);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw Error(Stage::input, std::string("manifest: read failed: ") + std::strerror(errno));
    if (n == 0) break;
    text.append(buf, size_t(n));
    at += n;
  }
  Manifest m;
  try {
    from_json(nlohmann::json::parse(text), m);
  } catch (const nlohmann::json::exception& e) {
    throw Error(Stage::input, std::string("manifest: ") + e.what());
  }
  return m;
}

ManifestLock::~ManifestLock() {
  if (fd_ >= 0) ::close(fd_);  // closing releases the record lock
}

bool create_manifest_exclusive(const std::filesystem::path& path, const Manifest& m) {
  // Named like write_file_atomic's temp files, so an interrupted creation is cleaned later.
  const std::filesystem::path tmp =
      path.parent_path() / (path.filename().string() + ".tmp." + std::to_string(::getpid()) +
                            "." + std::to_string(900000000 + g_create_counter.fetch_add(1)));
  write_manifest_atomic(tmp, m);
  crash_point("manifest");  // counted like every manifest.json write (io/crash_point.h)
  const int rc = ::link(tmp.c_str(), path.c_str());
  const int e = errno;
  ::unlink(tmp.c_str());
  if (rc == 0) return true;
  if (e == EEXIST) return false;
  throw Error(Stage::output, path.string() + ": cannot create: " + std::strerror(e));
}

}  // namespace surfstream
