// Distributed runs (io/job/shard.h, io/cache_lock.h): a frame split into shards run one after
// another, at the same time, killed and resumed, or as mpirun ranks composes a cache
// byte-identical to one process (chunk files and manifest.json; also with --lod-region, whose
// merged levels the composer builds), `verify` passes; two
// processes writing different frames of one cache at the same time keep both; what cannot be
// sharded is refused with one line.
#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <random>

#include "cache_helpers.h"
#include "cli_helpers.h"
#include "spray_slab.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

// Every file under frames/ plus manifest.json, with its bytes.
std::map<std::string, std::string> cache_files(const fs::path& dir) {
  std::map<std::string, std::string> files = cache_file_bytes(dir);
  files["manifest.json"] = slurp(dir / "manifest.json");
  return files;
}

/// Runs every command at the same time (sh background jobs) and returns the exit codes.
std::vector<int> run_together(const std::vector<std::string>& args, const std::string& env = "") {
  static fs::path dir = fresh_dir("shard_codes");
  static int n = 0;
  std::string cmd;
  std::vector<fs::path> codes;
  for (const std::string& a : args) {
    codes.push_back(dir / ("code" + std::to_string(n++)));
    cmd += "(" + env + " " + std::string(SURFSTREAM_CLI_PATH) + " " + a +
           " >/dev/null 2>&1 </dev/null; echo $? > " + codes.back().string() + ") & ";
  }
  cmd += "wait";
  REQUIRE(std::system(("sh -c '" + cmd + "'").c_str()) == 0);
  std::vector<int> out;
  for (const fs::path& c : codes) out.push_back(std::stoi(slurp(c)));
  return out;
}

bool verify_ok(const fs::path& dir) {
  const RunResult v = run_cli("verify " + dir.string());
  INFO(v.out);
  return v.code == 0 && v.out.find(": OK") != std::string::npos;
}

bool have_mpirun() {
  if (std::system("command -v mpirun >/dev/null 2>&1") == 0) return true;
  WARN("mpirun not found (Debian: openmpi-bin): the MPI runs are not tested");
  return false;
}

const std::string kScene =
    "reconstruct scene:dambreak:40000:jitter=0.3 -r 0.01 --quiet --brick-cells 16 --threads 1 ";

// `mpirun -n N surfstream ARGS` as root, oversubscribed, with ENV, output to LOG; the exit code.
int run_mpirun(int n, const std::string& env, const std::string& args, const fs::path& log) {
  const std::string cmd =
      "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1 " +
      env + " mpirun -n " + std::to_string(n) + " --oversubscribe " + SURFSTREAM_CLI_PATH + " " +
      args + " >" + log.string() + " 2>&1";
  return std::system(cmd.c_str());
}

// The cache's files plus OUTDIR/state's (the carried state one process leaves).
std::map<std::string, std::string> cache_with_state(const fs::path& dir) {
  auto files = cache_files(dir);
  for (const auto& e : fs::directory_iterator(dir / "state"))
    files["state/" + e.path().filename().string()] = slurp(e.path());
  return files;
}

}  // namespace

TEST_CASE("shard: 3 shards in turn, at once, or killed and resumed equal one process",
          "[cli][shard]") {
  const fs::path d = fresh_dir("shard");
  REQUIRE(run_cli(kScene + "-o " + (d / "one").string()).code == 0);
  const auto ref = cache_files(d / "one");
  REQUIRE(ref.size() > 100);

  // In turn: no manifest lists the frame until the last shard has written its fragment.
  const fs::path seq = d / "seq";
  for (int i = 0; i < 3; ++i) {
    const RunResult r =
        run_cli(kScene + "-o " + seq.string() + " --shard " + std::to_string(i) + "/3");
    INFO(r.err);
    REQUIRE(r.code == 0);
    if (i < 2) CHECK(ChunkCacheReader(seq).manifest().frames.empty());
  }
  CHECK(cache_files(seq) == ref);
  CHECK(verify_ok(seq));
  // `merge` by hand composes the same bytes again.
  const RunResult m = run_cli("merge " + seq.string());
  CHECK(m.code == 0);
  CHECK(cache_files(seq) == ref);

  // At once (the last one to finish composes, under the cache lock).
  const fs::path par = d / "par";
  std::vector<std::string> args;
  for (int i = 0; i < 3; ++i)
    args.push_back(kScene + "-o " + par.string() + " --shard " + std::to_string(i) + "/3");
  for (int code : run_together(args)) CHECK(code == 0);
  CHECK(cache_files(par) == ref);
  CHECK(verify_ok(par));

  // Shard 1 killed after 5 chunks: the others finish, the frame stays incomplete, `merge`
  // names the missing shard; shard 1 rerun alone with --resume completes it.
  const fs::path kill = d / "kill";
  CHECK(run_cli_env("SURFSTREAM_CRASH_AFTER=chunks:5",
                    kScene + "-o " + kill.string() + " --shard 1/3").code == 128 + 9);
  for (int i : {0, 2})
    CHECK(run_cli(kScene + "-o " + kill.string() + " --shard " + std::to_string(i) + "/3").code ==
          0);
  CHECK(ChunkCacheReader(kill).manifest().frames.empty());
  const RunResult part = run_cli("merge " + kill.string());
  CHECK(part.code == 1);
  CHECK(part.out.find("shard(s) 1 of 3 missing") != std::string::npos);
  const RunResult res = run_cli(kScene + "-o " + kill.string() + " --shard 1/3 --resume");
  INFO(res.err);
  CHECK(res.code == 0);
  CHECK(cache_files(kill) == ref);
  CHECK(verify_ok(kill));
  fs::remove_all(d);
}

