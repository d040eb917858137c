// verify_cache on a real CLI-written cache: a clean cache passes with seams checked, and each
// kind of damage (flipped byte, truncation, missing chunk, orphan, wrong count, a seam vertex
// moved by one quantization step with hashes fixed up, malformed manifest) is reported.
#include <catch2/catch.hpp>

#include <xxhash.h>

#include <chrono>
#include <cstring>
#include <cstdio>
#include <set>

#include "formats/draco_chunk.h"
#include "io/chunk_cache.h"
#include "io/manifest.h"
#include "io/verify.h"
#include "tests/cli/cli_helpers.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

std::string dump(const VerifyReport& r) {
  std::string s = "frames " + std::to_string(r.frames) + " chunks " + std::to_string(r.chunks) +
                  " seams " + std::to_string(r.seams_checked) + " shared " +
                  std::to_string(r.shared_vertices) + "\n";
  for (const VerifyFault& f : r.faults) s += "  " + f.file + ": " + f.what + "\n";
  return s;
}

bool has_fault(const VerifyReport& r, const std::string& file, const std::string& kind) {
  for (const VerifyFault& f : r.faults)
    if (f.file == file && f.what.rfind(kind, 0) == 0) return true;
  return false;
}

std::vector<uint8_t> read_bytes(const fs::path& p) {
  std::string s = slurp(p);
  return std::vector<uint8_t>(s.begin(), s.end());
}

void write_bytes(const fs::path& p, const std::vector<uint8_t>& b) {
  std::ofstream o(p, std::ios::binary | std::ios::trunc);
  o.write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
}

std::set<std::array<uint32_t, 3>> position_set(const DecodedMesh& m) {
  std::set<std::array<uint32_t, 3>> s;
  for (size_t v = 0; v < m.vertex_count(); ++v) {
    std::array<uint32_t, 3> k;
    std::memcpy(k.data(), &m.positions[3 * v], 12);
    s.insert(k);
  }
  return s;
}

/// Reconstructs `args` (input and options) into d/c, requires success, and checks that
/// verify_cache passes with seams checked; returns its report.
VerifyReport reconstruct_and_verify(const fs::path& d, const std::string& args) {
  RunResult r = run_cli("reconstruct " + args + " -o " + (d / "c").string() + " --quiet");
  INFO(r.err);
  REQUIRE(r.code == 0);
  VerifyReport rep = verify_cache(d / "c");
  INFO(dump(rep));
  CHECK(rep.ok());
  CHECK(rep.seams_checked > 0);
  return rep;
}

/// The real dam-break frame 36, or an empty path (with a SKIP warning) where the data is absent.
fs::path real_dambreak_frame() {
  fs::path frame = data_dir() / "sph" / "dambreak" / "frame_036.bgeo";
  if (fs::exists(frame)) return frame;
  WARN("SKIP: real SPH data not found at " << frame.string());
  return {};
}

}  // namespace

