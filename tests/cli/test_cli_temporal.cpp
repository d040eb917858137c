// --temporal end to end: a rigidly translating body whose particles jitter anew every frame
// moves rigidly with the filter and measurably not without; the carried state (OUTDIR/state)
// makes resumes after kill -9 / SIGTERM, A:M + --resume to B, bricks 16 vs 64 and a spilled
// run byte-identical to the uninterrupted run; a damaged or missing state file is a one-line
// error; a gap in the frames resets the state and says so.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>

#include "cache_helpers.h"
#include "cli_helpers.h"
#include "io/job/carried_state.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

constexpr double kR = 0.01, kH = 2 * kR;  // particle radius, lattice spacing
const double kStep[3] = {0.37 * kH, 0.11 * kH, 0.05 * kH};  // translation per frame

// Frames 0..n-1 of a lattice ball (radius `rad` h, fixed 0.2 h jitter) translated by kStep per
// frame, every particle jittered anew each frame by ±`noise` h; ids; binary PLY. Frames in
// `skip` are not written (a gap).
// A lattice ball of radius `rad` h, each particle jittered by ±0.2 h (draws from `rng`).
std::vector<std::array<double, 3>> jittered_ball(double rad, std::mt19937_64& rng) {
  const int m = int(rad) + 1;
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<std::array<double, 3>> base;
  for (int k = -m; k <= m; ++k)
    for (int j = -m; j <= m; ++j)
      for (int i = -m; i <= m; ++i)
        if (i * i + j * j + k * k <= rad * rad)
          base.push_back({(i + 0.2 * u(rng)) * kH, (j + 0.2 * u(rng)) * kH, (k + 0.2 * u(rng)) * kH});
  return base;
}

void write_frames(const fs::path& dir, int n, double noise, std::vector<int> skip = {},
                  double rad = 5.5) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const std::vector<std::array<double, 3>> base = jittered_ball(rad, rng);
  for (int f = 0; f < n; ++f) {
    std::vector<std::array<float, 3>> p(base.size());
    for (size_t i = 0; i < base.size(); ++i)
      for (int a = 0; a < 3; ++a) p[i][a] = float(base[i][a] + f * kStep[a] + noise * kH * u(rng));
    if (std::find(skip.begin(), skip.end(), f) != skip.end()) continue;
    std::ofstream o(dir / ("f_" + std::to_string(f) + ".ply"), std::ios::binary);
    o << "ply\nformat binary_little_endian 1.0\nelement vertex " << p.size()
      << "\nproperty float x\nproperty float y\nproperty float z\nproperty int id\nend_header\n";
    for (size_t i = 0; i < p.size(); ++i) {
      const int32_t id = int32_t(i);
      o.write(reinterpret_cast<const char*>(p[i].data()), 12);
      o.write(reinterpret_cast<const char*>(&id), 4);
    }
  }
}

// Frames 0..n-1 of the same jittered ball (no per-frame noise) rotated by `deg` degrees per
// frame about (1, 2, 3) through the origin.
std::array<double, 9> rotation_matrix(double deg) {
  const double l = std::sqrt(14.0), a[3] = {1 / l, 2 / l, 3 / l}, t = deg * M_PI / 180;
  const double c = std::cos(t), s = std::sin(t), C = 1 - c;
  return {c + a[0] * a[0] * C,        a[0] * a[1] * C - a[2] * s, a[0] * a[2] * C + a[1] * s,
          a[1] * a[0] * C + a[2] * s, c + a[1] * a[1] * C,        a[1] * a[2] * C - a[0] * s,
          a[2] * a[0] * C - a[1] * s, a[2] * a[1] * C + a[0] * s, c + a[2] * a[2] * C};
}

void write_rotating(const fs::path& dir, int n, double deg, double rad = 5.5) {
  std::mt19937_64 rng(7);
  std::vector<std::array<double, 3>> p = jittered_ball(rad, rng);
  const std::array<double, 9> R = rotation_matrix(deg);
  for (int f = 0; f < n; ++f) {
    std::ofstream o(dir / ("f_" + std::to_string(f) + ".ply"), std::ios::binary);
    o << "ply\nformat binary_little_endian 1.0\nelement vertex " << p.size()
      << "\nproperty double x\nproperty double y\nproperty double z\nproperty int id\n"
         "end_header\n";
    for (size_t i = 0; i < p.size(); ++i) {
      const int32_t id = int32_t(i);
      o.write(reinterpret_cast<const char*>(p[i].data()), 24);
      o.write(reinterpret_cast<const char*>(&id), 4);
      std::array<double, 3> q{};
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) q[r] += R[3 * r + c] * p[i][c];
      p[i] = q;
    }
  }
}