TEST_CASE("shard: sph with mesh smoothing out of core, and Slurm's array variables",
          "[cli][shard]") {
  const fs::path d = fresh_dir("shard_sph");
  const std::string sph = "reconstruct scene:ball:40000:jitter=0.3 -r 0.01 --quiet --brick-cells 16 "
                          "--method sph --mesh-smoothing 4 --mesh-smoothing-method taubin ";
  REQUIRE(run_cli(sph + "-o " + (d / "one").string()).code == 0);
  const auto ref = cache_files(d / "one");
  // Array 4-6: task 5 is shard 1 of 3 (SLURM_ARRAY_TASK_MIN handled).
  for (int id : {6, 4, 5}) {
    const RunResult r = run_cli_env(
        "SLURM_ARRAY_TASK_ID=" + std::to_string(id) +
            " SLURM_ARRAY_TASK_MIN=4 SLURM_ARRAY_TASK_COUNT=3",
        sph + "-o " + (d / "sh").string() + " --shard auto --memory-limit 64M --stats-json " +
            (d / ("s" + std::to_string(id) + ".json")).string());
    INFO(r.err);
    REQUIRE(r.code == 0);
  }
  CHECK(fs::exists(d / "sh/shards/000000.1-of-3.json"));
  auto st = nlohmann::json::parse(slurp(d / "s5.json"));
  CHECK(st["frames"][0]["spill"]["flushes"].get<int>() > 0);  // the limit forced spilling
  CHECK(cache_files(d / "sh") == ref);
  CHECK(verify_ok(d / "sh"));
  fs::remove_all(d);
}

TEST_CASE("shard: --lod-region built by the composer, in turn, at once, merged, as mpirun ranks",
          "[cli][shard][lod]") {
  // A region's bricks lie in several shards: the process that composes the frame (the last
  // shard, `merge`, MPI rank 0) builds the merged levels from the composed chunks.
  const fs::path d = fresh_dir("shard_lod_regions");
  const std::string job = "reconstruct scene:dambreak:20000:jitter=0.3 -r 0.01 --quiet "
                          "--brick-cells 16 --threads 1 --lod 2 --lod-region 2 -o ";
  REQUIRE(run_cli(job + (d / "one").string()).code == 0);
  const auto ref = cache_files(d / "one");
  REQUIRE(ChunkCacheReader(d / "one").manifest().frames.at(0).regions.size() > 4);
  const fs::path seq = d / "seq";
  for (int i = 0; i < 3; ++i) {
    const RunResult r = run_cli(job + seq.string() + " --shard " + std::to_string(i) + "/3");
    INFO(r.err);
    REQUIRE(r.code == 0);
  }
  CHECK(cache_files(seq) == ref);
  CHECK(verify_ok(seq));
  CHECK(run_cli("merge " + seq.string()).code == 0);
  CHECK(cache_files(seq) == ref);
  std::vector<std::string> args;
  for (int i = 0; i < 2; ++i)
    args.push_back(job + (d / "par").string() + " --shard " + std::to_string(i) + "/2");
  for (int code : run_together(args)) CHECK(code == 0);
  CHECK(cache_files(d / "par") == ref);
  if (have_mpirun()) {
    CHECK(run_mpirun(2, "", job + (d / "mpi").string(), d / "mpi.log") == 0);
    INFO(slurp(d / "mpi.log"));
    CHECK(cache_files(d / "mpi") == ref);
  }
  fs::remove_all(d);
}

TEST_CASE("shard: what carries state across frames or needs every brick is refused",
          "[cli][shard]") {
  const fs::path d = fresh_dir("shard_refuse");
  const std::string in = "reconstruct scene:ball:3000 -r 0.01 -o " + (d / "c").string() + " ";
  auto refused = [&](const std::string& args, const std::string& what) {
    const RunResult r = run_cli(in + args);
    INFO(args << ": " << r.err);
    CHECK(r.code == 1);
    CHECK(count_lines(r.err) == 1);
    CHECK(r.err.find(what) != std::string::npos);
  };
  refused("--shard 3/3", "0 <= I < N");
  refused("--shard 1-3", "is not I/N or auto");
  refused("--shard auto", "neither a Slurm array task");
  refused("--shard 0/2 --overwrite", "--overwrite would delete");
  refused("--shard 0/2 --merged " + (d / "m.ply").string(), "export after the merge");
  fs::remove_all(d);
}

