// Shards of a frame. See shard.h.
#include "io/job/shard.h"

#include "io/mpi/exchange.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <numeric>
#include <set>

#include "engine/error.h"
#include "engine/particle_bins.h"
#include "io/atomic_file.h"
#include "io/job/lod_regions.h"
#include "io/memory_budget.h"
#include "io/mpi/mpi_session.h"
#include "io/spill_bins.h"

namespace surfstream {
namespace fs = std::filesystem;

namespace {

constexpr int kMaxShards = 65536;

[[noreturn]] void shard_error(const std::string& what) {
  throw Error(Stage::settings, "--shard: " + what);
}

std::optional<long long> env_int(const char* name) {
  const char* v = std::getenv(name);
  if (!v || !*v) return std::nullopt;
  char* end = nullptr;
  const long long x = std::strtoll(v, &end, 10);
  if (*end) shard_error(std::string(name) + "='" + v + "' is not an integer");
  return x;
}

ShardSpec checked(long long i, long long n, const std::string& from) {
  if (n < 1 || n > kMaxShards || i < 0 || i >= n)
    shard_error("'" + from + "': needs 0 <= I < N <= " + std::to_string(kMaxShards));
  return {int(i), int(n)};
}

/// The mpirun rank and size (OpenMPI, then MPICH/PMI), when launched by one.
std::optional<std::pair<long long, long long>> mpi_rank() {
  for (auto [r, n] : {std::pair{"OMPI_COMM_WORLD_RANK", "OMPI_COMM_WORLD_SIZE"},
                      std::pair{"PMI_RANK", "PMI_SIZE"}}) {
    const auto rank = env_int(r), size = env_int(n);
    if (rank && size) return std::pair{*rank, *size};
  }
  return std::nullopt;
}

uint64_t spread_bits(uint64_t v) {  // 21 bits → every third bit
  v &= 0x1fffff;
  v = (v | v << 32) & 0x1f00000000ffffull;
  v = (v | v << 16) & 0x1f0000ff0000ffull;
  v = (v | v << 8) & 0x100f00f00f00f00full;
  v = (v | v << 4) & 0x10c30c30c30c30c3ull;
  v = (v | v << 2) & 0x1249249249249249ull;
  return v;
}

std::string header_json(const ManifestHeader& h) {
  Manifest m;
  m.header = h;
  nlohmann::json j;
  to_json(j, m);
  return j.dump();
}

std::string frame_name(int64_t frame) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06lld", static_cast<long long>(frame));
  return buf;
}

/// Parses "<frame>.<I>-of-<N>.json".
std::optional<std::tuple<int64_t, int, int>> parse_fragment_name(const std::string& name) {
  long long f = 0;
  int i = 0, n = 0, used = 0;
  if (std::sscanf(name.c_str(), "%lld.%d-of-%d.json%n", &f, &i, &n, &used) != 3 ||
      size_t(used) != name.size() || n < 1 || i < 0 || i >= n)
    return std::nullopt;
  return std::tuple{int64_t(f), i, n};
}

bool same_grid(const std::optional<Quantization>& a, const std::optional<Quantization>& b) {
  if (!a || !b) return !a && !b;
  return a->origin == b->origin && a->range == b->range && a->bits == b->bits &&
         a->step == b->step;
}

}  // namespace

std::string ShardSpec::tag() const {
  return "." + std::to_string(index) + "-of-" + std::to_string(count);
}

ShardSpec parse_shard(const std::string& text) {
  if (text == "auto") {
    if (const auto count = env_int("SLURM_ARRAY_TASK_COUNT")) {
      const auto id = env_int("SLURM_ARRAY_TASK_ID");
      if (!id) shard_error("auto: SLURM_ARRAY_TASK_COUNT is set but SLURM_ARRAY_TASK_ID is not");
      const long long min = env_int("SLURM_ARRAY_TASK_MIN").value_or(0);
      const long long step = std::max(1LL, env_int("SLURM_ARRAY_TASK_STEP").value_or(1));
      if ((*id - min) % step != 0) shard_error("auto: the array task id is off its step");
      return checked((*id - min) / step, *count, "auto (Slurm array task)");
    }
    if (const auto r = mpi_rank()) return checked(r->first, r->second, "auto (mpirun rank)");
    shard_error("auto: neither a Slurm array task (SLURM_ARRAY_TASK_ID/COUNT) nor an mpirun "
                "rank (OMPI_COMM_WORLD_RANK/SIZE)");
  }
  long long i = 0, n = 0;
  int used = 0;
  if (std::sscanf(text.c_str(), "%lld/%lld%n", &i, &n, &used) != 2 || size_t(used) != text.size())
    shard_error("'" + text + "' is not I/N or auto");
  return checked(i, n, text);
}