TEST_CASE("verify: a CLI cache passes, every kind of damage is reported", "[verify]") {
  const fs::path root = fresh_dir("verify");
  const fs::path base = root / "base";
  RunResult r = run_cli("reconstruct scene:dambreak:20000:jitter=0.3 -r 0.01 -o " +
                        base.string() + " --quiet --brick-cells 16");
  INFO(r.err);
  REQUIRE(r.code == 0);

  const Manifest man = read_manifest(base / kManifestFileName);
  REQUIRE(man.frames.size() == 1);
  const FrameRecord& frame = man.frames[0];
  REQUIRE(frame.chunks.size() > 8);
  REQUIRE(frame.quantization);

  int n = 0;
  auto copy_case = [&](const std::string& name) {
    fs::path d = root / (std::to_string(n++) + "_" + name);
    fs::copy(base, d, fs::copy_options::recursive);
    return d;
  };

  {
    VerifyReport rep = verify_cache(base);
    INFO(dump(rep));
    CHECK(rep.ok());
    CHECK(rep.frames == 1);
    CHECK(rep.chunks == frame.chunks.size());
    CHECK(rep.seams_checked > 0);
    CHECK(rep.shared_vertices > 0);
    VerifyReport one = verify_cache(base, 1);
    CHECK(one.ok());
    CHECK(one.seams_checked == rep.seams_checked);
    CHECK(one.shared_vertices == rep.shared_vertices);
  }

  const ChunkRecord& c0 = frame.chunks[frame.chunks.size() / 2];
  {
    INFO("case: flipped byte");
    fs::path d = copy_case("flip");
    std::vector<uint8_t> b = read_bytes(d / c0.file);
    b[b.size() / 2] ^= 0x10;
    write_bytes(d / c0.file, b);
    VerifyReport rep = verify_cache(d);
    INFO(dump(rep));
    CHECK(has_fault(rep, c0.file, "checksum"));
    CHECK(rep.faults.size() == 1);
  }
  {
    INFO("case: truncated chunk");
    fs::path d = copy_case("trunc");
    fs::resize_file(d / c0.file, c0.bytes / 2);
    VerifyReport rep = verify_cache(d);
    INFO(dump(rep));
    CHECK(has_fault(rep, c0.file, "size"));
    CHECK(rep.faults.size() == 1);
  }
  {
    INFO("case: missing chunk");
    fs::path d = copy_case("missing");
    fs::remove(d / c0.file);
    VerifyReport rep = verify_cache(d);
    INFO(dump(rep));
    CHECK(has_fault(rep, c0.file, "missing"));
    CHECK(rep.faults.size() == 1);
  }
  {
    INFO("case: orphan chunk file");
    fs::path d = copy_case("orphan");
    const std::string orphan =
        fs::path(c0.file).parent_path().generic_string() + "/b_99_99_99.drc";
    fs::copy_file(d / c0.file, d / orphan);
    VerifyReport rep = verify_cache(d);
    INFO(dump(rep));
    CHECK(has_fault(rep, orphan, "orphan"));
    CHECK(rep.faults.size() == 1);
  }
  {
    INFO("case: wrong vertex count in the manifest");
    fs::path d = copy_case("count");
    Manifest m = read_manifest(d / kManifestFileName);
    m.frames[0].chunks[frame.chunks.size() / 2].vertices += 1;
    write_manifest_atomic(d / kManifestFileName, m);
    VerifyReport rep = verify_cache(d);
    INFO(dump(rep));
    CHECK(has_fault(rep, c0.file, "count"));
    CHECK(rep.faults.size() == 1);
  }
  {
    INFO("case: malformed manifest");
    fs::path d = copy_case("badjson");
    write_bytes(d / kManifestFileName, {'{', '"', 'x'});
    VerifyReport rep = verify_cache(d);
    INFO(dump(rep));
    REQUIRE(rep.faults.size() == 1);
    CHECK(rep.faults[0].file == kManifestFileName);
    CHECK(rep.frames == 0);
  }
  {
    INFO("case: a seam vertex moved by one step, hashes fixed up");
    fs::path d = copy_case("seam");
    ChunkCacheReader reader(d);
    // A face-adjacent pair (lower brick A, upper brick B) sharing vertices.
    size_t ia = 0, ib = 0;
    int axis = -1;
    DecodedMesh ma;
    std::array<uint32_t, 3> shared{};
    for (size_t i = 0; i < frame.chunks.size() && axis < 0; ++i) {
      for (size_t j = 0; j < frame.chunks.size() && axis < 0; ++j) {
        const Index3 &a = frame.chunks[i].brick, &b = frame.chunks[j].brick;
        int diff = -1, ndiff = 0;
        for (int k = 0; k < 3; ++k)
          if (a[k] != b[k]) {
            ++ndiff;
            diff = b[k] == a[k] + 1 ? k : -1;
          }
        if (ndiff != 1 || diff < 0) continue;
        DecodedMesh da = decode_draco_chunk(reader.read_chunk_verified(frame.chunks[i]));
        DecodedMesh db = decode_draco_chunk(reader.read_chunk_verified(frame.chunks[j]));
        auto sa = position_set(da), sb = position_set(db);
        for (const auto& k : sa)
          if (sb.count(k)) {
            shared = k;
            ia = i;
            ib = j;
            axis = diff;
            ma = std::move(da);
            break;
          }
      }
    }
    REQUIRE(axis >= 0);
    const ChunkRecord& ca = frame.chunks[ia];
    const ChunkRecord& cb = frame.chunks[ib];
    size_t moved = 0;
    for (size_t v = 0; v < ma.vertex_count(); ++v) {
      std::array<uint32_t, 3> k;
      std::memcpy(k.data(), &ma.positions[3 * v], 12);
      if (k != shared) continue;
      ma.positions[3 * v + axis] -= frame.quantization->step;  // into A, off the face
      ++moved;
    }
    REQUIRE(moved == 1);
    BrickMesh bm;
    bm.keys.assign(ma.vertex_count(), 0);
    bm.positions = ma.positions;
    bm.normals = ma.normals;
    bm.triangles = ma.triangles;
    const std::vector<uint8_t> drc = encode_draco_chunk(bm, *frame.quantization);
    write_bytes(d / ca.file, drc);
    Manifest m = read_manifest(d / kManifestFileName);
    m.frames[0].chunks[ia].bytes = drc.size();
    m.frames[0].chunks[ia].xxh64 = XXH64(drc.data(), drc.size(), 0);
    write_manifest_atomic(d / kManifestFileName, m);

    VerifyReport rep = verify_cache(d);
    INFO(dump(rep));
    REQUIRE_FALSE(rep.ok());
    for (const VerifyFault& f : rep.faults) CHECK(f.what.rfind("seam", 0) == 0);
    // The moved vertex's open edges match nothing, in A and in B alike.
    CHECK(has_fault(rep, ca.file, "seam: "));
    CHECK(has_fault(rep, cb.file, "seam: "));
    for (const VerifyFault& f : rep.faults)
      if (f.file == ca.file || f.file == cb.file)
        CHECK(f.what.find("open edges of this chunk match no other chunk") != std::string::npos);
  }
  {
    INFO("case: a chunk dropped from the manifest and the disk (frame still complete)");
    fs::path d = copy_case("dropped");
    Manifest m = read_manifest(d / kManifestFileName);
    REQUIRE(m.frames[0].complete);
    m.frames[0].chunks.erase(m.frames[0].chunks.begin() + std::ptrdiff_t(frame.chunks.size() / 2));
    write_manifest_atomic(d / kManifestFileName, m);
    fs::remove(d / c0.file);
    VerifyReport rep = verify_cache(d);
    INFO(dump(rep));
    REQUIRE_FALSE(rep.ok());
    for (const VerifyFault& f : rep.faults) {
      CHECK(f.file != c0.file);
      CHECK(f.what.find("open edges of this chunk match no other chunk") != std::string::npos);
    }
  }
  {
    INFO("case: a chunk replaced by another valid chunk, records fixed up");
    fs::path d = copy_case("replaced");
    const size_t ic = frame.chunks.size() / 2, ix = ic == 0 ? 1 : ic - 1;
    const ChunkRecord& cx = frame.chunks[ix];
    fs::copy_file(d / cx.file, d / c0.file, fs::copy_options::overwrite_existing);
    Manifest m = read_manifest(d / kManifestFileName);
    ChunkRecord& r0 = m.frames[0].chunks[ic];
    r0.bytes = cx.bytes;
    r0.xxh64 = cx.xxh64;
    r0.vertices = cx.vertices;
    r0.triangles = cx.triangles;
    r0.bbox = cx.bbox;
    write_manifest_atomic(d / kManifestFileName, m);
    VerifyReport rep = verify_cache(d);
    INFO(dump(rep));
    REQUIRE_FALSE(rep.ok());
    // The copy's open edges are now open in three chunks; c0's old neighbours have cracks.
    bool crowded = false, crack = false;
    for (const VerifyFault& f : rep.faults) {
      if (f.what.find("two or more other chunks") != std::string::npos) crowded = true;
      if (f.file != c0.file && f.what.find("match no other chunk") != std::string::npos)
        crack = true;
    }
    CHECK(crowded);
    CHECK(crack);
    CHECK(has_fault(rep, c0.file, "seam: "));
  }
  fs::remove_all(root);
}

