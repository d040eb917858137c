// reconstruct --lod N --lod-region R (coarser levels merged per R³ bricks, io/job/lod_regions.h):
// every level of a bricked ball welds into a closed 2-manifold, alone and mixed with level-0
// bricks and other regions' levels; the manifest's error holds against the welded level 0
// recomputed here; fewer chunks and fewer triangles than per-brick levels; verify checks the
// regions (and catches a damaged one); export --lod K reads them; level 0 stays the plain
// cache's bytes; out of core (a memory limit that spills the bins) gives the in-memory run's
// bytes. Threads and resume: test_cli_lod_usd.cpp.
#include <catch2/catch.hpp>

#include <cmath>
#include <nlohmann/json.hpp>

#include "cache_helpers.h"
#include "cli_helpers.h"
#include "engine/mesh/mesh_lod.h"
#include "engine/mesh/mesh_topology.h"
#include "formats/draco_chunk.h"
#include "io/chunk_cache.h"
#include "io/verify.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

/// The records `recs`, decoded, concatenated and welded by position.
DecodedMesh welded_records(const ChunkCacheReader& r, const std::vector<ChunkRecord>& recs) {
  std::vector<DecodedMesh> parts;
  for (const ChunkRecord& c : recs) parts.push_back(decode_draco_chunk(r.read_chunk_verified(c)));
  return weld_decoded_parts(parts);
}

MeshReport report(const DecodedMesh& m) { return analyze_mesh(m.positions, m.triangles); }

const std::string kBall = "reconstruct scene:ball:30000:jitter=0.3 -r 0.01 --quiet --brick-cells 16 ";

}  // namespace

TEST_CASE("lod regions: every level welds closed alone and mixed, errors hold, fewer chunks",
          "[lod][cli]") {
  const fs::path d = fresh_dir("lod_regions");
  REQUIRE(run_cli(kBall + "--lod 3 -o " + (d / "bricks").string()).code == 0);
  REQUIRE(run_cli(kBall + "-o " + (d / "plain").string()).code == 0);
  uint64_t brick_l1 = 0;
  for (const ChunkRecord& c : ChunkCacheReader(d / "bricks").manifest().frames.at(0).chunks)
    brick_l1 += c.lod.at(0).triangles;
  for (int R : {2, 4}) {
    CAPTURE(R);
    const fs::path out = d / ("r" + std::to_string(R));
    const RunResult run = run_cli(kBall + "--lod 3 --lod-region " + std::to_string(R) + " -o " +
                                  out.string());
    INFO(run.err);
    REQUIRE(run.code == 0);
    CHECK(chunk_hashes(out) == chunk_hashes(d / "plain"));  // level 0: the plain cache's bytes
    ChunkCacheReader reader(out);
    const Manifest& man = reader.manifest();
    CHECK(man.header.parameters.at("lod_region") == R);
    const FrameRecord& f = man.frames.at(0);
    REQUIRE(f.regions.size() > 1);
    CHECK(f.regions.size() < f.chunks.size());
    REQUIRE(frame_lod_levels(f) == 3);
    const double dx = man.header.lattice.dx;
    const double step_dx = double(f.quantization->step) / dx;
    std::vector<uint64_t> tris(4, 0);
    for (const ChunkRecord& c : f.chunks) {
      CHECK(c.lod.empty());
      tris[0] += c.triangles;
    }
    for (size_t i = 0; i < f.regions.size(); ++i) {
      const RegionRecord& g = f.regions[i];
      CHECK(g.bricks == R);
      std::vector<ChunkRecord> members;
      for (const ChunkRecord& c : f.chunks)
        if (region_of(c.brick, R) == g.region) members.push_back(c);
      REQUIRE(!members.empty());
      const BrickMesh l0 = as_brick_mesh(welded_records(reader, members));
      for (int level = 1; level <= 3; ++level) {
        const LodRecord& l = g.lod.at(size_t(level) - 1);
        CHECK(l.file == region_file_name(f.index, g.region, level));
        tris[size_t(level)] += l.triangles;
        std::vector<int> levels(f.regions.size(), 0);
        levels[i] = level;
        std::vector<int> extent;
        std::vector<ChunkRecord> one;
        for (const ChunkRecord& c : region_view(f, levels, &extent))
          if (c.file == l.file) one.push_back(c);
        REQUIRE(one.size() == 1);
        const double e = sampled_hausdorff(l0, as_brick_mesh(welded_records(reader, one)), dx) / dx;
        CHECK(e <= l.error_dx + 2 * step_dx + 1e-9);
        CHECK(l.error_dx <= 0.5 * (1 << (level - 1)) + 1e-12);
      }
    }
    CAPTURE(tris[0], tris[1], tris[2], tris[3], brick_l1);
    CHECK(tris[1] < tris[0]);
    CHECK(tris[3] <= tris[2]);
    CHECK(tris[1] < brick_l1);  // the merged interiors simplify past the brick borders
    // Each level alone, and mixes: regions by parity at levels 0 and 3 (level 0 = bricks), and
    // region index mod 4.
    for (int mix = 0; mix < 6; ++mix) {
      CAPTURE(mix);
      std::vector<int> levels(f.regions.size());
      for (size_t i = 0; i < levels.size(); ++i) {
        const Index3& b = f.regions[i].region;
        levels[i] = mix < 4 ? mix : mix == 4 ? int(((b[0] + b[1] + b[2]) % 2 + 2) % 2) * 3 : int(i % 4);
      }
      const MeshReport rep = report(welded_records(reader, region_view(f, levels)));
      CHECK(rep.closed_manifold);
      CHECK(rep.boundary_edges == 0);
      CHECK(rep.nonmanifold_edges == 0);
      CHECK(rep.nonmanifold_vertices == 0);
      CHECK(rep.euler == 2);
      if (mix < 4) CHECK(rep.triangles == tris[size_t(mix)]);
    }
    const VerifyReport v = verify_cache(out);
    for (const VerifyFault& x : v.faults) UNSCOPED_INFO(x.file << ": " << x.what);
    CHECK(v.ok());
    CHECK(v.lod_chunks >= 3 * f.regions.size());
    // export --lod 2 reads the merged level.
    REQUIRE(run_cli("export " + out.string() + " --lod 2 -o " + (d / "l2.ply").string()).code == 0);
    const std::string ply = slurp(d / "l2.ply");
    CHECK(ply.find("element face " + std::to_string(tris[2]) + "\n") != std::string::npos);
    const RunResult info = run_cli("info " + out.string());
    CHECK(info.out.find("merged per " + std::to_string(R) + "^3 bricks") != std::string::npos);
  }
  // A damaged region level is reported; --lod-region without --lod is refused.
  ChunkCacheReader reader(d / "r2");
  const std::string victim = reader.manifest().frames.at(0).regions.at(0).lod.at(1).file;
  fs::resize_file(d / "r2" / victim, fs::file_size(d / "r2" / victim) - 3);
  const VerifyReport bad = verify_cache(d / "r2");
  CHECK_FALSE(bad.ok());
  bool named = false;
  for (const VerifyFault& x : bad.faults) named = named || x.file == victim;
  CHECK(named);
  CHECK(run_cli(kBall + "--lod-region 2 -o " + (d / "nolod").string()).code != 0);
  fs::remove_all(d);
}

