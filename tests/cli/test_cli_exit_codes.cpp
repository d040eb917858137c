// Exact exit codes and messages through the real CLI: 0 success, 1 a runtime or input error
// ("surfstream: <stage>: ..."), 2 a malformed command line ("surfstream: usage: ..."), 130/143
// after SIGINT/SIGTERM (tests/cli/test_resume_matrix.cpp); the OpenVDB crash and stall inputs of
// fuzz/README.md give one line and exit 1 quickly; a memory limit below the start-up cost or
// below any brick is refused before the input is read.
#include <catch2/catch.hpp>

#include <sys/resource.h>

#include <chrono>

#include "cli_helpers.h"

using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

void expect(const std::string& args, int code, const std::string& prefix, const std::string& needle) {
  RunResult r = run_cli(args);
  INFO("args: " << args << "\nstderr: " << r.err);
  CHECK(r.code == code);
  CHECK(count_lines(r.err) == 1);
  CHECK(r.err.rfind(prefix, 0) == 0);
  CHECK(r.err.find(needle) != std::string::npos);
}

}  // namespace

TEST_CASE("cli: a malformed command line exits 2 with one usage line", "[cli][exitcode]") {
  expect("", 2, "surfstream: usage: ", "subcommand");
  expect("frobnicate", 2, "surfstream: usage: ", "subcommand");
  expect("reconstruct scene:ball -o /tmp/x", 2, "surfstream: usage: ", "--particle-radius");
  expect("reconstruct scene:ball -r 0.01 -o /tmp/x --no-such-option", 2, "surfstream: usage: ",
         "--no-such-option");
  expect("reconstruct scene:ball -r abc -o /tmp/x", 2, "surfstream: usage: ", "abc");
  expect("export /tmp/x", 2, "surfstream: usage: ", "--output");
  expect("export /tmp/x -o a.ply --frame 1 --all-frames", 2, "surfstream: usage: ", "excludes");
  RunResult help = run_cli("--help");
  CHECK(help.code == 0);
}

TEST_CASE("cli: runtime errors exit 1 with their stage", "[cli][exitcode]") {
  fs::path d = fresh_dir("exitcodes");
  const std::string o = " -o " + (d / "c").string() + " --quiet";
  expect("reconstruct " + (d / "missing.ply").string() + o + " -r 0.01", 1, "surfstream: input: ",
         "missing.ply");
  expect("reconstruct scene:ball:1000" + o + " -r 0", 1, "surfstream: settings: ",
         "particle-radius");
  expect("info " + (d / "nothing").string(), 1, "surfstream: input: ", "not a directory");
  RunResult v = run_cli("verify " + (d / "nothing").string());  // faults go to stdout
  CHECK(v.code == 1);
  CHECK(v.out.find("FAULT") != std::string::npos);
  REQUIRE(run_cli("reconstruct scene:ball:2000 -r 0.01" + o).code == 0);
  expect("reconstruct scene:ball:2000 -r 0.01" + o, 1, "surfstream: output: ", "--overwrite");
  expect("reconstruct scene:ball:2000 -r 0.01 --cell-size 0.6 --resume" + o, 1,
         "surfstream: resume: ", "refusing to resume");
  expect("export " + (d / "c").string() + " --frame 7 -o " + (d / "m.ply").string(), 1,
         "surfstream: input: ", "frame 7");
  fs::remove_all(d);
}