TEST_CASE("cache: two processes writing different frames at once keep both",
          "[cli][shard][cache]") {
  const fs::path d = fresh_dir("frame_ranges");
  for (int f = 1; f <= 4; ++f) {
    std::ofstream ply(d / ("f_" + std::to_string(f) + ".ply"));
    ply << "ply\nformat ascii 1.0\nelement vertex 512\nproperty float x\nproperty float y\n"
           "property float z\nend_header\n";
    for (int k = 0; k < 8; ++k)
      for (int j = 0; j < 8; ++j)
        for (int i = 0; i < 8; ++i)
          ply << 0.012 * i + 0.003 * f << " " << 0.012 * j << " " << 0.011 * k << "\n";
  }
  // The domain pins every frame's quantization grid (else each range starts its own).
  const std::string in = "reconstruct " + (d / "f_{}.ply").string() +
                         " -r 0.01 --quiet --brick-cells 8 --domain -0.1,-0.1,-0.1,0.3,0.3,0.3 ";
  REQUIRE(run_cli(in + "--frames 1:4 -o " + (d / "one").string()).code == 0);
  const auto ref = cache_files(d / "one");
  for (int round = 0; round < 2; ++round) {
    const fs::path two = d / ("two" + std::to_string(round));
    for (int code : run_together({in + "--frames 1:2 --resume -o " + two.string(),
                                  in + "--frames 3:4 --resume -o " + two.string()}))
      CHECK(code == 0);
    CHECK(ChunkCacheReader(two).manifest().frames.size() == 4);
    CHECK(cache_files(two) == ref);
    CHECK(verify_ok(two));
  }
  fs::remove_all(d);
}

TEST_CASE("mpi: mpirun -n 2 and -n 3 ranks exchanging particles equal one process, spilling",
          "[cli][shard][mpi]") {
  if (!have_mpirun()) return;
  const fs::path d = fresh_dir("mpi");
  const std::string ball = "reconstruct scene:ball:40000:jitter=0.3 -r 0.01 --quiet --brick-cells 16 "
                           "--threads 1 ";
  const std::vector<std::pair<std::string, std::vector<int>>> cases = {
      {"reconstruct scene:dambreak:80000:jitter=0.3 -r 0.01 --quiet --brick-cells 16 --threads 1 "
       "--method zb05 ",
       {2, 3}},
      {ball + "--method sph ", {3}},
      {ball + "--method anisotropic ", {2}},
      {ball + "--mesh-smoothing 4 --mesh-smoothing-method taubin ", {2}},
      // pass 2 reads the particles near every moving vertex: the halo covers 2·R_c
      {ball + "--constrained-smoothing 3 ", {2}}};
  int k = 0;
  for (const auto& [args, ranks] : cases) {
    const fs::path one = d / ("one" + std::to_string(k));
    REQUIRE(run_cli(args + "-o " + one.string()).code == 0);
    const auto ref = cache_files(one);
    for (int n : ranks) {
      const fs::path out = d / ("mpi" + std::to_string(k) + "_" + std::to_string(n));
      const fs::path st = d / ("st" + std::to_string(k) + "_" + std::to_string(n) + ".json");
      const std::string cmd =
          "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1 "
          "SURFSTREAM_EXCHANGE_ROUND_BYTES=65536 "
          "mpirun -n " + std::to_string(n) + " --oversubscribe " + SURFSTREAM_CLI_PATH + " " + args +
          "-o " + out.string() + " --memory-limit 56M --stats-json " + st.string() + "{rank}" +
          " >" + (d / "mpi.log").string() + " 2>&1";
      const int code = std::system(cmd.c_str());
      INFO(args << " on " << n << " ranks: " << slurp(d / "mpi.log"));
      REQUIRE(code == 0);
      CHECK(cache_files(out) == ref);
      CHECK(verify_ok(out));
      // Every rank wrote its fragment; the last rank's stats show its shard and the spilling.
      for (int i = 0; i < n; ++i)
        CHECK(fs::exists(out / "shards" /
                         ("000000." + std::to_string(i) + "-of-" + std::to_string(n) + ".json")));
      // Every rank's stats: its shard, the spilling, and the exchange (the scenes have no
      // byte ranges: rank 0 reads and scatters, in several rounds under 64M).
      uint64_t read = 0, held = 0, sent = 0, received = 0;
      for (int i = 0; i < n; ++i) {
        const auto s = nlohmann::json::parse(slurp(st.string() + std::to_string(i)));
        const auto& f = s["frames"][0];
        CHECK(f["shard"]["count"].get<int>() == n);
        CHECK(f["shard"]["index"].get<int>() == i);
        const auto& x = f["exchange"];
        CHECK(f["spill"]["flushes"].get<int>() + x["staging_flushes"].get<int>() > 0);
        CHECK(x["read_mode"] == "rank 0");
        CHECK(x["rounds"].get<int>() > 1);
        // anisotropic's halo is its worst-case kernel stretch (11 bricks of 16 cells here):
        // every rank holds the whole ball.
        if (args.find("anisotropic") == std::string::npos)
          CHECK(x["held_particles"].get<uint64_t>() < f["particles"].get<uint64_t>());
        read += x["read_particles"].get<uint64_t>();
        held += x["held_particles"].get<uint64_t>();
        sent += x["sent_particles"].get<uint64_t>();
        received += x["received_particles"].get<uint64_t>();
      }
      CHECK(sent == received);
      CHECK(held >= read);  // the halos hold some particles on several ranks
    }
    ++k;
  }
  fs::remove_all(d);
}

