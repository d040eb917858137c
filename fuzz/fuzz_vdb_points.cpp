// libFuzzer target: formats/vdb_points_reader.h (the OpenVDB PointDataGrid reader).
//
// Our code is built with the sanitizers; OpenVDB is Debian's uninstrumented libopenvdb. Per input:
//  1. check_vdb_points_file (our container pre-validation) runs in this process: Error = rejected.
//  2. An input it accepts is parsed (open_vdb_points_reader + every block) in a fork()ed child.
//     The reader stores in a shared page which OpenVDB call is running (detail::vdb_openvdb_call:
//     nonzero only while OpenVDB parses file bytes). The child dies by a signal, a sanitizer report
//     (its death callback exits 86), an 8 s timeout or an RSS over 2 GiB (the parent kills it):
//       - inside an OpenVDB call: an OpenVDB crash. Counted and reported on one line (signal or report,
//         the OpenVDB call, the top frame of the child's stack); the first input of each distinct
//         (kind, call, frame) is saved as <artifact_prefix>openvdb-crash-<xxh64> with the child's log
//         next to it; not a failure of this target.
//       - outside: our crash. The child's log is printed and the input is re-run in this process, so
//         the sanitizer report and libFuzzer's crash-<sha1> artifact come from here; if the re-run
//         does not crash, abort() (a failure either way).
//     A leak (the child runs LSan on what this input left allocated) counts as OpenVDB's when the
//     allocation's first frame is in OpenVDB or its libraries, else as ours (re-run here: libFuzzer's
//     leak check then fails the target).
//  3. An input the child survived is re-run in this process, so libFuzzer gets its coverage and the
//     leak check sees it (a forked child gives no coverage back).
// Why fork per input rather than libFuzzer's -fork mode: -fork=N runs whole fuzzing jobs in children and
// treats every crash alike (stop, or -ignore_crashes), with no -runs determinism for the test suite;
// per-input fork keeps -seed/-runs reproducible and lets us tell OpenVDB's crashes from ours.
// The child _exit()s (no leak check of the parent's state, no atexit handlers) and replaces libFuzzer's
// death callback and signal handlers with its own, so it never writes libFuzzer artifacts. TBB is
// limited to one thread (no worker threads exist when we fork).
// At exit: "fuzz_vdb_points: OpenVDB crashes: N inputs, K distinct" (fuzz/run_all.sh reads it).
// SURFSTREAM_FUZZ_VDB_SELFTEST=ours|openvdb makes every accepted input crash outside / inside an OpenVDB
// call (the harness's own test, run by fuzz/run_all.sh --quick).
#include <fcntl.h>
#include <signal.h>
#include <poll.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <xxhash.h>

#include <sanitizer/allocator_interface.h>
#include <sanitizer/lsan_interface.h>
#include <tbb/global_control.h>

#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <tuple>

#include "formats/vdb_points_reader.h"
#include "fuzz_common.h"

extern "C" void __sanitizer_set_death_callback(void (*callback)(void));
extern "C" void __sanitizer_print_stack_trace(void);

// Child allocations above 1 GiB are reported by ASan (allocation-size-too-big) before libFuzzer's
// -malloc_limit_mb hook (which would write an oom- artifact from the child) sees them.
// A small quarantine keeps this process's RSS (which every fork copies the page tables of) low.
extern "C" const char* __asan_default_options() { return "max_allocation_size_mb=1024:quarantine_size_mb=16"; }

