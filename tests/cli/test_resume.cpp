// Crash safety: deterministic crash points (SIGKILL after N chunk or journal writes), real
// kill -9 and SIGTERM; --resume then gives chunk files byte-identical to a clean run, refuses
// other parameters, and extends a sequence.
#include <catch2/catch.hpp>

#include <set>

#include "cli_helpers.h"
#include "io/chunk_cache.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

const std::string kScene = "scene:dambreak:200000:jitter=0.3 -r 0.01 --quiet --brick-cells 24 ";

// Every file under frames/ with its bytes: byte-identical caches have equal snapshots.
std::map<std::string, std::string> snapshot(const fs::path& dir) { return cache_file_bytes(dir); }

std::vector<std::string> manifest_chunks(const fs::path& dir) {
  ChunkCacheReader r(dir);
  std::vector<std::string> v;
  for (const FrameRecord& f : r.manifest().frames) {
    REQUIRE(f.complete);
    for (const ChunkRecord& c : f.chunks) v.push_back(c.file + ":" + hex16(c.xxh64));
  }
  return v;
}

}  // namespace

TEST_CASE("resume: crash points, kill -9 and SIGTERM resume to byte-identical output",
          "[cli][resume]") {
  fs::path d = fresh_dir("resume");
  fs::path ref = d / "ref";
  REQUIRE(run_cli("reconstruct " + kScene + "-o " + ref.string()).code == 0);
  const auto ref_files = snapshot(ref);
  const auto ref_chunks = manifest_chunks(ref);
  REQUIRE(ref_files.size() > 60);

  auto check_resume = [&](const fs::path& out) {
    RunResult r = run_cli("reconstruct " + kScene + "-o " + out.string() + " --resume");
    INFO(r.err);
    REQUIRE(r.code == 0);
    CHECK(snapshot(out) == ref_files);
    CHECK(manifest_chunks(out) == ref_chunks);
    CHECK_FALSE(fs::exists(out / "journal"));
  };

  for (std::string point : {"chunks:1", "chunks:40", "journal:9"}) {
    INFO("crash point " << point);
    fs::path out = d / ("crash_" + point.substr(0, point.find(':')) +
                        point.substr(point.find(':') + 1));
    RunResult c = run_cli_env("SURFSTREAM_CRASH_AFTER=" + point,
                              "reconstruct " + kScene + "-o " + out.string());
    CHECK(c.code == 128 + 9);
    // The interrupted cache never claims the frame is complete.
    ChunkCacheReader partial(out);
    for (const FrameRecord& f : partial.manifest().frames) CHECK_FALSE(f.complete);
    check_resume(out);
    // A second crash while resuming, then another resume.
    fs::remove_all(out);
  }
  {
    fs::path out = d / "double";
    CHECK(run_cli_env("SURFSTREAM_CRASH_AFTER=chunks:5", "reconstruct " + kScene + "-o " +
                      out.string()).code == 128 + 9);
    CHECK(run_cli_env("SURFSTREAM_CRASH_AFTER=chunks:7", "reconstruct " + kScene + "-o " +
                      out.string() + " --resume").code == 128 + 9);
    check_resume(out);
  }
  // Real signals at a few delays; the run may finish before the signal arrives.
  int n = 0;
  for (double delay : {0.4, 1.2}) {
    for (const char* sig : {"9", "TERM"}) {
      fs::path out = d / ("sig" + std::to_string(n++));
      RunResult k = run_cli_killed("reconstruct " + kScene + "-o " + out.string(), sig, delay);
      INFO("signal " << sig << " after " << delay << " s, exit " << k.code << ": " << k.err);
      // SIGTERM: 143 whether the handler stopped the job cleanly (one line naming --resume) or
      // the signal arrived before it was installed (a loaded machine can take longer than the
      // delay to load the libraries); 0 when the run finished first. Resumable either way.
      if (std::string(sig) == "TERM") {
        CHECK((k.code == 0 || k.code == 128 + 15));
        if (k.code == 128 + 15 && !k.err.empty()) {
          CHECK(count_lines(k.err) == 1);
          CHECK(k.err.find("--resume") != std::string::npos);
        }
      }
      if (fs::exists(out / "manifest.json")) check_resume(out);
    }
  }
  fs::remove_all(d);
}

TEST_CASE("resume: other parameters are refused, a sequence can be extended",
          "[cli][resume]") {
  fs::path d = fresh_dir("resume2");
  fs::path out = d / "c";
  REQUIRE(run_cli("reconstruct scene:ball:5000 -r 0.01 --quiet -o " + out.string()).code == 0);
  RunResult r = run_cli("reconstruct scene:ball:5000 -r 0.01 --cell-size 0.6 --quiet -o " +
                        out.string() + " --resume");
  CHECK(r.code == 1);
  CHECK(r.err.find("refusing to resume") != std::string::npos);

  for (int f : {1, 2, 3}) {
    std::ofstream ply(d / ("f_" + std::to_string(f) + ".ply"));
    ply << "ply\nformat ascii 1.0\nelement vertex 27\nproperty float x\nproperty float y\n"
           "property float z\nend_header\n";
    for (int k = 0; k < 3; ++k)
      for (int j = 0; j < 3; ++j)
        for (int i = 0; i < 3; ++i) ply << 0.02 * i + 0.005 * f << " " << 0.02 * j << " " << 0.02 * k << "\n";
  }
  fs::path seq = d / "seq";
  const std::string in = (d / "f_{}.ply").string() + " -r 0.01 --quiet -o " + seq.string();
  REQUIRE(run_cli("reconstruct " + in + " --frames 1:2").code == 0);
  const auto before = snapshot(seq);
  RunResult ext = run_cli("reconstruct " + in + " --frames 1:3 --resume --stats-json " +
                          (d / "s.json").string());
  INFO(ext.err);
  REQUIRE(ext.code == 0);
  ChunkCacheReader cache(seq);
  REQUIRE(cache.manifest().frames.size() == 3);
  CHECK(slurp(d / "s.json").find("\"frames_resumed\": 2") != std::string::npos);
  for (auto& [file, bytes] : before) CHECK(snapshot(seq).at(file) == bytes);
  CHECK(cache.manifest().shared_quantization().has_value());
  fs::remove_all(d);
}