ShardSpec resolve_shard(const ReconstructOptions& o, const JobSettings& s) {
  ShardSpec shard;
  if (!o.shard.empty()) {
    shard = parse_shard(o.shard);
  } else if (const auto w = mpi_world()) {
    shard = checked(w->rank, w->size, "MPI rank");
  } else if (const auto r = mpi_rank(); r && r->second > 1) {
    shard = checked(r->first, r->second, "mpirun rank");
  }
  if (!shard.on()) return shard;
  const char* carried = nullptr;
  // --temporal and --spray hysteresis are computed over the whole frame before binning or
  // classified over every bin: every shard (which reads and bins the whole frame) builds the
  // same per-id state as one process and writes the same OUTDIR/state files (frame_carriers.h);
  // MPI ranks exchange --temporal's state by id (exchange.h) or read whole frames too.
  // apkg07's carry is recorded per computed brick: MPI ranks exchanging particles route it by
  // id (exchange_carry); shards (--shard, or ranks reading whole frames) cannot.
  const bool exchanging = o.shard.empty() && mpi_world() && exchange_supported(s);
  if (s.field.method == "apkg07" && s.field.apkg_carry && s.frames.size() > 1 && !exchanging)
    carried = "apkg07's carry (add --apkg-no-carry, or one frame per job)";
  if (carried)
    shard_error(std::string(carried) +
                " carries per-particle state from frame to frame over every brick; run the "
                "frame range in one process or under mpirun");
  if (s.field_vdb) shard_error("--field-vdb needs every brick's field in one process");
  if (!o.merged.empty())
    shard_error("--merged: export after the merge (surfstream export OUTDIR -o FILE)");
  if (o.overwrite)
    shard_error("--overwrite would delete the other shards' chunks; start from an empty OUTDIR");
  return shard;
}

std::vector<int> brick_shards(const std::vector<Index3>& bricks,
                              const std::vector<uint64_t>& keys,
                              const std::vector<uint32_t>& totals, int count) {
  std::vector<int> shard_of(bricks.size(), 0);
  if (count <= 1 || bricks.empty()) return shard_of;
  // Weight: the brick's home-bin particles (the field's cost) plus 1.5× the mean per brick
  // (meshing and encoding, which follow the surface, not the particles: about as much on the
  // dam break); scaled by 2·bricks to stay integer. Both lists ascend by pack_index3.
  std::vector<uint64_t> weight(bricks.size(), 0);
  Index3 lo = bricks.front();
  for (size_t i = 0, k = 0; i < bricks.size(); ++i) {
    const uint64_t key = pack_index3(bricks[i]);
    while (k < keys.size() && keys[k] < key) ++k;
    if (k < keys.size() && keys[k] == key) weight[i] += totals[k];
    for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], bricks[i][a]);
  }
  uint64_t particles = 0;
  for (uint64_t w : weight) particles += w;
  for (uint64_t& w : weight) w = 2 * w * bricks.size() + 3 * particles + 1;
  std::vector<uint64_t> morton(bricks.size());
  for (size_t i = 0; i < bricks.size(); ++i)
    morton[i] = spread_bits(uint64_t(bricks[i][0] - lo[0])) |
                spread_bits(uint64_t(bricks[i][1] - lo[1])) << 1 |
                spread_bits(uint64_t(bricks[i][2] - lo[2])) << 2;
  std::vector<size_t> order(bricks.size());
  std::iota(order.begin(), order.end(), size_t(0));
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return morton[a] != morton[b] ? morton[a] < morton[b] : a < b;
  });
  unsigned __int128 total = 0;
  for (uint64_t w : weight) total += w;
  // A brick belongs to the shard its weight's midpoint falls in: N contiguous Morton ranges.
  unsigned __int128 before = 0;
  for (size_t i : order) {
    const unsigned __int128 mid2 = 2 * before + weight[i];
    const uint64_t s = uint64_t(mid2 * unsigned(count) / (2 * total));
    shard_of[i] = int(std::min<uint64_t>(s, uint64_t(count - 1)));
    before += weight[i];
  }
  return shard_of;
}