namespace {

// Big-endian scalars (BGEO).
template <class T>
void put_be(std::ofstream& f, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  std::reverse(b, b + sizeof(T));
  f.write(b, sizeof(T));
}

// A jittered ball (~n_side^3 · 4.2 particles) as raw float32 xyz, and as binary PLY, uncompressed
// BGEO and ball.bin (the input of tests/formats/real/write_real_files.py) with ids and velocities.
void write_ball_inputs(const fs::path& dir, int n_side, double spacing) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<std::array<float, 3>> p, vel;
  const double rad = n_side * spacing;
  for (int k = -n_side; k <= n_side; ++k)
    for (int j = -n_side; j <= n_side; ++j)
      for (int i = -n_side; i <= n_side; ++i) {
        const double x = i * spacing, y = j * spacing, z = k * spacing;
        if (x * x + y * y + z * z > rad * rad) continue;
        p.push_back({float(x + 0.3 * spacing * u(rng)), float(y + 0.3 * spacing * u(rng)),
                     float(z + 0.3 * spacing * u(rng))});
      }
  std::ofstream xyz(dir / "ball.xyz", std::ios::binary);
  for (const auto& q : p) xyz.write(reinterpret_cast<const char*>(q.data()), 12);
  std::ofstream ply(dir / "ball.ply", std::ios::binary);
  ply << "ply\nformat binary_little_endian 1.0\nelement vertex " << p.size()
      << "\nproperty float x\nproperty float y\nproperty float z\nproperty int id\n"
         "property float vx\nproperty float vy\nproperty float vz\nend_header\n";
  for (size_t i = 0; i < p.size(); ++i) {
    const int32_t id = int32_t(i);
    const float v[3] = {p[i][1], -p[i][0], float(0.1 * u(rng))};
    ply.write(reinterpret_cast<const char*>(p[i].data()), 12);
    ply.write(reinterpret_cast<const char*>(&id), 4);
    ply.write(reinterpret_cast<const char*>(v), 12);
    vel.push_back({v[0], v[1], v[2]});
  }
  std::ofstream bgeo(dir / "ball.bgeo", std::ios::binary);
  bgeo << "BgeoV";
  put_be(bgeo, int32_t(5));
  for (int32_t c : {int32_t(p.size()), 0, 0, 0, 2, 0, 0, 0}) put_be(bgeo, c);
  auto attr = [&](const std::string& name, uint16_t comps, int32_t type) {
    put_be(bgeo, uint16_t(name.size()));
    bgeo << name;
    put_be(bgeo, comps);
    put_be(bgeo, type);
    for (uint16_t c = 0; c < comps; ++c) put_be(bgeo, int32_t(0));
  };
  attr("id", 1, 1);
  attr("velocity", 3, 5);
  for (size_t i = 0; i < p.size(); ++i) {
    for (float c : {p[i][0], p[i][1], p[i][2], 1.0f}) put_be(bgeo, c);
    put_be(bgeo, int32_t(i));
    for (float c : vel[i]) put_be(bgeo, c);
  }
  std::ofstream bin(dir / "ball.bin", std::ios::binary);
  const int64_t n = int64_t(p.size());
  bin.write(reinterpret_cast<const char*>(&n), 8);
  for (const auto& q : p) bin.write(reinterpret_cast<const char*>(q.data()), 12);
  for (int32_t i = 0; i < int32_t(n); ++i) bin.write(reinterpret_cast<const char*>(&i), 4);
  for (const auto& v : vel) bin.write(reinterpret_cast<const char*>(v.data()), 12);
  for (int64_t i = 0; i < n; ++i) {
    const float rho = 1000.0f + float(i % 13);
    bin.write(reinterpret_cast<const char*>(&rho), 4);
  }
}

// Frames 0..n-1 as dir/PREFIX<f>.ply: ball.ply (28-byte records after the header) with every
// coordinate of frame f moved by jitter(f)·u + shift(f), u uniform in [-1, 1] (seed + f).
void write_moving_frames(const fs::path& dir, const std::string& prefix, int n, uint64_t seed,
                         double (*jitter)(int), double (*shift)(int)) {
  const std::string ply = slurp(dir / "ball.ply");
  const size_t body = ply.find("end_header\n") + 11;
  for (int f = 0; f < n; ++f) {
    std::string b = ply;
    std::mt19937_64 rng(seed + uint64_t(f));
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (size_t at = body; at + 28 <= b.size(); at += 28)
      for (int c = 0; c < 3; ++c) {
        float x;
        std::memcpy(&x, &b[at + 4 * size_t(c)], 4);
        x += float(jitter(f) * u(rng) + shift(f));
        std::memcpy(&b[at + 4 * size_t(c)], &x, 4);
      }
    std::ofstream(dir / (prefix + std::to_string(f) + ".ply"), std::ios::binary) << b;
  }
}

// ball.vtp and ball.vtu written by VTK itself (appended raw data); false, with a visible
// skip, when /usr/bin/python3 has no vtk.
bool write_vtk_ball(const fs::path& dir) {
  const std::string cmd = "/usr/bin/python3 " + std::string(SURFSTREAM_SOURCE_DIR) +
                          "/tests/formats/real/write_real_files.py vtk_appended " +
                          (dir / "ball.bin").string() + " " + dir.string() + " >/dev/null 2>" +
                          (dir / "vtk.err").string();
  const int st = std::system(cmd.c_str());
  if (!WIFEXITED(st) || WEXITSTATUS(st) == 3 || WEXITSTATUS(st) == 127) {
    WARN("ctest-skip: /usr/bin/python3 lacks vtk: the VTK XML ranges are not tested ("
         << slurp(dir / "vtk.err") << ")");
    return false;
  }
  INFO(slurp(dir / "vtk.err"));
  REQUIRE(WEXITSTATUS(st) == 0);
  return true;
}

}  // namespace

