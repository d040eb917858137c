// Bad input through the real CLI: every case exits 1 with one line "surfstream: <stage>: ..."
// on stderr and leaves no complete-looking cache behind.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include "cli_helpers.h"

using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

void write_text(const fs::path& p, const std::string& s) {
  std::ofstream f(p, std::ios::binary);
  f << s;
}

std::string ply_ascii(const std::vector<std::array<double, 3>>& pts, long declared = -1) {
  std::ostringstream s;
  s << "ply\nformat ascii 1.0\nelement vertex " << (declared < 0 ? long(pts.size()) : declared)
    << "\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
  for (auto& p : pts) s << p[0] << " " << p[1] << " " << p[2] << "\n";
  return s.str();
}

std::vector<std::array<double, 3>> small_cloud() {
  std::vector<std::array<double, 3>> pts;
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 4; ++j)
      for (int i = 0; i < 4; ++i) pts.push_back({0.02 * i, 0.02 * j, 0.02 * k});
  return pts;
}

bool has_complete_frame(const fs::path& out) {
  if (!fs::exists(out / "manifest.json")) return false;
  return slurp(out / "manifest.json").find("\"complete\": true") != std::string::npos ||
         slurp(out / "manifest.json").find("\"complete\":true") != std::string::npos;
}

// "surfstream: <stage>: " with one of engine/error.h's stages.
bool has_stage_prefix(const std::string& err) {
  for (const char* stage : {"settings", "input", "lattice", "field", "mesh", "encode", "output",
                            "resume"})
    if (err.rfind(std::string("surfstream: ") + stage + ": ", 0) == 0) return true;
  return false;
}

void expect_clean_failure(const std::string& args, const fs::path& out, const std::string& needle) {
  RunResult r = run_cli(args);
  INFO("args: " << args << "\nstderr: " << r.err);
  CHECK(r.code == 1);  // a runtime or input error (2 is a malformed command line)
  CHECK(count_lines(r.err) == 1);
  CHECK(has_stage_prefix(r.err));
  CHECK(r.err.find(needle) != std::string::npos);
  CHECK_FALSE(has_complete_frame(out));
}

}  // namespace

TEST_CASE("cli: bad input gives one line, exit 1 and no cache", "[cli][badinput]") {
  fs::path d = fresh_dir("badinput");
  fs::path out = d / "cache";
  const std::string o = " -o " + out.string() + " --quiet ";

  expect_clean_failure("reconstruct " + (d / "missing.ply").string() + o + "-r 0.01", out,
                       "missing.ply");
  write_text(d / "empty.ply", "");
  expect_clean_failure("reconstruct " + (d / "empty.ply").string() + o + "-r 0.01", out,
                       "empty.ply");
  auto pts = small_cloud();
  std::string good = ply_ascii(pts);
  write_text(d / "trunc.ply", good.substr(0, good.size() / 2));
  expect_clean_failure("reconstruct " + (d / "trunc.ply").string() + o + "-r 0.01", out,
                       "trunc.ply");
  write_text(d / "claims.ply", ply_ascii(pts, 1000));
  expect_clean_failure("reconstruct " + (d / "claims.ply").string() + o + "-r 0.01", out,
                       "claims.ply");
  write_text(d / "garbage.bgeo", std::string("\x1f\x8b\x08\x00garbage-not-gzip-at-all", 27));
  expect_clean_failure("reconstruct " + (d / "garbage.bgeo").string() + o + "-r 0.01", out,
                       "garbage.bgeo");
  write_text(d / "garbage2.bgeo", std::string("Bgeo") + "V" + std::string(40, '\xff'));
  expect_clean_failure("reconstruct " + (d / "garbage2.bgeo").string() + o + "-r 0.01", out,
                       "garbage2.bgeo");

  // NaN / Inf: reported with a count, skipped with --drop-invalid.
  auto bad = pts;
  bad[3][1] = std::numeric_limits<double>::quiet_NaN();
  bad[7][0] = std::numeric_limits<double>::infinity();
  write_text(d / "nan.ply", ply_ascii(bad));
  expect_clean_failure("reconstruct " + (d / "nan.ply").string() + o + "-r 0.01", out,
                       "2 particles have NaN/Inf");
  RunResult ok = run_cli("reconstruct " + (d / "nan.ply").string() + o + "-r 0.01 --drop-invalid");
  CHECK(ok.code == 0);
  CHECK(has_complete_frame(out));
  fs::remove_all(out);

  // Zero particles (a valid header with no vertices; and all clipped away).
  write_text(d / "zero.ply", ply_ascii({}));
  expect_clean_failure("reconstruct " + (d / "zero.ply").string() + o + "-r 0.01", out,
                       "no particles");
  write_text(d / "good.ply", good);
  expect_clean_failure("reconstruct " + (d / "good.ply").string() + o +
                           "-r 0.01 --clip-box 5,5,5,6,6,6",
                       out, "no particles");

  // Absurd parameters.
  const std::string in = "reconstruct " + (d / "good.ply").string() + o;
  expect_clean_failure(in + "-r 0", out, "particle-radius");
  expect_clean_failure(in + "-r -1", out, "particle-radius");
  expect_clean_failure(in + "-r 0.01 --cell-size 0", out, "cell-size");
  expect_clean_failure(in + "-r 0.01 --cell-size -0.5", out, "cell-size");
  expect_clean_failure(in + "-r 0.01 --kernel-radius 1", out, "kernel-radius");
  expect_clean_failure(in + "-r 0.01 --brick-cells 2", out, "brick-cells");
  expect_clean_failure(in + "-r 0.01 --method nope", out, "method");

  // Lattice / quantization overflow: far from the anchor at a tiny cell size.
  std::vector<std::array<double, 3>> far = pts;
  for (auto& p : far) p[0] += 1.0e5;
  write_text(d / "far.ply", ply_ascii(far));
  expect_clean_failure("reconstruct " + (d / "far.ply").string() + o + "-r 0.01", out,
                       "anchor");

  // OUTDIR problems.
  write_text(d / "afile", "x");
  expect_clean_failure("reconstruct " + (d / "good.ply").string() + " -o " +
                           (d / "afile").string() + " -r 0.01 --quiet",
                       d / "afile", "not a directory");
  expect_clean_failure("reconstruct " + (d / "good.ply").string() +
                           " -o /proc/surfstream_no_such_dir -r 0.01 --quiet",
                       d / "nothing", "surfstream_no_such_dir");

  // An existing cache is refused unless --overwrite.
  REQUIRE(run_cli(in + "-r 0.01").code == 0);
  REQUIRE(has_complete_frame(out));
  RunResult again = run_cli(in + "-r 0.01");
  CHECK(again.code == 1);
  CHECK(has_stage_prefix(again.err));
  CHECK(again.err.find("--overwrite") != std::string::npos);
  CHECK(count_lines(again.err) == 1);
  CHECK(run_cli(in + "-r 0.01 --overwrite").code == 0);

  // A pattern without --frames, and a malformed frame range.
  expect_clean_failure("reconstruct " + (d / "f_{}.ply").string() + o + "-r 0.01", out.string() + "_x",
                       "--frames");
  expect_clean_failure("reconstruct " + (d / "f_{}.ply").string() + o + "-r 0.01 --frames 5:1",
                       out.string() + "_x", "5:1");
  fs::remove_all(d);
}