// Mean surface radius about the body's known centre in 8 (z) × 16 (azimuth) direction bins.
// With `body` (row-major rotation matrices per frame), the vertices are rotated back by the
// frame's transposed rotation instead of translated back.
std::vector<double> radial_profile(const DecodedMesh& m, int frame,
                                   const std::vector<std::array<double, 9>>* body = nullptr) {
  std::vector<double> sum(128, 0), cnt(128, 0);
  for (size_t v = 0; v < m.vertex_count(); ++v) {
    double d[3];
    for (int a = 0; a < 3; ++a) d[a] = m.positions[3 * v + a] - (body ? 0.0 : frame * kStep[a]);
    if (body) {
      const std::array<double, 9>& R = (*body)[size_t(frame)];
      double q[3] = {0, 0, 0};
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) q[r] += R[3 * c + r] * d[c];
      std::memcpy(d, q, sizeof d);
    }
    const double rad = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    const int zb = std::clamp(int((d[2] / rad + 1) * 4), 0, 7);
    const int ab = std::clamp(int((std::atan2(d[1], d[0]) + M_PI) / (2 * M_PI) * 16), 0, 15);
    sum[zb * 16 + ab] += rad;
    cnt[zb * 16 + ab] += 1;
  }
  for (int b = 0; b < 128; ++b) sum[b] = cnt[b] > 0 ? sum[b] / cnt[b] : NAN;
  return sum;
}

// Mean over frame pairs (f-1, f), f = 2..n-1, of the RMS change of the radial profile after
// removing the known motion, in units of r: 0 for a surface that moves rigidly.
double shape_change_r(const fs::path& cache, int n,
                      const std::vector<std::array<double, 9>>* body = nullptr) {
  double total = 0;
  std::vector<double> prev = radial_profile(welded(cache, 1), 1, body);
  for (int f = 2; f < n; ++f) {
    const std::vector<double> cur = radial_profile(welded(cache, f), f, body);
    double s = 0;
    int k = 0;
    for (int b = 0; b < 128; ++b)
      if (!std::isnan(cur[b]) && !std::isnan(prev[b])) s += (cur[b] - prev[b]) * (cur[b] - prev[b]), ++k;
    total += std::sqrt(s / k);
    prev = cur;
  }
  return total / (n - 2) / kR;
}

// Every file under frames/ and state/ with its bytes.
std::map<std::string, std::string> snapshot(const fs::path& dir) {
  return cache_file_bytes(dir, {"frames", "state"}, /*skip_missing=*/true);
}

std::string state_file(const fs::path& cache, int frame) {
  return slurp(cache / "state" / ("frame_" + std::to_string(frame) + ".state"));
}

struct Seq {
  fs::path d;
  std::string in;
  RunResult run(const std::string& name, const std::string& extra, const std::string& env = "") {
    RunResult r = run_cli_env(env, "reconstruct " + in + " -o " + (d / name).string() +
                                       " --stats-json " + (d / (name + ".json")).string() + " " +
                                       extra);
    return r;
  }
  nlohmann::json stats(const std::string& name) {
    return nlohmann::json::parse(slurp(d / (name + ".json")));
  }
};

Seq make_seq(const std::string& tag, int n, double noise, std::vector<int> skip = {},
             double rad = 5.5) {
  Seq s{fresh_dir(tag), ""};
  write_frames(s.d, n, noise, skip, rad);
  s.in = (s.d / "f_{}.ply").string() + " -r 0.01 --quiet --frames 0:" + std::to_string(n - 1);
  return s;
}

}  // namespace