namespace {

using namespace surfstream;

constexpr int kSanitizerExit = 86;
constexpr int kLeakExit = 87;
constexpr int kChildSeconds = 8;
constexpr int kLeakCheck = 100;  // Shared::call while the child runs its leak check
constexpr long kChildRssLimitKb = 2L << 20;  // 2 GiB

struct Shared {
  volatile int call;  // detail::kVdbCall*, 0 outside OpenVDB
};
Shared* g_shared = nullptr;
std::string g_artifact_prefix = "./";
int g_selftest = 0;  // 1 ours, 2 openvdb

struct Stats {
  uint64_t leak_check_failures = 0, slow_children = 0;
  std::set<uint64_t> inputs;  // xxh64 of each input that crashed OpenVDB (libFuzzer may run one twice)
  std::map<std::string, uint64_t> by_signature;
  ~Stats() {
    std::fprintf(stderr, "fuzz_vdb_points: OpenVDB crashes: %llu inputs, %zu distinct\n",
                 static_cast<unsigned long long>(inputs.size()), by_signature.size());
    if (slow_children)
      std::fprintf(stderr, "fuzz_vdb_points: %llu children timed out in surfstream code, not reproduced in process\n",
                   static_cast<unsigned long long>(slow_children));
    if (leak_check_failures)
      std::fprintf(stderr, "fuzz_vdb_points: %llu inputs not leak-checked (the child's leak check timed out)\n",
                   static_cast<unsigned long long>(leak_check_failures));
    for (const auto& [sig, n] : by_signature)
      std::fprintf(stderr, "fuzz_vdb_points:   %llu x %s\n", static_cast<unsigned long long>(n), sig.c_str());
  }
};
Stats* g_stats = nullptr;

const char* call_name(int c) {
  switch (c) {
    case detail::kVdbCallOpen: return "io::File::open (header, file metadata, grid descriptors)";
    case detail::kVdbCallMetadata: return "io::File::readAllGridMetadata";
    case detail::kVdbCallReadGrid: return "io::File::readGrid (topology)";
    case detail::kVdbCallPointCount: return "points::pointCount (delay-loaded voxel buffers)";
    case detail::kVdbCallLeafAttributes: return "AttributeHandle (delay-loaded attribute arrays)";
    case detail::kVdbCallRelease: return "grid release";
    case kLeakCheck: return "the child's leak check";
    default: return "surfstream code";
  }
}

// Parses the file as the CLI does: open, info, every block.
void parse(const std::string& path) {
  try {
    std::unique_ptr<ParticleReader> r = open_vdb_points_reader(path);
    if (!r) std::abort();
    if (g_selftest == 1) std::abort();  // a crash in our code
    if (g_selftest == 2) {              // a crash inside an OpenVDB call
      if (detail::vdb_openvdb_call) *detail::vdb_openvdb_call = detail::kVdbCallReadGrid;
      ::raise(SIGSEGV);
    }
    const ParticleFileInfo& info = r->info();
    ParticleBlock b;
    int64_t total = 0;
    for (int guard = 0; guard < (1 << 20); ++guard) {
      const size_t n = r->read(b, 997);
      if (n == 0) break;
      if (n > 997 || b.size() != n || b.y.size() != n || b.z.size() != n) std::abort();
      total += int64_t(n);
    }
    // No more points than the leaves' offsets declare (fewer: points in inactive voxels are skipped).
    if (total > info.declared_count) std::abort();
  } catch (const Error&) {
  }
}

void child_death() { _exit(kSanitizerExit); }

void child_signal(int sig) {
  char msg[160];
  const int c = g_shared ? g_shared->call : 0;
  const int n = std::snprintf(msg, sizeof msg, "==vdb child== deadly signal %d (%s) in %s\n", sig, strsignal(sig),
                              call_name(c));
  if (n > 0) (void)!::write(2, msg, size_t(n));
  __sanitizer_print_stack_trace();
  ::signal(sig, SIG_DFL);
  ::raise(sig);
  _exit(128 + sig);
}

long child_rss_kb(pid_t pid) {
  char p[64];
  std::snprintf(p, sizeof p, "/proc/%d/statm", int(pid));
  std::FILE* f = std::fopen(p, "r");
  if (!f) return 0;
  long size = 0, rss = 0;
  const int got = std::fscanf(f, "%ld %ld", &size, &rss);
  std::fclose(f);
  return got == 2 ? rss * (sysconf(_SC_PAGESIZE) / 1024) : 0;
}

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// "kind | top frame" from the child's log: the sanitizer's ERROR line (or our signal line) and the
// first stack frame outside libc, libstdc++'s templates and the sanitizer runtime.
std::pair<std::string, std::string> summarize(const std::string& log, const std::string& fallback) {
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
                                 "abort", "libc.so", "child_signal", "__restore_rt", "killpg", "pthread_kill", "__pthread_kill",
                                 "operator new", "malloc", "calloc", "realloc", "posix_memalign", "aligned_alloc"};
    bool skipped = false;
    for (const char* s : skip) skipped = skipped || f.compare(0, std::strlen(s), s) == 0;
    skipped = skipped || f.find("libc.so") != f.npos || f.compare(0, 5, "std::") == 0;  // runtime, libstdc++
    if (skipped) continue;
    // "function (module+0xoffset)": the function is enough (one signature per function).
    const size_t module = f.find(" (/");
    if (module != std::string::npos && module > 0 && f[0] != '(') f.resize(module);
    const size_t build_id = f.find(" (BuildId");
    if (build_id != std::string::npos) f.resize(build_id);
    frame = f.substr(0, 160);
    break;
  }
  return {kind, frame};
}