std::vector<bool> shard_bricks(const SpillBins& bins, const ShardSpec& shard) {
  std::vector<bool> owned(bins.bricks().size(), true);
  if (!shard.on() || shard.count == 1) return owned;
  std::vector<uint32_t> totals(bins.bin_keys().size());
  for (size_t k = 0; k < totals.size(); ++k) totals[k] = bins.bin_particles(k);
  const std::vector<int> of = brick_shards(bins.bricks(), bins.bin_keys(), totals, shard.count);
  for (size_t i = 0; i < of.size(); ++i) owned[i] = of[i] == shard.index;
  return owned;
}

fs::path fragment_path(const fs::path& outdir, int64_t frame, const ShardSpec& shard) {
  return outdir / "shards" /
         (frame_name(frame) + "." + std::to_string(shard.index) + "-of-" +
          std::to_string(shard.count) + ".json");
}

bool fragment_done(const fs::path& outdir, const ManifestHeader& header, int64_t frame,
                   const ShardSpec& shard) {
  const fs::path p = fragment_path(outdir, frame, shard);
  std::error_code ec;
  if (!fs::exists(p, ec)) return false;
  try {
    const Manifest m = read_manifest(p);
    return m.frames.size() == 1 && m.frames[0].index == frame &&
           header_json(m.header) == header_json(header);
  } catch (const Error&) {
    return false;
  }
}

namespace {
/// The merged levels of `frame` when the cache already lists it complete with the same chunks
/// (sorted by brick) and every region file is on disk at its size; none otherwise.
std::optional<std::vector<RegionRecord>> regions_already_built(
    const ChunkCacheWriter& cache, int64_t frame, const std::vector<ChunkRecord>& chunks) {
  const FrameRecord* f = cache.manifest().find_frame(frame);
  if (!f || !f->complete || f->regions.empty() || f->chunks != chunks) return std::nullopt;
  for (const RegionRecord& r : f->regions)
    for (const LodRecord& l : r.lod) {
      std::error_code ec;
      if (fs::file_size(cache.outdir() / l.file, ec) != l.bytes || ec) return std::nullopt;
    }
  return f->regions;
}
}  // namespace

bool compose_shard_frame(ChunkCacheWriter& cache, int64_t frame, int count,
                         uint64_t region_budget) {
  const ManifestHeader& header = cache.manifest().header;
  const std::string want = header_json(header);
  const int lod = header.parameters.value("lod", 0);
  const int lod_region = header.parameters.value("lod_region", 1);
  return cache.complete_frame_from([&]() -> std::optional<FrameRecord> {
    std::optional<FrameRecord> out;
    for (int i = 0; i < count; ++i) {
      const fs::path p = fragment_path(cache.outdir(), frame, {i, count});
      std::error_code ec;
      if (!fs::exists(p, ec)) return std::nullopt;
      Manifest m = read_manifest(p);
      if (m.frames.size() != 1 || m.frames[0].index != frame)
        throw Error(Stage::input, p.string() + ": not a fragment of frame " + std::to_string(frame));
      if (header_json(m.header) != want)
        throw Error(Stage::input, p.string() + ": made with other parameters than the cache");
      FrameRecord& f = m.frames[0];
      if (!out) {
        out = std::move(f);
        continue;
      }
      if (f.source != out->source || f.particles != out->particles ||
          f.dropped_outside_clip != out->dropped_outside_clip ||
          f.dropped_invalid != out->dropped_invalid || !same_grid(f.quantization, out->quantization) ||
          f.attributes != out->attributes)
        throw Error(Stage::input, p.string() + ": disagrees with shard 0 on the frame's input "
                                               "(the shards read different data?)");
      out->chunks.insert(out->chunks.end(), f.chunks.begin(), f.chunks.end());
      out->empty_bricks.insert(out->empty_bricks.end(), f.empty_bricks.begin(),
                               f.empty_bricks.end());
      // Spray point chunks: every shard lists all (whole-frame classification), an MPI rank
      // exchanging particles its own bricks': their union, in brick order as one process.
      out->points.insert(out->points.end(), f.points.begin(), f.points.end());
    }
    if (out) {
      auto key = [](const ChunkRecord& r) { return pack_index3(r.brick); };
      std::stable_sort(out->points.begin(), out->points.end(),
                       [&](const ChunkRecord& a, const ChunkRecord& b) { return key(a) < key(b); });
      for (size_t i = 1; i < out->points.size(); ++i)
        if (key(out->points[i]) == key(out->points[i - 1]) && out->points[i] != out->points[i - 1])
          throw Error(Stage::input, "frame " + std::to_string(frame) +
                                        ": the shards' fragments disagree on a spray point chunk");
      out->points.erase(std::unique(out->points.begin(), out->points.end()), out->points.end());
      if (lod > 0 && lod_region > 1) {  // merged levels: from every shard's chunks (lod_regions.h)
        if (!out->quantization)
          throw Error(Stage::input, "frame " + std::to_string(frame) + ": --lod-region needs the "
                                    "frame's quantization in its fragments");
        std::vector<ChunkRecord> chunks = out->chunks;
        std::sort(chunks.begin(), chunks.end(),
                  [](const ChunkRecord& a, const ChunkRecord& b) { return a.brick < b.brick; });
        if (auto done = regions_already_built(cache, frame, chunks)) {
          out->regions = std::move(*done);  // composed before (merge run again): not rebuilt
        } else {
          out->regions = write_lod_regions(cache, frame, chunks, *out->quantization,
                                           out->attributes,
                                           {.levels = lod, .bricks = lod_region,
                                            .dx = header.lattice.dx, .budget = region_budget});
        }
      }
    }
    return out;
  });
}