TEST_CASE("verify: a cache written with mesh smoothing passes", "[verify]") {
  // Weighted smoothing moves owned vertices exactly onto brick face planes here and seam
  // vertices off them: the face-plane check this replaced reported 2 false seam faults.
  const fs::path d = fresh_dir("verify_smooth");
  const VerifyReport rep = reconstruct_and_verify(
      d, "scene:dambreak:20000:jitter=0.3 -r 0.01 --brick-cells 16 --mesh-smoothing 25"
         " --mesh-smoothing-method weighted");
  CHECK(rep.shared_vertices > 0);
  RunResult v = run_cli("verify " + (d / "c").string());
  INFO(v.out + v.err);
  CHECK(v.code == 0);
  fs::remove_all(d);
}

TEST_CASE("verify: the smoothed real dam-break frame passes", "[verify-data]") {
  const fs::path frame = real_dambreak_frame();
  if (frame.empty()) return;
  fs::path d = fresh_dir("verify_data_smooth");
  reconstruct_and_verify(
      d, frame.string() + " -r 0.009 --mesh-smoothing 25 --mesh-smoothing-method weighted");
  fs::remove_all(d);
}

TEST_CASE("verify: timing on the real dam-break frame", "[.][verify-data]") {
  const fs::path frame = real_dambreak_frame();
  if (frame.empty()) return;
  fs::path d = fresh_dir("verify_data");
  auto t0 = std::chrono::steady_clock::now();
  RunResult r = run_cli("reconstruct " + frame.string() + " -r 0.009 -o " + (d / "c").string() +
                        " --quiet");
  INFO(r.err);
  REQUIRE(r.code == 0);
  auto t1 = std::chrono::steady_clock::now();
  VerifyReport rep = verify_cache(d / "c");
  auto t2 = std::chrono::steady_clock::now();
  INFO(dump(rep));
  CHECK(rep.ok());
  VerifyReport one = verify_cache(d / "c", 1);
  auto t3 = std::chrono::steady_clock::now();
  CHECK(one.ok());
  CHECK(one.shared_vertices == rep.shared_vertices);
  const double rs = std::chrono::duration<double>(t1 - t0).count();
  const double vs = std::chrono::duration<double>(t2 - t1).count();
  const double v1 = std::chrono::duration<double>(t3 - t2).count();
  WARN("reconstruct " << rs << " s; verify " << vs << " s (1 thread: " << v1 << " s): "
                      << rep.chunks << " chunks, "
                      << rep.seams_checked << " seams, " << rep.shared_vertices
                      << " shared vertices");
  fs::remove_all(d);
}