// Runs `reconstruct` on every file with extension `ext` in fuzz/<dir>/ (inputs that crash or stall
// an upstream library): each gives exit 1, one "surfstream: input: FILE: <tag>: " line containing
// `says`, within 10 CPU-s, and no manifest. Returns the number of files.
static size_t check_upstream_crash_inputs(const std::string& dir, const std::string& ext, const std::string& tag,
                                          const std::string& says) {
  const fs::path crashes = fs::path(SURFSTREAM_SOURCE_DIR) / "fuzz" / dir;
  fs::path d = fresh_dir(dir);
  size_t n = 0;
  for (const auto& e : fs::directory_iterator(crashes)) {
    if (e.path().extension() != ext) continue;
    ++n;
    // CPU seconds of the child (user + sys, all its waited-for descendants), not wall time: a
    // loaded machine must not fail the bound.
    auto child_cpu = [] {
      rusage u{};
      getrusage(RUSAGE_CHILDREN, &u);
      return double(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
             1e-6 * double(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
    };
    const double t0 = child_cpu();
    // A stall input needed 3 min 50 s and 20 GB before the address-space cap; `timeout`
    // bounds a regression (SIGKILL: exit 137).
    const fs::path err = d / "err.txt";
    const int status = std::system(("timeout -s KILL 60 " + std::string(SURFSTREAM_CLI_PATH) +
                                    " reconstruct " + e.path().string() + " -o " +
                                    (d / "c").string() + " -r 0.01 --quiet >/dev/null 2>" +
                                    err.string() + " </dev/null")
                                       .c_str());
    RunResult r;
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    r.err = slurp(err);
    const double s = child_cpu() - t0;
    INFO(e.path().filename().string() << ": exit " << r.code << " after " << s << " CPU-s: " << r.err);
    CHECK(r.code == 1);
    CHECK(count_lines(r.err) == 1);
    CHECK(r.err.rfind("surfstream: input: " + e.path().string() + ": " + tag + ": ", 0) == 0);
    CHECK(r.err.find(says) != std::string::npos);
    CHECK(s < 10.0);
    CHECK_FALSE(fs::exists(d / "c" / "manifest.json"));
  }
  fs::remove_all(d);
  return n;
}

TEST_CASE("cli: the OpenVDB crash and stall inputs give one line, exit 1, within 10 CPU-s",
          "[cli][exitcode][vdb]") {
  CHECK(check_upstream_crash_inputs("openvdb_crashes", ".vdb", "vdb", "") == 8);
}

TEST_CASE("cli: an input that crashes libhdf5 gives one input line and exit 1, no cache",
          "[cli][exitcode][hdf5]") {
  // fuzz/hdf5_crashes/: files found by fuzz_hdf5 on which Debian's libhdf5 1.10 dies (a null read
  // in H5F__accum_read while listing the root group); the CLI's fatal-signal report names the file.
  CHECK(check_upstream_crash_inputs("hdf5_crashes", ".h5part", "hdf5",
                                    "libhdf5 crashed while parsing this file") >= 1);
}

TEST_CASE("cli: a memory limit below the start-up cost or any brick is refused before reading",
          "[cli][exitcode][memory]") {
  fs::path d = fresh_dir("memlimit");
  // The input does not exist: a refusal that names the memory limit came before reading it.
  const std::string in = "reconstruct " + (d / "missing.ply").string() + " -r 0.01 --quiet -o " +
                         (d / "c").string();
  expect(in + " --memory-limit 40M", 1, "surfstream: settings: ", "below the fixed start-up cost");
  expect(in + " --memory-limit 1K", 1, "surfstream: settings: ", "below the fixed start-up cost");
  expect(in + " --memory-limit 49M --cell-size 0.05 --brick-cells 256", 1, "surfstream: settings: ",
         "too small for one brick of any input (checked before reading)");
  CHECK_FALSE(fs::exists(d / "c"));
  // A workable limit gets as far as the input.
  expect(in + " --memory-limit 256M", 1, "surfstream: input: ", "missing.ply");
  // --temporal's state for the particle count a header declares is refused before reading: the
  // file is sparse (its 3M particles are never read; reading them would take seconds).
  {
    const fs::path big = d / "big.ply";
    const std::string h =
        "ply\nformat binary_little_endian 1.0\nelement vertex 3000000\nproperty float x\n"
        "property float y\nproperty float z\nproperty int id\nend_header\n";
    { std::ofstream(big, std::ios::binary) << h; }
    fs::resize_file(big, h.size() + 16ull * 3000000);
    const std::string t = "reconstruct " + big.string() + " -r 0.01 --quiet --temporal -o " +
                          (d / "c").string();
    expect(t + " --memory-limit 100M", 1, "surfstream: settings: ",
           "cannot hold --temporal's state while frame " + big.string() + " is read");
    CHECK_FALSE(fs::exists(d / "c" / "manifest.json"));
  }
  fs::remove_all(d);
}
