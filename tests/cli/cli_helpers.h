// Helpers for tests that run the surfstream CLI as a subprocess (memory and exit-code
// assertions need a separate process): run a command, capture its exit code and output.
#pragma once
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <sys/wait.h>
#include <unistd.h>

namespace surfstream::testing {

struct RunResult {
  int code = -1;
  std::string out, err;
};

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

/// Every file under the cache's subfolders `subs` (relative path → bytes), for byte-for-byte
/// comparisons between runs. A missing subfolder throws unless `skip_missing`.
inline std::map<std::string, std::string> cache_file_bytes(
    const std::filesystem::path& dir, std::initializer_list<const char*> subs = {"frames"},
    bool skip_missing = false) {
  std::map<std::string, std::string> files;
  for (const char* sub : subs) {
    if (skip_missing && !std::filesystem::exists(dir / sub)) continue;
    for (const auto& e : std::filesystem::recursive_directory_iterator(dir / sub))
      if (e.is_regular_file())
        files[std::filesystem::relative(e.path(), dir).string()] = slurp(e.path());
  }
  return files;
}

inline std::filesystem::path fresh_dir(const std::string& name) {
  static std::mt19937_64 rng(std::random_device{}());
  auto d = std::filesystem::temp_directory_path() /
           ("surfstream_test_" + name + "_" + std::to_string(getpid()) + "_" +
            std::to_string(rng() % 1000000));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

/// Runs `ENV surfstream ARGS` (the built CLI) and captures exit code, stdout and stderr.
/// A process killed by signal S reports code 128 + S.
inline RunResult run_cli_env(const std::string& env, const std::string& args) {
  static std::filesystem::path dir = fresh_dir("cli_io");
  static int n = 0;
  auto o = dir / ("out" + std::to_string(n) + ".txt");
  auto e = dir / ("err" + std::to_string(n++) + ".txt");
  std::string cmd = "sh -c '" + env + " exec " + std::string(SURFSTREAM_CLI_PATH) + " " + args +
                    " >" + o.string() + " 2>" + e.string() + " </dev/null'";
  int status = std::system(cmd.c_str());
  RunResult r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  if (r.code > 128 + 64) r.code = 128 + 9;  // sh reports a killed child as 128 + signal
  r.out = slurp(o);
  r.err = slurp(e);
  return r;
}

inline RunResult run_cli(const std::string& args) { return run_cli_env("", args); }

/// Runs `job + " --memory-limit L" + rest` at the smallest workable limit L: from 49M, each
/// refusal's "smallest workable limit is X" / "use at least X" is tried next (at most 6 runs;
/// `job` should overwrite its OUTDIR). Out of core tests: that limit leaves (almost) nothing
/// for resident bins, so they spill.
inline RunResult run_at_smallest_limit(const std::string& job, const std::string& rest = "") {
  std::string limit = "49M";
  RunResult r;
  for (int i = 0; i < 6; ++i) {
    r = run_cli(job + " --memory-limit " + limit + rest);
    size_t at = r.err.find("smallest workable limit is ");
    size_t skip = 27;
    if (at == std::string::npos) {
      at = r.err.find("use at least ");
      skip = 13;
    }
    if (r.code == 0 || at == std::string::npos) break;
    limit = r.err.substr(at + skip);
    limit = limit.substr(0, limit.find_first_of(" \n;"));
  }
  return r;
}

/// Runs the CLI in the background, sends `signal` after `delay_s` seconds (the run may have
/// finished by then), and waits for it.
inline RunResult run_cli_killed(const std::string& args, const char* signal, double delay_s) {
  static std::filesystem::path dir = fresh_dir("cli_kill");
  static int n = 0;
  auto e = dir / ("err" + std::to_string(n++) + ".txt");
  std::string cmd = "sh -c '" + std::string(SURFSTREAM_CLI_PATH) + " " + args + " >/dev/null 2>" +
                    e.string() + " </dev/null & pid=$!; sleep " + std::to_string(delay_s) +
                    "; kill -" + signal + " $pid 2>/dev/null; wait $pid; exit $?'";
  int status = std::system(cmd.c_str());
  RunResult r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  r.err = slurp(e);
  return r;
}

inline size_t count_lines(const std::string& s) {
  size_t n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

/// Where the real SPlisHSPlasH frames live (SURFSTREAM_DATA_DIR overrides).
inline std::filesystem::path data_dir() {
  if (const char* e = std::getenv("SURFSTREAM_DATA_DIR")) return e;
  return std::filesystem::path(SURFSTREAM_SOURCE_DIR) / ".." / "shared" / "data";
}

}  // namespace surfstream::testing
