#include "io/atomic_file.h"
#include "io/crash_point.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <streambuf>
#include <string>
#include <vector>

#include "engine/error.h"

namespace surfstream {

namespace {

std::atomic<uint64_t> g_counter{0};

[[noreturn]] void fail(const std::filesystem::path& path, int err) {
  throw Error(Stage::output, path.string() + ": " + std::strerror(err));
}

/// Owns the temp file until commit(); the destructor removes it unless committed.
class TempFile {
 public:
  explicit TempFile(const std::filesystem::path& target) : target_(target) {
    std::filesystem::path dir = target.parent_path();
    std::string name = target.filename().string() + ".tmp." + std::to_string(::getpid()) + "." +
                       std::to_string(g_counter.fetch_add(1));
    tmp_ = dir.empty() ? std::filesystem::path(name) : dir / name;
    fd_ = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd_ < 0) fail(target_, errno);
  }
  ~TempFile() {
    if (fd_ >= 0) ::close(fd_);
    if (!committed_) ::unlink(tmp_.c_str());
  }
  TempFile(const TempFile&) = delete;
  TempFile& operator=(const TempFile&) = delete;

  /// Writes everything or returns the errno of the failure (0 on success).
  int write_all(const void* data, size_t n) {
    const char* p = static_cast<const char*>(data);
    while (n > 0) {
      ssize_t w = ::write(fd_, p, n);
      if (w < 0) {
        if (errno == EINTR) continue;
        return errno;
      }
      if (w == 0) return EIO;
      p += w;
      n -= size_t(w);
    }
    return 0;
  }

  void commit(Sync sync = Sync::now) {
    if (sync == Sync::now && ::fsync(fd_) != 0) fail(target_, errno);
    const int fd = fd_;
    fd_ = -1;
    if (::close(fd) != 0) fail(target_, errno);
    if (target_.filename() == "manifest.json") crash_point("manifest");
    if (target_.extension() == ".vdb") crash_point("vdb");
    if (::rename(tmp_.c_str(), target_.c_str()) != 0) fail(target_, errno);
    committed_ = true;
    if (sync == Sync::deferred) return;
    std::filesystem::path dir = target_.parent_path();
    if (dir.empty()) dir = ".";
    int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd >= 0) {  // the data is in place; a failed directory fsync is reported
      const int rc = ::fsync(dfd);
      const int err = errno;
      ::close(dfd);
      if (rc != 0 && err != EINVAL) fail(target_, err);
    }
  }

  const std::filesystem::path& target() const { return target_; }
  const std::filesystem::path& temp() const { return tmp_; }

 private:
  std::filesystem::path target_, tmp_;
  int fd_ = -1;
  bool committed_ = false;
};

/// Buffered streambuf writing into a TempFile, remembering the first errno.
class FdBuf : public std::streambuf {
 public:
  explicit FdBuf(TempFile& f) : f_(f), buf_(1 << 20) { setp(buf_.data(), buf_.data() + buf_.size()); }
  int error() const { return err_; }
  int flush_all() {
    if (err_ == 0 && pptr() > pbase()) err_ = f_.write_all(pbase(), size_t(pptr() - pbase()));
    setp(buf_.data(), buf_.data() + buf_.size());
    return err_;
  }

 protected:
  int_type overflow(int_type ch) override {
    if (flush_all() != 0) return traits_type::eof();
    if (!traits_type::eq_int_type(ch, traits_type::eof())) {
      *pptr() = traits_type::to_char_type(ch);
      pbump(1);
    }
    return traits_type::not_eof(ch);
  }
  std::streamsize xsputn(const char* s, std::streamsize n) override {
    if (n >= std::streamsize(buf_.size())) {
      if (flush_all() != 0) return 0;
      err_ = f_.write_all(s, size_t(n));
      return err_ == 0 ? n : 0;
    }
    return std::streambuf::xsputn(s, n);
  }
  int sync() override { return flush_all() == 0 ? 0 : -1; }

 private:
  TempFile& f_;
  std::vector<char> buf_;
  int err_ = 0;
};

}  // namespace

void write_file_atomic(const std::filesystem::path& path, std::span<const uint8_t> bytes,
                       Sync sync) {
  TempFile f(path);
  if (int err = f.write_all(bytes.data(), bytes.size())) fail(path, err);
  f.commit(sync);
}

void sync_filesystem(const std::filesystem::path& dir) {
  int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) fail(dir, errno);
  const int rc = ::syncfs(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0) fail(dir, err);
}

void write_file_atomic(const std::filesystem::path& path, std::string_view text) {
  write_file_atomic(path, std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(text.data()),
                                                   text.size()));
}

void write_file_atomic(const std::filesystem::path& path,
                       const std::function<void(std::ostream&)>& fill) {
  TempFile f(path);
  FdBuf sb(f);
  std::ostream os(&sb);
  try {
    fill(os);
  } catch (...) {
    if (sb.error() != 0) fail(path, sb.error());  // report the real cause (ENOSPC, ...)
    throw;
  }
  os.flush();
  if (int err = sb.flush_all()) fail(path, err);
  if (!os) throw Error(Stage::output, path.string() + ": write failed");
  f.commit();
}

void write_file_atomic_by_name(const std::filesystem::path& path,
                               const std::function<void(const std::filesystem::path&)>& produce) {
  TempFile f(path);
  produce(f.temp());
  f.commit();  // fsyncs the same inode through its own descriptor, then renames
}

bool is_atomic_temp_name(const std::string& name) {
  const size_t p = name.rfind(".tmp.");
  if (p == std::string::npos) return false;
  const std::string rest = name.substr(p + 5);
  const size_t dot = rest.find('.');
  if (dot == std::string::npos || dot == 0 || dot + 1 >= rest.size()) return false;
  for (size_t i = 0; i < rest.size(); ++i)
    if (i != dot && !(rest[i] >= '0' && rest[i] <= '9')) return false;
  return true;
}

}  // namespace surfstream