TEST_CASE("mpi: ranks read disjoint ranges of xyz, binary PLY, BGEO and VTK XML, equal to one process",
          "[cli][shard][mpi]") {
  if (!have_mpirun()) return;
  const fs::path d = fresh_dir("mpi_ranges");
  write_ball_inputs(d, 22, 0.01);
  const std::string common = " -r 0.01 --quiet --brick-cells 16 --threads 1 ";
  std::vector<std::pair<std::string, int>> cases = {
      {"reconstruct " + (d / "ball.xyz").string() + common + "--method zb05 ", 3},
      {"reconstruct " + (d / "ball.ply").string() + common +
           "--method sph --attributes velocity --mesh-smoothing 2 ",
       2},
      {"reconstruct " + (d / "ball.bgeo").string() + common + "--method sph --attributes velocity ", 3}};
  if (write_vtk_ball(d)) {
    cases.push_back({"reconstruct " + (d / "ball.vtp").string() + common + "--method zb05 ", 3});
    cases.push_back({"reconstruct " + (d / "ball.vtu").string() + common +
                         "--attributes velocity,density --mesh-smoothing 2 ",
                     2});
  }
  int k = 0;
  for (const auto& [args, n] : cases) {
    const fs::path one = d / ("one" + std::to_string(k));
    REQUIRE(run_cli(args + "-o " + one.string()).code == 0);
    const auto ref = cache_files(one);
    const fs::path out = d / ("mpi" + std::to_string(k));
    const std::string st = (d / ("st" + std::to_string(k) + "_")).string();
    const std::string cmd =
        "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1 "
        "mpirun -n " + std::to_string(n) + " --oversubscribe " + SURFSTREAM_CLI_PATH + " " + args +
        "-o " + out.string() + " --memory-limit 64M --stats-json " + st + "{rank}" + " >" +
        (d / "mpi.log").string() + " 2>&1";
    const int code = std::system(cmd.c_str());
    INFO(args << " on " << n << " ranks: " << slurp(d / "mpi.log"));
    REQUIRE(code == 0);
    CHECK(cache_files(out) == ref);
    CHECK(verify_ok(out));
    uint64_t read = 0, total = 0;
    for (int i = 0; i < n; ++i) {
      const auto s = nlohmann::json::parse(slurp(st + std::to_string(i)));
      const auto& x = s["frames"][0]["exchange"];
      CHECK(x["read_mode"] == "ranges");
      total = s["frames"][0]["particles"].get<uint64_t>();
      const uint64_t r = x["read_particles"].get<uint64_t>();
      CHECK(r <= total / n + 1);  // each rank read its own range only
      read += r;
      CHECK(x["sent_bytes"].get<uint64_t>() > 0);
    }
    CHECK(read == total);
    ++k;
  }
  fs::remove_all(d);
}

TEST_CASE("mpi: a sequence frame one rank cannot read is skipped by every rank, as one process",
          "[cli][shard][mpi]") {
  if (!have_mpirun()) return;
  const fs::path d = fresh_dir("mpi_skip");
  write_ball_inputs(d, 10, 0.01);
  const std::string ply = slurp(d / "ball.ply");
  for (int f : {1, 3, 5}) std::ofstream(d / ("f_" + std::to_string(f) + ".ply"), std::ios::binary) << ply;
  // Frame 2: a NaN in the last particle, in rank 1's byte range only (rank 0's half is clean).
  std::string nan = ply;
  const float bad = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&nan[nan.size() - 28], &bad, 4);
  std::ofstream(d / "f_2.ply", std::ios::binary) << nan;
  // Frame 4: ASCII PLY (rank 0 reads it all, rank 1 nothing) with garbage half-way.
  {
    std::ofstream a(d / "f_4.ply");
    a << "ply\nformat ascii 1.0\nelement vertex 100\nproperty float x\nproperty float y\n"
         "property float z\nend_header\n";
    for (int i = 0; i < 50; ++i) a << 0.01 * i << " 0 0\n";
    a << "not a number\n";
  }
  const std::string args = "reconstruct " + (d / "f_{}.ply").string() +
                           " --frames 1:5 -r 0.01 --brick-cells 16 --threads 1 --method sph ";
  const RunResult one = run_cli(args + "--quiet -o " + (d / "one").string());
  REQUIRE(one.code == 0);
  const auto ref = cache_files(d / "one");
  REQUIRE(ChunkCacheReader(d / "one").manifest().frames.size() == 3);
  const std::string cmd =
      "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1 "
      "mpirun -n 2 --oversubscribe " + std::string(SURFSTREAM_CLI_PATH) + " " + args + "-o " +
      (d / "mpi").string() + " --stats-json " + (d / "st").string() + "{rank} >" +
      (d / "mpi.log").string() + " 2>&1";
  const int code = std::system(cmd.c_str());
  const std::string log = slurp(d / "mpi.log");
  INFO(log);
  REQUIRE(code == 0);
  CHECK(cache_files(d / "mpi") == ref);
  CHECK(verify_ok(d / "mpi"));
  CHECK(log.find("skipping frame 2") != std::string::npos);
  CHECK(log.find("skipping frame 4") != std::string::npos);
  for (int i = 0; i < 2; ++i) {
    const auto s = nlohmann::json::parse(slurp((d / "st").string() + std::to_string(i)));
    REQUIRE(s["frames"].size() == 3);
    CHECK(s["frames"][0]["exchange"]["read_mode"] == "ranges");
  }
  fs::remove_all(d);
}