bool complete_shard_frame(ChunkCacheWriter& cache, const FrameRecord& rec,
                          const ShardSpec& shard, uint64_t region_budget) {
  Manifest m;
  m.header = cache.manifest().header;
  FrameRecord& f = m.frames.emplace_back(rec);
  f.complete = true;
  std::error_code ec;
  fs::create_directories(cache.outdir() / "shards", ec);
  // The chunks reach the disk before the fragment that lists them (like complete_frame).
  sync_filesystem(cache.outdir());
  write_manifest_atomic(fragment_path(cache.outdir(), rec.index, shard), m);
  return finish_shard_frame(cache, rec.index, shard, region_budget);
}

bool finish_shard_frame(ChunkCacheWriter& cache, int64_t frame, const ShardSpec& shard,
                        uint64_t region_budget) {
  if (!mpi_world()) return compose_shard_frame(cache, frame, shard.count, region_budget);
  mpi_barrier();  // every rank's fragment is written
  return mpi_world()->rank == 0 && compose_shard_frame(cache, frame, shard.count, region_budget);
}

MergeReport merge_shards(const fs::path& outdir) {
  const fs::path dir = outdir / "shards";
  std::error_code ec;
  // frame → N → shard indices present
  std::map<int64_t, std::map<int, std::set<int>>> found;
  std::optional<fs::path> first;
  if (fs::is_directory(dir, ec))
    for (const auto& e : fs::directory_iterator(dir, ec)) {
      const auto parsed = parse_fragment_name(e.path().filename().string());
      if (!parsed || !e.is_regular_file()) continue;
      const auto [f, i, n] = *parsed;
      found[f][n].insert(i);
      if (!first || e.path() < *first) first = e.path();
    }
  if (!first) throw Error(Stage::input, dir.string() + ": no shard fragments to merge");
  const Manifest h = read_manifest(*first);
  ChunkCacheWriter cache(outdir, false, h.header, true, true);
  MergeReport rep;
  const uint64_t limit = default_memory_limit();  // merged levels within the default budget
  const uint64_t region_budget = limit - std::min(limit, kFixedOverheadBytes);
  for (const auto& [frame, by_count] : found) {
    bool done = false;
    for (auto it = by_count.rbegin(); it != by_count.rend() && !done; ++it)
      if (int(it->second.size()) == it->first)
        done = compose_shard_frame(cache, frame, it->first, region_budget);
    if (done) {
      ++rep.frames;
      continue;
    }
    for (const auto& [n, have] : by_count) {
      std::string miss;
      for (int i = 0; i < n; ++i)
        if (!have.count(i)) miss += (miss.empty() ? "" : ", ") + std::to_string(i);
      rep.missing.push_back("frame " + std::to_string(frame) + ": shard(s) " + miss + " of " +
                            std::to_string(n) + " missing");
    }
  }
  return rep;
}

}  // namespace surfstream