TEST_CASE("lod regions out of core equal in core, byte for byte", "[lod][cli][outofcore]") {
  // The regions are built from the written level-0 chunks (lod_regions.h), so spilling the bins
  // must not change a byte of any level; under the limit they also run one budget at a time.
  const fs::path d = fresh_dir("lod_regions_ooc");
  const std::string job = "reconstruct scene:ball:60000:jitter=0.3 -r 0.01 --quiet --brick-cells 16 "
                          "--lod 2 --lod-region 2 ";
  RunResult in = run_cli(job + "-o " + (d / "in").string() + " --stats-json " +
                         (d / "in.json").string());
  INFO(in.err);
  REQUIRE(in.code == 0);
  // The smallest workable limit leaves (almost) nothing for resident bins: they spill.
  RunResult ooc = run_at_smallest_limit(job + "--overwrite -o " + (d / "ooc").string(),
                                        " --stats-json " + (d / "ooc.json").string());
  INFO(ooc.err);
  REQUIRE(ooc.code == 0);
  auto frame0 = [&](const char* run) {
    return nlohmann::json::parse(slurp(d / (std::string(run) + ".json")))["frames"][0];
  };
  CHECK(frame0("in")["spill"]["flushes"] == 0);
  CHECK(frame0("ooc")["spill"]["flushes"].get<int>() > 0);
  CHECK(frame0("ooc")["lod_regions"]["regions"] == frame0("in")["lod_regions"]["regions"]);
  const FrameRecord fi = ChunkCacheReader(d / "in").manifest().frames.at(0);
  const FrameRecord fo = ChunkCacheReader(d / "ooc").manifest().frames.at(0);
  REQUIRE(fi.regions.size() > 8);
  CHECK(fo.chunks == fi.chunks);    // level 0: files, counts, boxes, hashes
  CHECK(fo.regions == fi.regions);  // levels 1..2: files, counts, hashes, measured errors
  size_t files = 0;
  for (const RegionRecord& g : fi.regions)
    for (const LodRecord& l : g.lod) {
      CAPTURE(l.file);
      CHECK(slurp(d / "ooc" / l.file) == slurp(d / "in" / l.file));
      ++files;
    }
  for (const ChunkRecord& c : fi.chunks) CHECK(slurp(d / "ooc" / c.file) == slurp(d / "in" / c.file));
  CHECK(files == 2 * fi.regions.size());
  CHECK(verify_cache(d / "ooc").ok());
  fs::remove_all(d);
}