TEST_CASE("mpi: apkg07's carry travels by id between frames, with --resume, as one process",
          "[cli][shard][mpi]") {
  if (!have_mpirun()) return;
  const fs::path d = fresh_dir("mpi_carry");
  write_ball_inputs(d, 8, 0.02);  // r = 0.01: spacing 2r
  // Frames 0..2: the ball, frames 1 and 2 jittered (so the carried d_i change their meshes).
  write_moving_frames(
      d, "f_", 3, 11, [](int f) { return f > 0 ? 0.12 * 0.02 : 0.0; },
      [](int f) { return f > 0 ? 0.05 * 0.02 : 0.0; });
  const std::string args = "reconstruct " + (d / "f_{}.ply").string() +
                           " -r 0.01 --method apkg07 --quiet --brick-cells 16 --threads 1 ";
  auto mpi = [&](const std::string& extra, const fs::path& out) {
    const std::string cmd =
        "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1 "
        "SURFSTREAM_EXCHANGE_ROUND_BYTES=4096 mpirun -n 2 --oversubscribe " +
        std::string(SURFSTREAM_CLI_PATH) + " " + args + extra + " -o " + out.string() +
        " --stats-json " + (d / "st").string() + "{rank} >" + (d / "mpi.log").string() + " 2>&1";
    const int code = std::system(cmd.c_str());
    INFO(slurp(d / "mpi.log"));
    REQUIRE(code == 0);
  };
  REQUIRE(run_cli(args + "--frames 0:2 -o " + (d / "one").string()).code == 0);
  mpi("--frames 0:2", d / "mpi");
  CHECK(cache_files(d / "mpi") == cache_files(d / "one"));
  CHECK(verify_ok(d / "mpi"));
  uint64_t carried = 0;
  for (int i = 0; i < 2; ++i) {
    const auto s = nlohmann::json::parse(slurp((d / "st").string() + std::to_string(i)));
    REQUIRE(s["frames"].size() == 3);
    CHECK(s["frames"][0]["apkg07_carry"] == "on: first frame");
    CHECK(s["frames"][2]["apkg07_carry"] == "on");
    CHECK(s["frames"][2]["exchange"]["read_mode"] == "ranges");
    carried += s["frames"][2]["exchange"]["carry_bytes"].get<uint64_t>();
  }
  CHECK(carried > 0);
  // Frames 0-1, then 0-2 resumed: frame 2 starts without a carry in both.
  REQUIRE(run_cli(args + "--frames 0:1 -o " + (d / "oner").string()).code == 0);
  REQUIRE(run_cli(args + "--frames 0:2 --resume -o " + (d / "oner").string()).code == 0);
  mpi("--frames 0:1", d / "mpir");
  mpi("--frames 0:2 --resume", d / "mpir");
  CHECK(cache_files(d / "mpir") == cache_files(d / "oner"));
  CHECK(cache_files(d / "mpir") != cache_files(d / "one"));  // frame 2 had no carry
  CHECK(verify_ok(d / "mpir"));
  fs::remove_all(d);
}

TEST_CASE("mpi: --temporal neighbours (whole frames) and exchanged --spray hysteresis, as one process",
          "[cli][shard][mpi]") {
  if (!have_mpirun()) return;
  const fs::path d = fresh_dir("mpi_temporal");
  auto mpi = [&](const std::string& args) {
    const std::string cmd =
        "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1 "
        "mpirun -n 2 --oversubscribe " + std::string(SURFSTREAM_CLI_PATH) + " " + args + " >" +
        (d / "mpi.log").string() + " 2>&1";
    const int code = std::system(cmd.c_str());
    INFO(args << ": " << slurp(d / "mpi.log"));
    REQUIRE(code == 0);
  };
  // The state files too: rank 0 writes the ones one process writes.
  const auto with_state = cache_with_state;
  // --temporal over 3 jittered frames of a ball with ids; and frames 0-1, then 0-2 resumed
  // (the state of frame 1 comes from OUTDIR/state): all equal to one process over 0-2.
  write_ball_inputs(d, 8, 0.02);
  write_moving_frames(d, "f_", 3, 5, [](int) { return 0.2 * 0.02; }, [](int f) { return 0.01 * f; });
  const std::string t = "reconstruct " + (d / "f_{}.ply").string() +
                        " -r 0.01 --temporal --quiet --brick-cells 16 --threads 1 ";
  REQUIRE(run_cli(t + "--frames 0:2 -o " + (d / "one").string()).code == 0);
  const auto ref = with_state(d / "one");
  mpi(t + "--frames 0:2 -o " + (d / "mpi").string());
  CHECK(with_state(d / "mpi") == ref);
  CHECK(verify_ok(d / "mpi"));
  mpi(t + "--frames 0:1 -o " + (d / "mpir").string());
  mpi(t + "--frames 0:2 --resume -o " + (d / "mpir").string());
  CHECK(with_state(d / "mpir") == ref);
  // --spray with hysteresis (K = 2) on test_cli_spray's slab and 6 particles that switch.
  write_spray_slab(d, "s_");
  const std::string sp = "reconstruct " + (d / "s_{}.ply").string() +
                         " --frames 0:5 -r 0.01 --quiet --spray --brick-cells 8 --threads 1 ";
  REQUIRE(run_cli(sp + "-o " + (d / "sone").string()).code == 0);
  mpi(sp + "-o " + (d / "smpi").string());
  CHECK(with_state(d / "smpi") == with_state(d / "sone"));
  CHECK(verify_ok(d / "smpi"));
  fs::remove_all(d);
}