TEST_CASE("temporal: a jittered rigidly translating body moves rigidly with --temporal",
          "[cli][temporal]") {
  Seq s = make_seq("temporal_rigid", 6, 0.08);
  REQUIRE(s.run("plain", "--brick-cells 1024").code == 0);
  RunResult t = s.run("filtered", "--brick-cells 1024 --temporal");
  INFO(t.err);
  REQUIRE(t.code == 0);
  const double plain = shape_change_r(s.d / "plain", 6);
  const double filtered = shape_change_r(s.d / "filtered", 6);
  INFO("shape change per frame: plain " << plain << " r, --temporal " << filtered << " r");
  CHECK(plain > 0.05);               // the jitter re-shapes the plain surface every frame
  CHECK(filtered < 0.5 * plain);     // the filter removes most of it
  // The filtered body is not left behind: its centroid follows the motion within 0.1 r.
  const DecodedMesh m = welded(s.d / "filtered", 5);
  double c[3] = {0, 0, 0};
  for (size_t v = 0; v < m.vertex_count(); ++v)
    for (int a = 0; a < 3; ++a) c[a] += m.positions[3 * v + a] / double(m.vertex_count());
  for (int a = 0; a < 3; ++a) CHECK(std::abs(c[a] - 5 * kStep[a]) < 0.1 * kR);
  const nlohmann::json st = s.stats("filtered");
  CHECK(st["frames"][0]["temporal"]["state"] == "fresh");
  CHECK(st["frames"][3]["temporal"]["state"] == "carried");
  CHECK(st["frames"][3]["temporal"]["carried"].get<int>() > 500);
  CHECK(st["temporal_resets"] == 0);
  // Off, the option leaves no state behind and the manifest does not name it.
  CHECK_FALSE(fs::exists(s.d / "plain" / "state"));
  CHECK(slurp(s.d / "plain" / "manifest.json").find("\"temporal\"") == std::string::npos);
  CHECK(slurp(s.d / "filtered" / "manifest.json").find("\"temporal\"") != std::string::npos);
  fs::remove_all(s.d);
}

TEST_CASE("temporal: a rotating body turns without lag (the particle filter lags)",
          "[cli][temporal]") {
  const fs::path d = fresh_dir("temporal_rotate");
  constexpr int n = 6;
  write_rotating(d, n, 5.0);
  std::vector<std::array<double, 9>> body(n);
  const std::array<double, 9> R = rotation_matrix(5.0);
  body[0] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  for (int f = 1; f < n; ++f) {
    body[f] = {};
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c)
        for (int k = 0; k < 3; ++k) body[f][3 * r + c] += R[3 * r + k] * body[f - 1][3 * k + c];
  }
  const std::string in = (d / "f_{}.ply").string() + " -r 0.01 --quiet --brick-cells 1024 " +
                         "--frames 0:" + std::to_string(n - 1) + " -o ";
  double change[3];
  const char* opts[3] = {"", "--temporal", "--temporal --temporal-predict particle"};
  for (int k = 0; k < 3; ++k) {
    RunResult r = run_cli("reconstruct " + in + (d / std::to_string(k)).string() + " " + opts[k]);
    INFO(r.err);
    REQUIRE(r.code == 0);
    change[k] = shape_change_r(d / std::to_string(k), n, &body);
  }
  INFO("shape change per frame in the body frame: plain " << change[0] << " r, --temporal "
       << change[1] << " r, particle filter " << change[2] << " r");
  CHECK(change[1] < change[0] + 0.002);  // the neighbours' affine motion is the rotation
  CHECK(change[2] > 2 * change[0]);      // the particle's own trend lags the turn
  fs::remove_all(d);
}

