// test_real_writers.cpp — particle files written at test time by the real libraries (VTK 9's XML
// writers in every data mode and compressor, vtkXMLPUnstructuredGridWriter's .pvtu, a ParaView-style
// .pvd, NumPy's save/savez/savez_compressed) through Debian's /usr/bin/python3
// (tests/formats/real/write_real_files.py). Every file must deliver the binary-PLY reader's
// particles bit for bit (ascii too: the values are on a 1/256 grid), a subset is reconstructed to
// the PLY input's mesh through the CLI, and truncated/corrupted copies only ever throw one-line
// surfstream::Errors. A missing Python package skips the case visibly (ctest SKIP).
#include <cstdlib>
#include <sstream>

#include "io/input.h"
#include "tests/cli/cli_helpers.h"
#include "tests/formats/readers2_fixtures.h"

using namespace readers2;

namespace {

// The ball of test_vdb_points.cpp, with attributes that differ per particle.
const Ref& particles() {
  static const Ref r = [] {
    Ref r = ball_on_256_grid();
    for (size_t i = 0; i < r.size(); ++i) {
      r.vx[i] = float(i) * 0.25f;
      r.vy[i] = -float(i % 7);
      r.vz[i] = 1.0f / float(i + 1);
      r.density[i] = 1000.0f + float(i % 13);
      r.id[i] = int32_t(3 * i + 1);
    }
    return r;
  }();
  return r;
}

std::string raw_input(const Ref& r) {
  std::string s;
  auto put = [&](const void* p, size_t n) { s.append(static_cast<const char*>(p), n); };
  const int64_t n = int64_t(r.size());
  put(&n, 8);
  for (size_t i = 0; i < r.size(); ++i) { put(&r.x[i], 4); put(&r.y[i], 4); put(&r.z[i], 4); }
  put(r.id.data(), 4 * r.size());
  for (size_t i = 0; i < r.size(); ++i) { put(&r.vx[i], 4); put(&r.vy[i], 4); put(&r.vz[i], 4); }
  put(r.density.data(), 4 * r.size());
  return s;
}

struct Written {
  bool skipped = false;
  std::vector<std::string> files;
};

// Runs the generator for `group` into dir; skipped when its Python package is missing (exit 3).
Written write_group(const TempDir& dir, const std::string& group) {
  write_file(dir.file("in.bin"), raw_input(particles()));
  const std::string list = dir.file(group + ".list");
  const char* py = std::getenv("SURFSTREAM_TEST_PYTHON");  // default: Debian's, with python3-vtk9 & co
  const std::string cmd = std::string(py && *py ? py : "/usr/bin/python3") + " " + std::string(SURFSTREAM_SOURCE_DIR) +
                          "/tests/formats/real/write_real_files.py " + group + " " + dir.file("in.bin") + " " +
                          dir.path.string() + " >" + list + " 2>" + dir.file(group + ".err");
  int st = std::system(cmd.c_str());
  Written w;
  if (!WIFEXITED(st) || WEXITSTATUS(st) == 3 || WEXITSTATUS(st) == 127) {
    WARN("ctest-skip: the Python interpreter lacks the package for '" << group << "' ("
                                                                 << read_file(dir.file(group + ".err")) << ")");
    w.skipped = true;
    return w;
  }
  INFO(read_file(dir.file(group + ".err")));
  REQUIRE(WEXITSTATUS(st) == 0);
  std::istringstream in(read_file(list));
  for (std::string line; std::getline(in, line);)
    if (!line.empty()) w.files.push_back(line);
  REQUIRE(!w.files.empty());
  return w;
}

// The binary-PLY reader's particles (float32 positions and attributes).
const ParticleBlock& baseline() {
  static const ParticleBlock b = [] {
    TempDir d;
    write_file(d.file("base.ply"), ply_binary_le(particles()));
    auto rd = open_particle_file(d.file("base.ply"));
    return read_all(*rd, 4096);
  }();
  return b;
}

void check_same(const ParticleBlock& a, const ParticleBlock& b, bool attrs) {
  REQUIRE(a.size() == b.size());
  CHECK(a.x == b.x);
  CHECK(a.y == b.y);
  CHECK(a.z == b.z);
  if (!attrs) return;
  CHECK(a.id == b.id);
  CHECK(a.vx == b.vx);
  CHECK(a.vy == b.vy);
  CHECK(a.vz == b.vz);
  CHECK(a.density == b.density);
}

std::string mesh_of(const TempDir& dir, const std::string& input, const std::string& tag,
                    const std::string& extra = "") {
  const std::string ply = dir.file(tag + "_mesh.ply");
  auto res = surfstream::testing::run_cli("reconstruct " + input + " -o " + dir.file(tag + "_out") +
                                          " -r 0.03125 --quiet --brick-cells 16 --merged " + ply + extra);
  INFO(input << ": " << res.err);
  REQUIRE(res.code == 0);
  return read_file(ply);
}

// Truncations and byte corruptions of `path`: each read either throws a one-line surfstream::Error
// naming the file or delivers exactly the baseline (a cut that only removed trailing XML).
void check_damaged(const TempDir& dir, const std::string& path, bool attrs, const std::string& h5_path = "") {
  const std::string data = read_file(path);
  const std::string ext = path.substr(path.rfind('.'));
  const std::string bad = dir.file("damaged" + ext);
  std::vector<std::string> variants;
  for (size_t cut : {size_t(0), size_t(1), size_t(7), data.size() / 5, data.size() / 2, data.size() * 4 / 5,
                     data.size() - 20, data.size() - 1})
    if (cut < data.size()) variants.push_back(data.substr(0, cut));
  uint64_t s = 99;
  for (int k = 0; k < 24; ++k) {
    std::string v = data;
    for (int j = 0; j < 4; ++j) {
      s = s * 6364136223846793005ull + 1442695040888963407ull;
      v[size_t(s >> 33) % v.size()] = char(s >> 17);
    }
    variants.push_back(v);
  }
  int errors = 0;
  for (size_t i = 0; i < variants.size(); ++i) {
    write_file(bad, variants[i]);
    INFO(path << " variant " << i);
    try {
      auto rd = open_particle_file(bad, "", {"", h5_path});
      ParticleBlock b = read_all(*rd, 1000);
      if (i < 8) check_same(b, baseline(), attrs);  // a truncation that still reads must be whole
    } catch (const surfstream::Error& e) {
      ++errors;
      const std::string msg = e.what();
      CHECK(msg.find('\n') == std::string::npos);
      CHECK(msg.find(bad) != std::string::npos);
    }
  }
  CHECK(errors > 0);
}

// Reconstructs frames 1 and 2 of the sequence `input`: both merged meshes must be `ref`, frame 0
// is not made. Returns the manifest's text.
std::string sequence_1_2(const TempDir& dir, const std::string& input, const std::string& tag, const std::string& ref) {
  auto res = surfstream::testing::run_cli("reconstruct " + input + " -o " + dir.file(tag + "_out") +
                                          " -r 0.03125 --quiet --brick-cells 16 --frames 1:2 --merged " +
                                          dir.file(tag + "_{}.ply"));
  INFO(res.err);
  REQUIRE(res.code == 0);
  CHECK(read_file(dir.file(tag + "_1.ply")) == ref);
  CHECK(read_file(dir.file(tag + "_2.ply")) == ref);
  CHECK_FALSE(fs::exists(dir.file(tag + "_0.ply")));
  return read_file(dir.file(tag + "_out/manifest.json"));
}

// The CLI on a damaged copy (`data` cut to `keep` bytes, or with byte `flip` inverted): exit 1, one
// line "surfstream: input: ...", and no frame marked complete.
void cli_rejects(const TempDir& dir, const std::string& path, size_t keep, size_t flip, const std::string& extra = "") {
  std::string data = read_file(path);
  if (keep < data.size()) data.resize(keep);
  if (flip < data.size()) data[flip] = char(~data[flip]);
  const std::string ext = path.substr(path.rfind('.'));
  static int n = 0;
  const std::string bad = dir.file("cli_bad" + std::to_string(n) + ext), out = dir.file("cli_bad_out" + std::to_string(n++));
  write_file(bad, data);
  auto res = surfstream::testing::run_cli("reconstruct " + bad + " -o " + out + " -r 0.03125 --quiet" + extra);
  INFO(path << " keep " << keep << " flip " << flip << ": " << res.err);
  CHECK(res.code == 1);
  CHECK(surfstream::testing::count_lines(res.err) == 1);
  CHECK(res.err.rfind("surfstream: input: " + bad, 0) == 0);
  const std::string manifest = read_file(out + "/manifest.json");
  CHECK(manifest.find("\"complete\": true") == std::string::npos);
}

}  // namespace

