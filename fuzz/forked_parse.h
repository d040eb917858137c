// forked_parse.h — the fuzz harness for readers built on an uninstrumented library (Debian's
// libopenvdb, libhdf5): each input is parsed in a fork()ed child, and a child that dies inside the
// library is counted and saved (<artifact_prefix><crash_prefix><xxh64> + .log), not a failure;
// a child that dies in our code is re-run in process so libFuzzer reports it (and fails).
// "Inside the library": a nonzero call marker (the reader stores it while it calls the library),
// or, with Library::crash_by_frame, a top stack frame in the library. A leak is the library's when
// its allocation's first frame is. Survived inputs are re-run in process (coverage, leak check).
// At exit: "<target>: <name> crashes: N inputs, K distinct" (fuzz/run_all.sh reads it).
// SURFSTREAM_FUZZ_SELFTEST=ours|library makes the parse crash outside / inside the library (the
// harness's own test, fuzz/run_all.sh --quick). Cost: one fork per accepted input.
#pragma once
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/wait.h>
#include <unistd.h>
#include <xxhash.h>

#include <sanitizer/allocator_interface.h>
#include <sanitizer/lsan_interface.h>

#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

extern "C" void __sanitizer_set_death_callback(void (*callback)(void));
extern "C" void __sanitizer_print_stack_trace(void);