TEST_CASE("temporal: bricks 16 vs 64, a spilled run and resumes give identical output",
          "[cli][temporal][resume]") {
  Seq s = make_seq("temporal_resume", 5, 0.08);
  const std::string opts = "--temporal --brick-cells 16 ";
  REQUIRE(s.run("ref", opts).code == 0);
  const auto ref = snapshot(s.d / "ref");
  REQUIRE(ref.count("state/frame_4.state") == 1);
  CHECK(ref.size() > 5 * 8);
  // Only the last frame's state is kept.
  size_t states = 0;
  for (const auto& [name, bytes] : ref) states += name.rfind("state/", 0) == 0;
  CHECK(states == 1);

  SECTION("bricks 64: the same welded meshes and the same state") {
    REQUIRE(s.run("b64", "--temporal --brick-cells 64").code == 0);
    for (int f = 0; f < 5; ++f) {
      const DecodedMesh a = welded(s.d / "ref", f), b = welded(s.d / "b64", f);
      CHECK(a.positions == b.positions);
      CHECK(a.triangles == b.triangles);
    }
    CHECK(state_file(s.d / "b64", 4) == state_file(s.d / "ref", 4));
  }
  SECTION("spilled under a small --memory-limit: chunk for chunk") {
    Seq big = make_seq("temporal_ooc", 3, 0.08, {}, 22);  // 45k particles: the bins spill
    REQUIRE(big.run("in", opts).code == 0);
    RunResult r = big.run("ooc", opts + "--memory-limit 53M --threads 2");
    INFO(r.err);
    REQUIRE(r.code == 0);
    const nlohmann::json st = big.stats("ooc");
    CHECK(st["frames"][2]["spill"]["flushes"].get<int>() > 0);
    CHECK(st["frames"][2]["temporal"]["carried"].get<int>() > 40000);
    CHECK(snapshot(big.d / "ooc") == snapshot(big.d / "in"));
    fs::remove_all(big.d);
  }
  SECTION("kill -9 mid-frame, between the state write and the manifest, and SIGTERM") {
    for (std::string point : {"chunks:30", "state:2", "journal:61"}) {
      INFO("crash point " << point);
      const std::string name = "crash_" + point.substr(0, point.find(':'));
      CHECK(s.run(name, opts, "SURFSTREAM_CRASH_AFTER=" + point).code == 128 + 9);
      RunResult r = s.run(name, opts + "--resume");
      INFO(r.err);
      REQUIRE(r.code == 0);
      CHECK(snapshot(s.d / name) == ref);
      if (point == "state:2") {  // frame 0 complete, frame 1's bricks all journaled
        const nlohmann::json st = s.stats(name);
        CHECK(st["frames_resumed"] == 1);
        CHECK(st["frames"][0]["temporal"]["state"] == "loaded");
        CHECK(st["frames"][0]["bricks_resumed"].get<int>() > 0);
      }
    }
    for (double delay : {0.3, 0.8}) {
      const std::string name = "term" + std::to_string(int(delay * 10));
      RunResult k = run_cli_killed("reconstruct " + s.in + " -o " + (s.d / name).string() + " " +
                                       opts, "TERM", delay);
      if (!fs::exists(s.d / name / "manifest.json")) continue;
      INFO("SIGTERM after " << delay << " s, exit " << k.code);
      REQUIRE(s.run(name, opts + "--resume").code == 0);
      CHECK(snapshot(s.d / name) == ref);
    }
  }
  SECTION("frames 0:2, then --resume to 0:4, equals 0:4") {
    const std::string in_all = s.in;
    s.in = (s.d / "f_{}.ply").string() + " -r 0.01 --quiet --frames 0:2";
    REQUIRE(s.run("ext", opts).code == 0);
    CHECK(fs::exists(s.d / "ext" / "state" / "frame_2.state"));
    s.in = in_all;
    RunResult r = s.run("ext", opts + "--resume");
    INFO(r.err);
    REQUIRE(r.code == 0);
    CHECK(snapshot(s.d / "ext") == ref);

    SECTION("a damaged or missing state file is a one-line error") {
      s.in = (s.d / "f_{}.ply").string() + " -r 0.01 --quiet --frames 0:2";
      REQUIRE(s.run("bad", opts).code == 0);
      s.in = in_all;
      const fs::path st = s.d / "bad" / "state" / "frame_2.state";
      const std::string good = slurp(st);
      std::string bytes = good;
      bytes[bytes.size() / 2] ^= 0x5a;
      std::ofstream(st, std::ios::binary | std::ios::trunc) << bytes;
      RunResult b = s.run("bad", opts + "--resume");
      CHECK(b.code == 1);
      CHECK(count_lines(b.err) == 1);
      CHECK(b.err.find("corrupt state file") != std::string::npos);
      // An intact file whose temporal section is missing, or does not parse.
      CarriedState cs = decode_carried_state(
          std::span(reinterpret_cast<const uint8_t*>(good.data()), good.size()), "state");
      for (const bool drop : {true, false}) {
        if (drop) cs.sections.erase("temporal");
        else cs.sections["temporal"] = {1, 2, 3};
        write_carried_state(s.d / "bad", cs);
        RunResult c = s.run("bad", opts + "--resume");
        CHECK(c.code == 1);
        CHECK(count_lines(c.err) == 1);
        CHECK(c.err.find(drop ? "frame_2.state: no temporal section in the state file"
                              : "frame_2.state: corrupt state section (temporal section too "
                                "short)") != std::string::npos);
      }
      fs::remove(st);
      RunResult m = s.run("bad", opts + "--resume");
      CHECK(m.code == 1);
      CHECK(count_lines(m.err) == 1);
      CHECK(m.err.find("is missing") != std::string::npos);
    }
  }
  fs::remove_all(s.d);
}

