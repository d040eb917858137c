// The crash/resume matrix, CI subset (pairwise over options × crash points; bench/crash_matrix.sh
// runs the full product): every crashed or signalled run, resumed, gives files byte-identical
// to an uninterrupted run, reports bricks_resumed > 0 where bricks were journaled before the
// crash, and a signal exits 128 + signal with a one-line "surfstream: output:" message. An
// apkg07 sequence half done past its first frame is refused at start, before any reading.
#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>

#include "attribute_particles.h"
#include "cli_helpers.h"
#include "io/chunk_cache.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

const std::string kScene = "scene:dambreak:40000:jitter=0.3 -r 0.01 --quiet --brick-cells 16 ";

// Every file of the cache but the manifest, plus the manifest's chunk list and completeness,
// plus any extra output file (--field-vdb, its UUID masked): byte-identical runs have equal
// snapshots.
std::map<std::string, std::string> snapshot(const fs::path& dir,
                                            const std::vector<fs::path>& extra = {}) {
  std::map<std::string, std::string> files = cache_file_bytes(dir);
  ChunkCacheReader r(dir);
  for (const FrameRecord& f : r.manifest().frames) {
    std::string list = f.complete ? "complete" : "INCOMPLETE";
    for (const ChunkRecord& c : f.chunks) list += " " + c.file + ":" + hex16(c.xxh64);
    files["manifest frame " + std::to_string(f.index)] = list;
  }
  // OpenVDB writes a fresh random UUID (36 characters at byte 21) into every file: masked.
  for (const fs::path& p : extra) {
    std::string bytes = slurp(p);
    if (bytes.size() > 57) bytes.replace(21, 36, 36, '0');
    files["extra " + std::to_string(files.size())] = bytes;
  }
  return files;
}

struct Cell {
  std::string options;  // beyond the input (kScene unless options start with a file)
  std::string crash;    // SURFSTREAM_CRASH_AFTER
  int code;             // the crashed run's exit code
  bool resumed;         // bricks were journaled before the crash: bricks_resumed > 0
  std::string vdb;      // the --field-vdb file name ("" = none)
};

void run_cell(const fs::path& d, const Cell& c, int n) {
  INFO("options '" << c.options << "' crash " << c.crash);
  const fs::path ref = d / ("ref" + std::to_string(n)), out = d / ("run" + std::to_string(n));
  auto args = [&](const fs::path& o) {
    const bool file = c.options.rfind("/", 0) == 0;
    std::string a = "reconstruct " + (file ? "" : kScene) + c.options + " -o " + o.string();
    if (!c.vdb.empty()) a += " --field-vdb " + (o.string() + "_" + c.vdb);
    return a;
  };
  auto extra = [&](const fs::path& o) {
    return c.vdb.empty() ? std::vector<fs::path>{} : std::vector<fs::path>{o.string() + "_" + c.vdb};
  };
  RunResult r = run_cli(args(ref));
  INFO(r.err);
  REQUIRE(r.code == 0);
  RunResult k = run_cli_env("SURFSTREAM_CRASH_AFTER=" + c.crash, args(out));
  INFO("crashed run: " << k.err);
  CHECK(k.code == c.code);
  if (c.code == 130 || c.code == 143) {
    CHECK(count_lines(k.err) == 1);
    CHECK(k.err.rfind("surfstream: output: interrupted by SIG", 0) == 0);
    CHECK(k.err.find("--resume") != std::string::npos);
  }
  {
    ChunkCacheReader partial(out);
    for (const FrameRecord& f : partial.manifest().frames) CHECK_FALSE(f.complete);
  }
  const fs::path stats = out.string() + ".json";
  RunResult res = run_cli(args(out) + " --resume --stats-json " + stats.string());
  INFO("resumed run: " << res.err);
  REQUIRE(res.code == 0);
  CHECK(snapshot(out, extra(out)) == snapshot(ref, extra(ref)));
  CHECK_FALSE(fs::exists(out / "journal"));
  const auto j = nlohmann::json::parse(slurp(stats));
  const auto resumed = j["frames"][0]["bricks_resumed"].get<uint64_t>();
  if (c.resumed)
    CHECK(resumed > 0);
  else
    CHECK(resumed == 0);
  if (c.options.find("--memory-limit") != std::string::npos)  // the spilled cell really spilled
    CHECK(j["frames"][0]["spill"]["flushes"].get<uint64_t>() > 0);
}

}  // namespace

TEST_CASE("resume matrix: options x crash points resume byte-identical", "[cli][resume][matrix]") {
  fs::path d = fresh_dir("resume_matrix");
  // Built-in scenes carry no velocity or density: a ball file that does.
  const fs::path ball = d / "ball.ply";
  write_attribute_ball(ball, 0.2, 0.01, [](float x, float y, float z) {
    return std::array<float, 3>{y, -x, 0.5f * z};
  }, true);
  const std::string attrs =
      ball.string() + " -r 0.01 --quiet --brick-cells 16 --attributes velocity,density";
  const std::vector<Cell> cells = {
      {"", "chunks:4:TERM", 143, true, ""},
      // Pass 1 journals the bricks whose raw mesh is empty (nothing to smooth).
      {"--mesh-smoothing 2", "pass1:1", 137, true, ""},
      {"--mesh-smoothing 2 --normals area", "chunks:5", 137, true, ""},
      {attrs, "journal:6:INT", 130, true, ""},
      {"--normals field", "manifest:2", 137, true, ""},  // 1: the empty initial manifest
      // --field-vdb resumes by recomputing every brick (the grid needs each brick's field);
      // the chunks and the grid come out byte-identical.
      {"", "vdb:1", 137, false, "f.vdb"},
      {"--memory-limit 64M", "chunks:4", 137, true, ""},
  };
  for (size_t i = 0; i < cells.size(); ++i) run_cell(d, cells[i], int(i));
  fs::remove_all(d);
}