namespace surfstream::fuzz::forked {

struct Library {
  const char* target = "";        // "fuzz_vdb_points"
  const char* name = "";          // "OpenVDB"
  const char* crash_prefix = "";  // "openvdb-crash-"
  std::vector<const char*> frames;    // substrings of a stack frame that is the library's (or its deps')
  std::vector<const char*> prefixes;  // or prefixes of its function names ("H5")
  const char* (*call_name)(int) = nullptr;  // the call marker's meaning; nullptr: no marker
  bool crash_by_frame = false;  // a crash whose top frame is the library's counts as its own
  // LeakSanitizer run in the child on what the input left allocated (~0.1 s per input): off for a
  // library that keeps global free lists (libhdf5), whose inputs are leak-checked in process only.
  bool child_leak_check = true;
};

enum Selftest { kSelftestNone = 0, kSelftestOurs = 1, kSelftestLibrary = 2 };

namespace detail {
constexpr int kSanitizerExit = 86;
constexpr int kLeakExit = 87;
constexpr int kChildSeconds = 8;
constexpr int kLeakCheck = 100;  // the call marker while the child runs its leak check
constexpr long kChildRssLimitKb = 2L << 20;  // 2 GiB

struct Shared {
  volatile int call;  // the reader's call marker, 0 outside the library
};

struct Stats {
  const Library* lib = nullptr;
  uint64_t leak_check_failures = 0, slow_children = 0;
  std::set<uint64_t> inputs;  // xxh64 of each input that crashed the library (libFuzzer may run one twice)
  std::map<std::string, uint64_t> by_signature;
  ~Stats() {
    if (!lib) return;
    std::fprintf(stderr, "%s: %s crashes: %llu inputs, %zu distinct\n", lib->target, lib->name,
                 static_cast<unsigned long long>(inputs.size()), by_signature.size());
    if (slow_children)
      std::fprintf(stderr, "%s: %llu children timed out in surfstream code, not reproduced in process\n", lib->target,
                   static_cast<unsigned long long>(slow_children));
    if (leak_check_failures)
      std::fprintf(stderr, "%s: %llu inputs not leak-checked (the child's leak check timed out)\n", lib->target,
                   static_cast<unsigned long long>(leak_check_failures));
    for (const auto& [sig, n] : by_signature)
      std::fprintf(stderr, "%s:   %llu x %s\n", lib->target, static_cast<unsigned long long>(n), sig.c_str());
  }
};

struct State {
  Library lib;
  Shared* shared = nullptr;
  std::string artifact_prefix = "./";
  Selftest selftest = kSelftestNone;
  Stats* stats = nullptr;
};
inline State& state() {
  static State s;
  return s;
}

inline const char* call_name(int c) {
  if (c == kLeakCheck) return "the child's leak check";
  if (c == 0 || !state().lib.call_name) return c == 0 ? "surfstream code" : "a library call";
  return state().lib.call_name(c);
}

inline void child_death() { _exit(kSanitizerExit); }

inline void child_signal(int sig) {
  char msg[200];
  const int c = state().shared ? state().shared->call : 0;
  const int n = std::snprintf(msg, sizeof msg, "==child== deadly signal %d (%s) in %s\n", sig, strsignal(sig),
                              call_name(c));
  if (n > 0) (void)!::write(2, msg, size_t(n));
  __sanitizer_print_stack_trace();
  ::signal(sig, SIG_DFL);
  ::raise(sig);
  _exit(128 + sig);
}

inline long child_rss_kb(pid_t pid) {
  char p[64];
  std::snprintf(p, sizeof p, "/proc/%d/statm", int(pid));
  std::FILE* f = std::fopen(p, "r");
  if (!f) return 0;
  long size = 0, rss = 0;
  const int got = std::fscanf(f, "%ld %ld", &size, &rss);
  std::fclose(f);
  return got == 2 ? rss * (sysconf(_SC_PAGESIZE) / 1024) : 0;
}

inline std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

inline void write_bytes(const std::string& path, const void* data, size_t size) {
  std::ofstream out(path, std::ios::binary);
  out.write(static_cast<const char*>(data), std::streamsize(size));
}

// "kind | top frame" from the child's log: the sanitizer's ERROR line (or our signal line) and the
// first stack frame outside libc, libstdc++'s templates and the sanitizer runtime.
inline std::pair<std::string, std::string> summarize(const std::string& log, const std::string& fallback) {
  std::string kind = fallback, frame = "?";
  std::istringstream in(log);
  std::string line;
  bool in_report = false;
  while (std::getline(in, line)) {
    if (!in_report) {
      size_t e = line.find("ERROR: ");
      if (e == std::string::npos) e = line.find("runtime error: ");
      if (e == std::string::npos) e = line.find("deadly signal");
      if (e == std::string::npos) continue;
      // Without addresses and sizes, so one bug gives one signature.
      std::string k;
      for (size_t i = e; i < line.size() && k.size() < 100; ++i) {
        const char c = line[i];
        if (std::isxdigit(static_cast<unsigned char>(c)) && (std::isdigit(static_cast<unsigned char>(c)) ||
                                                             (!k.empty() && k.back() == 'N'))) {
          if (k.empty() || k.back() != 'N') k += 'N';
          if (c == '0' && i + 1 < line.size() && line[i + 1] == 'x') ++i;
        } else {
          k += c;
        }
      }
      kind = k;
      const size_t on = kind.find(" on ");  // drop "on address ..."
      if (on != std::string::npos) kind.resize(on);
      in_report = true;
      continue;
    }
    // "    #N 0xADDR in function file:line" or "    #N 0xADDR  (/lib/libx.so+0xOFF)"
    const size_t hash = line.find_first_not_of(' ');
    if (hash == std::string::npos || line[hash] != '#') continue;
    const size_t addr = line.find(" 0x", hash);
    if (addr == std::string::npos) continue;
    const size_t rest = line.find_first_not_of(' ', line.find(' ', addr + 1));
    if (rest == std::string::npos) continue;
    std::string f = line.substr(rest);
    if (f.compare(0, 3, "in ") == 0) f = f.substr(3);
    static const char* skip[] = {"__sanitizer", "__asan", "__ubsan", "__lsan", "__interceptor", "__GI_", "raise",
                                 "abort", "libc.so", "child_signal", "__restore_rt", "killpg", "pthread_kill",
                                 "__pthread_kill", "operator new", "malloc", "calloc", "realloc", "posix_memalign",
                                 "aligned_alloc", "surfstream::fuzz::forked::"};
    bool skipped = false;
    for (const char* s : skip) skipped = skipped || f.compare(0, std::strlen(s), s) == 0;
    skipped = skipped || f == "free" || f.compare(0, 5, "free ") == 0 || f.compare(0, 5, "__mem") == 0 ||
              f.compare(0, 5, "__str") == 0 || f.find("sysdeps/") != f.npos;  // the allocator, libc's string ops
    skipped = skipped || f.find("libc.so") != f.npos || f.compare(0, 5, "std::") == 0;  // runtime, libstdc++
    if (skipped) continue;
    // "function (module+0xoffset)": the function is enough (one signature per function), unless the
    // module is the library's: then "function (libname)" keeps it recognisable.
    const size_t module = f.find(" (/");
    if (module != std::string::npos && module > 0 && f[0] != '(') {
      std::string lib_of;
      for (const char* l : state().lib.frames)
        if (f.find(l, module) != std::string::npos) lib_of = l;
      f.resize(module);
      if (!lib_of.empty()) f += " (" + lib_of + ")";
    }
    const size_t build_id = f.find(" (BuildId");
    if (build_id != std::string::npos) f.resize(build_id);
    frame = f.substr(0, 160);
    break;
  }
  return {kind, frame};
}

inline bool library_frame(const std::string& frame) {
  for (const char* l : state().lib.frames)
    if (frame.find(l) != std::string::npos) return true;
  for (const char* p : state().lib.prefixes)
    if (frame.compare(0, std::strlen(p), p) == 0) return true;
  return false;
}

}  // namespace detail

/// Call from LLVMFuzzerInitialize. Returns the call marker the reader should store into (a shared
/// page, so the parent sees the child's last value).
inline volatile int* initialize(int* argc, char*** argv, Library lib) {
  detail::State& s = detail::state();
  s.lib = std::move(lib);
  for (int i = 1; i < *argc; ++i)
    if (std::strncmp((*argv)[i], "-artifact_prefix=", 17) == 0) s.artifact_prefix = (*argv)[i] + 17;
  if (const char* t = std::getenv("SURFSTREAM_FUZZ_SELFTEST"))
    s.selftest = std::strcmp(t, "ours") == 0 ? kSelftestOurs : std::strcmp(t, "library") == 0 ? kSelftestLibrary
                                                                                                : kSelftestNone;
  void* page = ::mmap(nullptr, 4096, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
  if (page == MAP_FAILED) std::abort();
  s.shared = static_cast<detail::Shared*>(page);
  static detail::Stats stats;  // prints the summary at exit
  stats.lib = &s.lib;
  s.stats = &stats;
  return &s.shared->call;
}

/// The selftest the environment asked for (the parse function applies it).
inline Selftest selftest() { return detail::state().selftest; }

namespace detail {
// The child: one fork()ed process parses inputs one after another (a fork per input costs ~50 ms of
// CPU with a sanitized parent) until one kills it; the next input forks a new one. Per input the
// parent sends the path's length and bytes on `cmd`, the child truncates its log (its stderr),
// parses, and answers one byte on `reply`.
struct Child {
  pid_t pid = -1;
  int cmd = -1, reply = -1;
  std::string log_path;
};
inline Child& child() {
  static Child c;
  return c;
}

inline bool read_all(int fd, void* p, size_t n) {
  auto* b = static_cast<char*>(p);
  while (n) {
    const ssize_t r = ::read(fd, b, n);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) return false;
    b += r, n -= size_t(r);
  }
  return true;
}

inline bool write_all(int fd, const void* p, size_t n) {
  const auto* b = static_cast<const char*>(p);
  while (n) {
    const ssize_t r = ::write(fd, b, n);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) return false;
    b += r, n -= size_t(r);
  }
  return true;
}

template <class Parse>
[[noreturn]] void child_loop(int cmd, int reply, int log_fd, Parse& parse) {
  State& s = state();
  __sanitizer_set_death_callback(child_death);
  for (int sig : {SIGABRT, SIGILL, SIGFPE, SIGBUS, SIGALRM, SIGTERM, SIGINT, SIGUSR1, SIGUSR2, SIGXFSZ}) {
    struct sigaction sa {};
    sa.sa_handler = child_signal;
    sigemptyset(&sa.sa_mask);
    ::sigaction(sig, &sa, nullptr);
  }
  if (log_fd >= 0) { ::dup2(log_fd, 2); ::close(log_fd); }
  for (;;) {
    uint32_t n = 0;
    if (!read_all(cmd, &n, sizeof n) || n > 4096) _exit(0);
    std::string path(n, '\0');
    if (!read_all(cmd, path.data(), n)) _exit(0);
    if (::ftruncate(2, 0) == 0) (void)::lseek(2, 0, SEEK_SET);
    s.shared->call = 0;
    ::alarm(kChildSeconds + 1);
    const size_t before = __sanitizer_get_current_allocated_bytes();
    parse(path);
    // Leak check of this input only (what earlier inputs left is reported already): a cheap test first.
    if (s.lib.child_leak_check && __sanitizer_get_current_allocated_bytes() > before) {
      s.shared->call = kLeakCheck;
      if (__lsan_do_recoverable_leak_check()) _exit(kLeakExit);
      s.shared->call = 0;
    }
    ::alarm(0);
    const char ok = 'k';
    if (!write_all(reply, &ok, 1)) _exit(0);
  }
}

template <class Parse>
void spawn(const std::string& log_path, Parse& parse) {
  Child& c = child();
  int to_child[2], from_child[2];
  if (::pipe(to_child) != 0 || ::pipe(from_child) != 0) std::abort();
  const int log_fd = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::fflush(nullptr);
  const pid_t pid = ::fork();
  if (pid < 0) std::abort();
  if (pid == 0) {
    ::close(to_child[1]);
    ::close(from_child[0]);
    child_loop(to_child[0], from_child[1], log_fd, parse);
  }
  if (log_fd >= 0) ::close(log_fd);
  ::close(to_child[0]);
  ::close(from_child[1]);
  c.pid = pid, c.cmd = to_child[1], c.reply = from_child[0], c.log_path = log_path;
}

inline void reap(int* status) {
  Child& c = child();
  if (c.pid > 0) ::waitpid(c.pid, status, 0);
  for (int* fd : {&c.cmd, &c.reply})
    if (*fd >= 0) ::close(*fd), *fd = -1;
  c.pid = -1;
}
}  // namespace detail