TEST_CASE("VTK-written .vtp/.vtu/.pvtu/.pvd files give the PLY input's particles and mesh", "[realwriters][vtk]") {
  TempDir dir;
  const Written w = write_group(dir, "vtk");
  if (w.skipped) return;
  REQUIRE(w.files.size() >= 60);
  for (const std::string& f : w.files) {
    if (f.ends_with(".pvd")) continue;
    INFO(f);
    auto rd = open_particle_file(dir.file(f));
    CHECK(rd->info().attributes.id);
    CHECK(rd->info().attributes.velocity);
    CHECK(rd->info().attributes.density);
    CHECK(rd->info().declared_count == int64_t(particles().size()));
    check_same(read_all(*rd, 333), baseline(), true);
  }
  write_file(dir.file("base.ply"), ply_binary_le(particles()));
  const std::string ref = mesh_of(dir, dir.file("base.ply"), "ply");
  REQUIRE(ref.size() > 10000);
  for (const char* f : {"default.vtp", "default.vtu", "vtu_ascii_none_h32.vtu", "vtp_binary_lz4_h64.vtp",
                        "vtu_appended_raw_lzma_h32.vtu", "par.pvtu"}) {
    INFO(f);
    CHECK(mesh_of(dir, dir.file(f), f) == ref);
  }
  // The .pvd is a sequence of 3 frames with the DataSets' timesteps in the manifest.
  const std::string manifest = sequence_1_2(dir, dir.file("series.pvd"), "pvd", ref);
  CHECK(manifest.find("\"time\": 0.5") != std::string::npos);
  CHECK(manifest.find("\"time\": 1.0") != std::string::npos);
  CHECK(manifest.find("series_2.vtu") != std::string::npos);

  // A .pvtu whose piece is missing, a .pvtu or .pvd cut short: one line, exit 1, nothing complete.
  fs::create_directories(dir.path / "two");
  for (const char* f : {"par.pvtu", "par_0.vtu", "par_2.vtu"}) fs::copy_file(dir.file(f), dir.path / "two" / f);
  {
    auto res = surfstream::testing::run_cli("reconstruct " + (dir.path / "two/par.pvtu").string() + " -o " +
                                            dir.file("two_out") + " -r 0.03125 --quiet");
    INFO(res.err);
    CHECK(res.code == 1);
    CHECK(surfstream::testing::count_lines(res.err) == 1);
    CHECK(res.err.find("par_1.vtu does not exist") != std::string::npos);
    CHECK(read_file(dir.file("two_out/manifest.json")).find("\"complete\": true") == std::string::npos);
  }
  cli_rejects(dir, dir.file("par.pvtu"), fs::file_size(dir.file("par.pvtu")) / 2, SIZE_MAX);
  cli_rejects(dir, dir.file("series.pvd"), fs::file_size(dir.file("series.pvd")) - 30, SIZE_MAX);
  const std::string lz4 = dir.file("vtp_appended_raw_lz4_h32.vtp");
  cli_rejects(dir, lz4, fs::file_size(lz4) / 2, SIZE_MAX);
  cli_rejects(dir, dir.file("vtu_binary_zlib_h64.vtu"), SIZE_MAX, fs::file_size(dir.file("vtu_binary_zlib_h64.vtu")) / 2);
  for (const char* f : {"default.vtp", "vtu_binary_zlib_h64.vtu", "vtp_appended_raw_lz4_h32.vtp",
                        "vtu_appended_b64_lzma_h64.vtu", "vtu_ascii_none_h32.vtu"})
    check_damaged(dir, dir.file(f), true);
}