// Frames d/f_<f>.ply (ascii, with ids) of `n` random points in a ball of `radius` moved by
// `step` along x per frame.
static void write_ball_sequence(const fs::path& d, size_t n, unsigned seed,
                                std::initializer_list<int> frames, double radius, double step) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<std::array<double, 3>> pts;
  while (pts.size() < n) {
    std::array<double, 3> p{u(rng), u(rng), u(rng)};
    if (p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= 1.0) pts.push_back(p);
  }
  for (int f : frames) {
    std::ofstream ply(d / ("f_" + std::to_string(f) + ".ply"));
    ply << "ply\nformat ascii 1.0\nelement vertex " << pts.size()
        << "\nproperty float x\nproperty float y\nproperty float z\nproperty int id\nend_header\n";
    for (size_t i = 0; i < pts.size(); ++i)
      ply << radius * pts[i][0] + step * f << " " << radius * pts[i][1] << " "
          << radius * pts[i][2] << " " << i << "\n";
  }
}

TEST_CASE("resume matrix: apkg07 resumes its first frame, refuses a later half-done one at start",
          "[cli][resume][matrix][apkg07]") {
  fs::path d = fresh_dir("resume_apkg");
  // Two frames of a jittered ball with particle ids (the carry needs them), moving slightly.
  write_ball_sequence(d, 6000, 5, {1, 2}, 0.12, 0.004);
  const std::string in = (d / "f_{}.ply").string() +
                         " --frames 1:2 -r 0.01 --method apkg07 --quiet --brick-cells 16 -o ";
  const fs::path ref = d / "ref", out = d / "run";
  REQUIRE(run_cli("reconstruct " + in + ref.string()).code == 0);
  ChunkCacheReader rc(ref);
  REQUIRE(rc.manifest().frames.size() == 2);
  const size_t first = rc.manifest().frames[0].chunks.size();
  REQUIRE(first > 4);
  // Mid first frame: resumable, byte-identical.
  CHECK(run_cli_env("SURFSTREAM_CRASH_AFTER=chunks:3", "reconstruct " + in + out.string()).code ==
        137);
  RunResult r = run_cli("reconstruct " + in + out.string() + " --resume");
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(snapshot(out) == snapshot(ref));
  // Mid second frame: refused at start, before any frame is read (frame 2's input is gone).
  fs::remove_all(out);
  CHECK(run_cli_env("SURFSTREAM_CRASH_AFTER=chunks:" + std::to_string(first + 3),
                    "reconstruct " + in + out.string())
            .code == 137);
  fs::rename(d / "f_2.ply", d / "f_2.moved");
  RunResult refused = run_cli("reconstruct " + in + out.string() + " --resume");
  INFO(refused.err);
  CHECK(refused.code == 1);
  CHECK(count_lines(refused.err) == 1);
  CHECK(refused.err.rfind("surfstream: resume: cannot resume frame 2 ", 0) == 0);
  CHECK(refused.err.find("before any work") != std::string::npos);
  fs::remove_all(d);
}

TEST_CASE("resume matrix: a signal between the frames of a sequence stops it, skips nothing",
          "[cli][resume][matrix][exitcode]") {
  fs::path d = fresh_dir("resume_seq_signal");
  write_ball_sequence(d, 3000, 7, {1, 2, 3}, 0.1, 0.005);
  const std::string in =
      (d / "f_{}.ply").string() + " --frames 1:3 -r 0.01 --quiet --brick-cells 16 -o ";
  const fs::path ref = d / "ref", out = d / "run";
  REQUIRE(run_cli("reconstruct " + in + ref.string()).code == 0);
  // SIGINT while frame 1's manifest is written (manifest 1 is the empty initial one): frame 1
  // completes, the read of frame 2 stops the job. A signal is not a bad frame to skip.
  RunResult r = run_cli_env("SURFSTREAM_CRASH_AFTER=manifest:2:INT", "reconstruct " + in + out.string());
  INFO(r.err);
  CHECK(r.code == 130);
  CHECK(r.err.find("interrupted by SIGINT") != std::string::npos);
  CHECK(r.err.find("skipping frame") == std::string::npos);
  {
    ChunkCacheReader rc(out);
    REQUIRE(rc.manifest().frames.size() == 1);
    CHECK(rc.manifest().frames[0].index == 1);
    CHECK(rc.manifest().frames[0].complete);
  }
  RunResult resumed = run_cli("reconstruct " + in + out.string() + " --resume");
  INFO(resumed.err);
  REQUIRE(resumed.code == 0);
  CHECK(snapshot(out) == snapshot(ref));
  fs::remove_all(d);
}