TEST_CASE("mpi: --temporal by id travels with the exchange, spilling, with --resume",
          "[cli][shard][mpi]") {
  if (!have_mpirun()) return;
  const fs::path d = fresh_dir("mpi_temporal_id");
  auto mpi = [&](int n, const std::string& args, const fs::path& st) {
    const int code = run_mpirun(n, "SURFSTREAM_EXCHANGE_ROUND_BYTES=8192",
                                args + " --stats-json " + st.string() + "{rank}", d / "mpi.log");
    INFO(args << ": " << slurp(d / "mpi.log"));
    REQUIRE(code == 0);
  };
  const auto with_state = cache_with_state;
  // A jittered, drifting ball (~33k particles with ids and velocities), 3 frames; the last
  // 40 records of each file repeat ids of the first 40 (duplicates across the ranks' ranges:
  // the first in input order wins, as in one process).
  write_ball_inputs(d, 20, 0.02);
  write_moving_frames(d, "f_", 3, 5, [](int) { return 0.2 * 0.02; }, [](int f) { return 0.01 * f; });
  for (int f = 0; f < 3; ++f) {
    const fs::path p = d / ("f_" + std::to_string(f) + ".ply");
    std::string b = slurp(p);
    const size_t body = b.find("end_header\n") + 11, n = (b.size() - body) / 28;
    for (size_t i = 0; i < 40; ++i) {
      const int32_t id = int32_t(i);
      std::memcpy(&b[body + 28 * (n - 1 - i) + 12], &id, 4);
    }
    std::ofstream(p, std::ios::binary) << b;
  }
  const std::string base = "reconstruct " + (d / "f_{}.ply").string() +
                           " -r 0.01 --quiet --brick-cells 16 --threads 1 --memory-limit 49M ";
  const std::vector<std::pair<std::string, std::vector<int>>> cases = {
      {"--temporal --temporal-predict particle --temporal-gamma 0.02 ", {2, 3}},
      {"--temporal --fps 24 ", {2}}};  // auto: the input velocities, by id alone
  int k = 0;
  for (const auto& [opt, ranks] : cases) {
    const fs::path one = d / ("one" + std::to_string(k));
    REQUIRE(run_cli(base + opt + "--frames 0:2 -o " + one.string()).code == 0);
    const auto ref = with_state(one);
    for (int n : ranks) {
      const fs::path out = d / ("mpi" + std::to_string(k) + "_" + std::to_string(n));
      const fs::path st = d / ("st" + std::to_string(k) + "_" + std::to_string(n));
      mpi(n, base + opt + "--frames 0:2 -o " + out.string(), st);
      CHECK(with_state(out) == ref);
      CHECK(verify_ok(out));
      uint64_t state_bytes = 0, read = 0, dups = 0;
      bool spilled = false;
      for (int i = 0; i < n; ++i) {
        const auto s = nlohmann::json::parse(slurp(st.string() + std::to_string(i)));
        REQUIRE(s["frames"].size() == 3);
        const auto& f = s["frames"][2];
        CHECK(f["exchange"]["read_mode"] == "ranges");
        CHECK(f["exchange"]["held_particles"].get<uint64_t>() < f["particles"].get<uint64_t>());
        spilled = spilled || f["spill"]["flushes"].get<int>() +
                                     f["exchange"]["staging_flushes"].get<int>() > 0;
        state_bytes += f["exchange"]["state_bytes"].get<uint64_t>();
        read += f["exchange"]["read_particles"].get<uint64_t>();
        dups += f["temporal"]["duplicate_ids"].get<uint64_t>();
        CHECK(f["temporal"]["state"] == "carried");
      }
      CHECK(spilled);
      CHECK(state_bytes > 0);
      CHECK(dups == 40);
      CHECK(read == nlohmann::json::parse(slurp(st.string() + "0"))["frames"][2]["particles"]);
    }
    ++k;
  }
  // Frames 0-1, then 0-2 resumed on 2 ranks: frame 2 starts from OUTDIR/state (each rank keeps
  // the ids it owns): the cache and the state equal one process over 0-2.
  const std::string opt = cases[0].first;
  mpi(2, base + opt + "--frames 0:1 -o " + (d / "mpir").string(), d / "str");
  mpi(2, base + opt + "--frames 0:2 --resume -o " + (d / "mpir").string(), d / "str");
  CHECK(with_state(d / "mpir") == with_state(d / "one0"));
  const auto s = nlohmann::json::parse(slurp((d / "str").string() + "1"));
  CHECK(s["frames"][0]["temporal"]["state"] == "loaded");
  fs::remove_all(d);
}