TEST_CASE("NumPy-written .npy/.npz files give the PLY input's particles and mesh", "[realwriters][numpy]") {
  TempDir dir;
  const Written w = write_group(dir, "numpy");
  if (w.skipped) return;
  for (const std::string& f : w.files) {
    INFO(f);
    if (f == "keyed.npz") {
      CHECK_THROWS_WITH(open_particle_file(dir.file(f)), Catch::Contains("--npz-key"));
      auto rd = open_particle_file(dir.file(f), "", {"b"});
      check_same(read_all(*rd, 500), baseline(), false);
      continue;
    }
    auto rd = open_particle_file(dir.file(f));
    const bool attrs = f == "stored.npz" || f == "deflated.npz";
    CHECK(rd->info().attributes.id == attrs);
    CHECK(rd->info().declared_count == int64_t(particles().size()));
    check_same(read_all(*rd, 500), baseline(), attrs);
  }
  write_file(dir.file("base.ply"), ply_binary_le(particles()));
  const std::string ref = mesh_of(dir, dir.file("base.ply"), "ply");
  for (const char* f : {"pos_bef8_F.npy", "deflated.npz"}) {
    INFO(f);
    CHECK(mesh_of(dir, dir.file(f), f) == ref);
  }
  CHECK(mesh_of(dir, dir.file("keyed.npz"), "keyed", " --npz-key b") == ref);
  {  // the array read is part of the cache's parameters: a resume reading another is refused
    auto res = surfstream::testing::run_cli("reconstruct " + dir.file("keyed.npz") + " -o " +
                                            dir.file("keyed_out") +
                                            " -r 0.03125 --quiet --brick-cells 16 --npz-key a --resume");
    INFO(res.err);
    CHECK(res.code == 1);
    CHECK(res.err.find("surfstream: resume: ") == 0);
  }
  cli_rejects(dir, dir.file("pos_bef8_F.npy"), fs::file_size(dir.file("pos_bef8_F.npy")) - 8, SIZE_MAX);
  cli_rejects(dir, dir.file("deflated.npz"), fs::file_size(dir.file("deflated.npz")) - 30, SIZE_MAX);
  for (const char* f : {"pos_lef4_C.npy", "pos_bef8_F.npy", "stored.npz", "deflated.npz"})
    check_damaged(dir, dir.file(f), std::string(f).ends_with(".npz"));
}