TEST_CASE("temporal: a gap in the frames resets the state and says so", "[cli][temporal]") {
  Seq s = make_seq("temporal_gap", 6, 0.08, {3});
  // One quantization grid for both runs below (a run's grid is its first frame's otherwise).
  const std::string opts = "--temporal --brick-cells 1024 --domain -0.3,-0.3,-0.3,0.5,0.5,0.5";
  s.in = (s.d / "f_{}.ply").string() + " -r 0.01 --frames 0:5";  // not quiet: the notes
  RunResult r = s.run("gap", opts);
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(r.err.find("frame 4: temporal state reset: frame 3 is missing") != std::string::npos);
  const nlohmann::json st = s.stats("gap");
  CHECK(st["temporal_resets"] == 1);
  CHECK(st["frames"][3]["index"] == 4);
  CHECK(st["frames"][3]["temporal"]["state"] == "reset_gap");
  CHECK(st["frames"][3]["temporal"]["carried"] == 0);
  // After the reset frame 4 is what a run starting at frame 4 makes.
  s.in = (s.d / "f_{}.ply").string() + " -r 0.01 --quiet --frames 4:5";
  REQUIRE(s.run("alone", opts).code == 0);
  CHECK(chunk_hashes(s.d / "gap", 4) == chunk_hashes(s.d / "alone", 4));
  CHECK(chunk_hashes(s.d / "gap", 5) == chunk_hashes(s.d / "alone", 5));
  // The note names what is reset: only the spray hysteresis here.
  s.in = (s.d / "f_{}.ply").string() + " -r 0.01 --frames 0:5";
  RunResult sp = s.run("spray_gap", "--spray --spray-hysteresis 2 --brick-cells 1024");
  INFO(sp.err);
  REQUIRE(sp.code == 0);
  CHECK(sp.err.find("frame 4: spray hysteresis reset: frame 3 is missing") != std::string::npos);
  // Input without ids cannot be filtered: a one-line error.
  {
    std::ofstream xyz(s.d / "p.xyz", std::ios::binary);
    for (int i = 0; i < 300; ++i) {
      const float p[3] = {0.02f * (i % 7), 0.02f * (i / 7 % 7), 0.02f * (i / 49)};
      xyz.write(reinterpret_cast<const char*>(p), 12);
    }
  }
  RunResult n = run_cli("reconstruct " + (s.d / "p.xyz").string() +
                        " -r 0.01 --quiet --temporal -o " + (s.d / "noid").string());
  CHECK(n.code == 1);
  CHECK(count_lines(n.err) == 1);
  CHECK(n.err.find("--temporal needs particle ids") != std::string::npos);
  fs::remove_all(s.d);
}

TEST_CASE("temporal: a range starting mid-sequence without the state before it is refused",
          "[cli][temporal]") {
  // A job-array task whose predecessor has not run: frame 2's state would start fresh and the
  // frames would differ from one run over 0:3. Refused up front (no cache), unless --fresh-state.
  Seq s = make_seq("temporal_range", 4, 0.08);
  const std::string opts = "--temporal --brick-cells 1024 --domain -0.3,-0.3,-0.3,0.5,0.5,0.5";
  const std::string seq = (s.d / "f_{}.ply").string() + " -r 0.01 --quiet --frames ";
  s.in = seq + "2:3";
  RunResult r = s.run("late", opts + " --resume");
  CHECK(r.code == 1);
  CHECK(count_lines(r.err) == 1);
  CHECK(r.err.rfind("surfstream: settings: --temporal carries state from frame to frame", 0) == 0);
  CHECK(r.err.find("no state of frame 1") != std::string::npos);
  CHECK_FALSE(fs::exists(s.d / "late" / "manifest.json"));
  RunResult sp = s.run("late_spray", "--spray --spray-hysteresis 2 --brick-cells 1024");
  CHECK(sp.code == 1);
  CHECK(sp.err.find("--spray-hysteresis carries state") != std::string::npos);
  // Chained ranges (task 2 after task 1, --resume into one cache) equal one run over 0:3.
  s.in = seq + "0:3";
  REQUIRE(s.run("whole", opts).code == 0);
  s.in = seq + "0:1";
  REQUIRE(s.run("chained", opts + " --resume").code == 0);
  s.in = seq + "2:3";
  REQUIRE(s.run("chained", opts + " --resume").code == 0);
  for (int f = 0; f < 4; ++f) CHECK(chunk_hashes(s.d / "chained", f) == chunk_hashes(s.d / "whole", f));
  // --fresh-state: the user asks for the fresh start; frame 2 then starts the filter anew.
  RunResult fresh = s.run("fresh", opts + " --fresh-state");
  INFO(fresh.err);
  REQUIRE(fresh.code == 0);
  CHECK(s.stats("fresh")["frames"][0]["temporal"]["state"] == "fresh");
  CHECK(chunk_hashes(s.d / "fresh", 2) != chunk_hashes(s.d / "whole", 2));
  fs::remove_all(s.d);
}