TEST_CASE("shard: --temporal and --spray hysteresis over frames: in turn, at once, resumed",
          "[cli][shard]") {
  // Every shard reads the whole frame, so it filters and classifies it as one process does
  // and carries the same per-id state; each writes the same OUTDIR/state files.
  const fs::path d = fresh_dir("shard_state");
  write_ball_inputs(d, 8, 0.02);
  write_moving_frames(d, "f_", 3, 5, [](int) { return 0.2 * 0.02; }, [](int f) { return 0.01 * f; });
  write_spray_slab(d, "s_");
  const std::vector<std::string> cases = {
      "reconstruct " + (d / "f_{}.ply").string() +
          " --frames 0:2 -r 0.01 --temporal --quiet --brick-cells 16 --threads 1 ",
      "reconstruct " + (d / "s_{}.ply").string() +
          " --frames 0:5 -r 0.01 --quiet --spray --brick-cells 8 --threads 1 "};
  int k = 0;
  for (const std::string& args : cases) {
    const std::string tag = std::to_string(k++);
    REQUIRE(run_cli(args + "-o " + (d / ("one" + tag)).string()).code == 0);
    const auto ref = cache_with_state(d / ("one" + tag));
    const fs::path seq = d / ("seq" + tag), par = d / ("par" + tag), kill = d / ("kill" + tag);
    for (int i = 0; i < 3; ++i) {
      const RunResult r = run_cli(args + "-o " + seq.string() + " --shard " + std::to_string(i) + "/3");
      INFO(r.err);
      REQUIRE(r.code == 0);
    }
    CHECK(cache_with_state(seq) == ref);
    CHECK(verify_ok(seq));
    std::vector<std::string> together;
    for (int i = 0; i < 3; ++i)
      together.push_back(args + "-o " + par.string() + " --shard " + std::to_string(i) + "/3");
    for (int code : run_together(together)) CHECK(code == 0);
    CHECK(cache_with_state(par) == ref);
    // Shard 1 killed right after writing frame 1's state (before its fragment); the others
    // finish; shard 1 resumed alone loads frame 0's state and completes frames 1 and later.
    CHECK(run_cli_env("SURFSTREAM_CRASH_AFTER=state:2",
                      args + "-o " + kill.string() + " --shard 1/3").code == 128 + 9);
    for (int i : {0, 2})
      CHECK(run_cli(args + "-o " + kill.string() + " --shard " + std::to_string(i) + "/3").code ==
            0);
    const RunResult res = run_cli(args + "-o " + kill.string() + " --shard 1/3 --resume");
    INFO(res.err);
    CHECK(res.code == 0);
    CHECK(cache_with_state(kill) == ref);
    CHECK(verify_ok(kill));
  }
  fs::remove_all(d);
}

TEST_CASE("mpi: --spray hysteresis travels by id with the exchange, as one process",
          "[cli][shard][mpi]") {
  if (!have_mpirun()) return;
  const fs::path d = fresh_dir("mpi_spray_id");
  // The drifting ball (~33k particles) plus 400 droplets with ids 10^6 + i scattered anew
  // every frame around it (3 frames): isolated ones are spray, those near the surface attach, and the
  // hysteresis holds the switching ones (binary PLY: the ranks read byte ranges).
  write_ball_inputs(d, 20, 0.02);
  write_moving_frames(d, "f_", 3, 5, [](int) { return 0.2 * 0.02; }, [](int f) { return 0.01 * f; });
  for (int f = 0; f < 3; ++f) {
    const fs::path p = d / ("f_" + std::to_string(f) + ".ply");
    std::string b = slurp(p);
    const size_t head = b.find("end_header\n") + 11, n = (b.size() - head) / 28;
    const std::string count = "element vertex " + std::to_string(n);
    b.replace(b.find(count), count.size(), "element vertex " + std::to_string(n + 400));
    std::mt19937_64 rng(100 + uint64_t(f));
    std::uniform_real_distribution<float> u(-0.55f, 0.55f);
    for (int i = 0; i < 400; ++i) {
      float rec[7] = {u(rng), u(rng), u(rng), 0, 0.1f, 0.f, 0.f};
      const int32_t id = 1000000 + i;
      std::memcpy(&rec[3], &id, 4);
      b.append(reinterpret_cast<const char*>(rec), 28);
    }
    std::ofstream(p, std::ios::binary) << b;
  }
  const std::string args = "reconstruct " + (d / "f_{}.ply").string() +
                           " --frames 0:2 -r 0.01 --quiet --brick-cells 16 --threads 1 "
                           "--memory-limit 49M --spray-min-cluster 4 --spray remove ";
  REQUIRE(run_cli(args + "-o " + (d / "one").string()).code == 0);
  const auto ref = cache_with_state(d / "one");
  for (int n : {2, 3}) {
    const fs::path out = d / ("mpi" + std::to_string(n)), st = d / ("st" + std::to_string(n));
    const int code = run_mpirun(n, "SURFSTREAM_EXCHANGE_ROUND_BYTES=8192",
                                args + "-o " + out.string() + " --stats-json " + st.string() + "{rank}",
                                d / "mpi.log");
    INFO(n << " ranks: " << slurp(d / "mpi.log"));
    REQUIRE(code == 0);
    CHECK(cache_with_state(out) == ref);
    CHECK(verify_ok(out));
    uint64_t state_bytes = 0, switching = 0;
    for (int i = 0; i < n; ++i) {
      const auto s = nlohmann::json::parse(slurp(st.string() + std::to_string(i)));
      const auto& f = s["frames"][2];
      CHECK(f["exchange"]["read_mode"] == "ranges");
      CHECK(f["exchange"]["held_particles"].get<uint64_t>() < f["particles"].get<uint64_t>());
      state_bytes += f["exchange"]["state_bytes"].get<uint64_t>();
      const auto& h = f["spray"]["hysteresis"];
      switching += h["held_fluid"].get<uint64_t>() + h["held_spray"].get<uint64_t>();
    }
    CHECK(state_bytes > 0);
    CHECK(switching > 0);
  }
  const auto one = nlohmann::json::parse(slurp(d / "one" / "manifest.json"));
  CHECK(one["frames"][2]["points"].size() > 1);  // several bricks hold spray
  fs::remove_all(d);
}