TEST_CASE("h5py-written H5Part and HDF5 files give the PLY input's particles and mesh", "[realwriters][hdf5]") {
  TempDir dir;
  const Written w = write_group(dir, "h5py");
  if (w.skipped) return;
  const std::string h5part = dir.file("sim.h5part"), plain = dir.file("plain.h5");
  for (const char* step : {"::Step#0", "::Step#2"}) {
    auto rd = open_particle_file(h5part + step);
    CHECK(rd->info().attributes.id);
    CHECK(rd->info().attributes.velocity);
    CHECK(rd->info().attributes.density);
    check_same(read_all(*rd, 300), baseline(), true);
  }
  CHECK_THROWS_WITH(open_particle_file(h5part), Catch::Contains("3 Step#N groups"));
  for (const char* obj : {"positions", "particles/pos64"}) {
    INFO(obj);
    auto rd = open_particle_file(plain, "", {"", obj});
    check_same(read_all(*rd, 300), baseline(), false);
  }
  CHECK_THROWS_WITH(open_particle_file(plain, "", {"", "nothing"}), Catch::Contains("no object 'nothing'"));
  write_file(dir.file("base.ply"), ply_binary_le(particles()));
  const std::string ref = mesh_of(dir, dir.file("base.ply"), "ply");
  CHECK(mesh_of(dir, plain, "plain", " --h5-path particles/pos64") == ref);
  // All steps as a sequence; --frames picks steps by N.
  const std::string manifest = sequence_1_2(dir, h5part, "h5", ref);
  CHECK(manifest.find("sim.h5part::Step#2") != std::string::npos);
  CHECK(manifest.find("\"time\": 1.0") != std::string::npos);  // Step#2's TimeValue
  cli_rejects(dir, plain, fs::file_size(plain) / 2, SIZE_MAX, " --h5-path positions");
  check_damaged(dir, plain, false, "particles/pos64");
  check_damaged(dir, h5part, true, "Step#1");
}

TEST_CASE("VTK XML: child elements inside a DataArray are skipped wherever they are", "[realwriters][vtkxml]") {
  TempDir dir;
  auto file = [&](const std::string& points) {
    return std::string("<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"0.1\">\n<PolyData>\n"
                       "<Piece NumberOfPoints=\"2\">\n<Points>\n<DataArray type=\"Float32\" "
                       "NumberOfComponents=\"3\" format=\"ascii\">") +
           points + "</DataArray>\n</Points>\n</Piece>\n</PolyData>\n</VTKFile>\n";
  };
  const std::string key = "<InformationKey name=\"L2_NORM_RANGE\" location=\"vtkDataArray\" length=\"2\">"
                          "<Value index=\"0\">7 8 9</Value><Value index=\"1\">1</Value></InformationKey>";
  for (const std::string& body : {"\n 1 2 3 4 5 6\n" + key + "\n", key + "\n1 2 3 4 5 6", "<InformationKey name=\"A\"/>" +
                                      std::string(" 1 2 3 4 5 6 ") + key + "<InformationKey name=\"B\" />"}) {
    INFO(body);
    write_file(dir.file("k.vtp"), file(body));
    auto rd = open_particle_file(dir.file("k.vtp"));
    ParticleBlock b = read_all(*rd, 10);
    REQUIRE(b.size() == 2);
    CHECK(b.x == std::vector<double>{1, 4});
    CHECK(b.z == std::vector<double>{3, 6});
  }
  write_file(dir.file("split.vtp"), file("1 2 3 " + key + " 4 5 6"));
  CHECK_THROWS_WITH(open_particle_file(dir.file("split.vtp")), Catch::Contains("has data in two places"));
}