void write_bytes(const std::string& path, const void* data, size_t size) {
  std::ofstream out(path, std::ios::binary);
  out.write(static_cast<const char*>(data), std::streamsize(size));
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int* argc, char*** argv) {
  for (int i = 1; i < *argc; ++i)
    if (std::strncmp((*argv)[i], "-artifact_prefix=", 17) == 0) g_artifact_prefix = (*argv)[i] + 17;
  if (const char* s = std::getenv("SURFSTREAM_FUZZ_VDB_SELFTEST"))
    g_selftest = std::strcmp(s, "ours") == 0 ? 1 : std::strcmp(s, "openvdb") == 0 ? 2 : 0;
  static tbb::global_control one_thread(tbb::global_control::max_allowed_parallelism, 1);
  void* page = ::mmap(nullptr, 4096, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
  if (page == MAP_FAILED) std::abort();
  g_shared = static_cast<Shared*>(page);
  detail::vdb_openvdb_call = &g_shared->call;
  static Stats stats;  // prints the summary at exit
  g_stats = &stats;
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = fuzz::write_temp_input(data, size, ".vdb");
  try {
    check_vdb_points_file(path);  // our code, in this process
  } catch (const Error&) {
    return 0;
  }
  const std::string log_path = path + ".child.log";
  g_shared->call = 0;
  std::fflush(nullptr);
  const pid_t pid = ::fork();
  if (pid < 0) std::abort();
  if (pid == 0) {
    __sanitizer_set_death_callback(child_death);
    for (int sig : {SIGABRT, SIGILL, SIGFPE, SIGBUS, SIGALRM, SIGTERM, SIGINT, SIGUSR1, SIGUSR2, SIGXFSZ}) {
      struct sigaction sa {};
      sa.sa_handler = child_signal;
      sigemptyset(&sa.sa_mask);
      ::sigaction(sig, &sa, nullptr);
    }
    const int fd = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) { ::dup2(fd, 2); ::close(fd); }
    ::alarm(kChildSeconds + 1);
    const size_t before = __sanitizer_get_current_allocated_bytes();
    parse(path);
    // Leak check of this input only (the parent's live state is reachable): a cheap test first.
    if (__sanitizer_get_current_allocated_bytes() > before) {
      g_shared->call = kLeakCheck;
      if (__lsan_do_recoverable_leak_check()) _exit(kLeakExit);
    }
    _exit(0);
  }
  // Parent: wait, with a time and memory watchdog (woken by a pidfd when the child ends).
  int status = 0;
  std::string killed;
  const auto start = std::chrono::steady_clock::now();
  const int pfd = int(::syscall(SYS_pidfd_open, pid, 0));
  for (useconds_t nap = 50;; nap = nap < 20000 ? nap * 2 : nap) {
    const pid_t r = ::waitpid(pid, &status, WNOHANG);
    if (r == pid) break;
    if (r < 0 && errno != EINTR) std::abort();
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (killed.empty() && secs > kChildSeconds) killed = "timeout (> " + std::to_string(kChildSeconds) + " s)";
    if (killed.empty() && child_rss_kb(pid) > kChildRssLimitKb) killed = "out of memory (RSS > 2 GiB)";
    if (!killed.empty()) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      break;
    }
    if (pfd >= 0) {
      struct pollfd p {pfd, POLLIN, 0};
      (void)::poll(&p, 1, 50);
    } else {
      ::usleep(nap);
    }
  }
  if (pfd >= 0) ::close(pfd);
  const bool clean = killed.empty() && WIFEXITED(status) && WEXITSTATUS(status) == 0;
  const int call = g_shared->call;
  if (clean) {
    ::unlink(log_path.c_str());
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
  // A leak is OpenVDB's when its allocation's first frame (past the allocator) is in OpenVDB (the
  // library or its header templates) or one of its dependencies.
  bool upstream = call != 0;
  if (leak) {
    upstream = false;
    for (const char* lib : {"libopenvdb", "openvdb::", "libtbb", "libblosc", "libboost", "libImath", "liblog4cplus",
                            "libz.so"})
      upstream = upstream || frame.find(lib) != std::string::npos;
  }
  if (call == kLeakCheck && !leak) {
    // The parse itself finished; the leak check did not (too slow on a loaded machine): not a crash.
    ++g_stats->leak_check_failures;
    std::fprintf(stderr, "fuzz_vdb_points: the child's leak check did not finish (%s); input not leak-checked\n",
                 how.c_str());
    return 0;
  }
  if (!upstream) {
    std::fprintf(stderr, "fuzz_vdb_points: the child died in surfstream code (%s); its log:\n%s\n"
                         "fuzz_vdb_points: re-running the input in process\n", how.c_str(), log.c_str());
    parse(path);  // a real hang here is caught by libFuzzer's -timeout
    if (!killed.empty() && killed.compare(0, 7, "timeout") == 0) {
      // Slow in the child only (a loaded machine): not a crash; counted.
      ++g_stats->slow_children;
      std::fprintf(stderr, "fuzz_vdb_points: the child timed out but the in-process re-run finished; not a crash\n");
      return 0;
    }
    std::fprintf(stderr, "fuzz_vdb_points: the in-process re-run did not crash; failing anyway (%s, %s)\n",
                 kind.c_str(), frame.c_str());
    std::abort();
  }
  // A crash (or leak) inside OpenVDB: reported and counted, not a failure of this target.
  const std::string signature = how + " | " + kind + " | " + (leak ? "allocated in OpenVDB" : call_name(call)) +
                                " | " + frame;
  const uint64_t h = XXH64(data, size, 0);
  if (!g_stats->inputs.insert(h).second) return 0;  // seen (libFuzzer re-runs an input to confirm a leak)
  const bool first = g_stats->by_signature[signature]++ == 0;
  char hash[17];
  std::snprintf(hash, sizeof hash, "%016llx", static_cast<unsigned long long>(h));
  if (first) {
    const std::string out = g_artifact_prefix + "openvdb-crash-" + hash;
    write_bytes(out, data, size);
    write_bytes(out + ".log", log.data(), log.size());
    std::fprintf(stderr, "fuzz_vdb_points: OpenVDB crash (%s; %s) in %s, top frame: %s; input saved to %s\n",
                 how.c_str(), kind.c_str(), leak ? "an OpenVDB allocation" : call_name(call), frame.c_str(),
                 out.c_str());
  }
  return 0;
}