/// Parses the input at `path` (its bytes `data`) with `parse` in the child, as described above.
template <class Parse>
int run(const uint8_t* data, size_t size, const std::string& path, Parse&& parse) {
  using namespace detail;
  State& s = state();
  Child& c = child();
  static bool sigpipe_ignored = (::signal(SIGPIPE, SIG_IGN), true);
  (void)sigpipe_ignored;
  if (c.pid < 0) spawn(path + ".child.log", parse);
  const std::string log_path = c.log_path;
  s.shared->call = 0;
  const uint32_t n = uint32_t(path.size());
  bool sent = write_all(c.cmd, &n, sizeof n) && write_all(c.cmd, path.data(), n);
  // Wait for the answer, with a time and memory watchdog.
  int status = 0;
  std::string killed;
  bool answered = false;
  const auto start = std::chrono::steady_clock::now();
  while (sent) {
    struct pollfd p {c.reply, POLLIN, 0};
    const int r = ::poll(&p, 1, 50);
    if (r < 0 && errno != EINTR) std::abort();
    if (r > 0) {
      char ok = 0;
      answered = read_all(c.reply, &ok, 1) && ok == 'k';
      break;  // an answer, or EOF: the child died
    }
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (secs > kChildSeconds) killed = "timeout (> " + std::to_string(kChildSeconds) + " s)";
    if (killed.empty() && child_rss_kb(c.pid) > kChildRssLimitKb) killed = "out of memory (RSS > 2 GiB)";
    if (!killed.empty()) {
      ::kill(c.pid, SIGKILL);
      break;
    }
  }
  if (!answered) reap(&status);
  const int call = s.shared->call;
  if (answered) {
    parse(path);  // in process: coverage, leak check
    return 0;
  }
  std::string how = killed;
  const bool leak = killed.empty() && WIFEXITED(status) && WEXITSTATUS(status) == kLeakExit;
  if (how.empty())
    how = WIFSIGNALED(status) ? std::string("signal ") + strsignal(WTERMSIG(status))
          : WEXITSTATUS(status) == kSanitizerExit ? "sanitizer report"
          : leak                                  ? "leak"
                                                  : "exit " + std::to_string(WEXITSTATUS(status));
  const std::string log = read_text(log_path);
  ::unlink(log_path.c_str());
  const auto [kind, frame] = summarize(log, how);
  const char* lib = s.lib.name;
  bool upstream = (call != 0 && call != kLeakCheck) || (s.lib.crash_by_frame && killed.empty() && library_frame(frame));
  if (leak) upstream = library_frame(frame);
  if (call == kLeakCheck && !leak) {
    // The parse itself finished; the leak check did not (too slow on a loaded machine): not a crash.
    ++s.stats->leak_check_failures;
    std::fprintf(stderr, "%s: the child's leak check did not finish (%s); input not leak-checked\n", s.lib.target,
                 how.c_str());
    return 0;
  }
  if (!upstream) {
    std::fprintf(stderr, "%s: the child died in surfstream code (%s); its log:\n%s\n"
                         "%s: re-running the input in process\n", s.lib.target, how.c_str(), log.c_str(), s.lib.target);
    parse(path);  // a real hang here is caught by libFuzzer's -timeout
    if (!killed.empty() && killed.compare(0, 7, "timeout") == 0) {
      // Slow in the child only (a loaded machine): not a crash; counted.
      ++s.stats->slow_children;
      std::fprintf(stderr, "%s: the child timed out but the in-process re-run finished; not a crash\n", s.lib.target);
      return 0;
    }
    std::fprintf(stderr, "%s: the in-process re-run did not crash; failing anyway (%s, %s)\n", s.lib.target,
                 kind.c_str(), frame.c_str());
    std::abort();
  }
  // A crash (or leak) inside the library: reported and counted, not a failure of this target.
  const std::string where = leak ? std::string("allocated in ") + lib : call != 0 ? call_name(call) : "a library frame";
  const std::string signature = how + " | " + kind + " | " + where + " | " + frame;
  const uint64_t h = XXH64(data, size, 0);
  if (!s.stats->inputs.insert(h).second) return 0;  // seen (libFuzzer re-runs an input to confirm a leak)
  const bool first = s.stats->by_signature[signature]++ == 0;
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h));
  if (first) {
    const std::string out = s.artifact_prefix + s.lib.crash_prefix + hex;
    write_bytes(out, data, size);
    write_bytes(out + ".log", log.data(), log.size());
    std::fprintf(stderr, "%s: %s crash (%s; %s) in %s, top frame: %s; input saved to %s\n", s.lib.target, lib,
                 how.c_str(), kind.c_str(), where.c_str(), frame.c_str(), out.c_str());
  }
  return 0;
}

}  // namespace surfstream::fuzz::forked
