#include "io/chunk_cache.h"

#include <fcntl.h>
#include <unistd.h>
#include <xxhash.h>

#include <algorithm>
#include <atomic>
#include <csignal>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <set>

#include <tbb/parallel_for.h>

#include "engine/error.h"
#include "engine/mesh/mesh_topology.h"
#include "formats/draco_chunk.h"
#include "io/atomic_file.h"
#include "io/cache_lock.h"

namespace surfstream {

namespace fs = std::filesystem;

namespace {

std::atomic<uint64_t> g_probe_counter{0};

std::string frame_dir_name(int64_t frame) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06lld", static_cast<long long>(frame));
  return buf;
}

bool is_frame_dir_name(const std::string& s) {
  if (s.empty()) return false;
  size_t i = s[0] == '-' ? 1 : 0;
  if (i >= s.size()) return false;
  for (; i < s.size(); ++i)
    if (s[i] < '0' || s[i] > '9') return false;
  return true;
}

bool is_chunk_name(const std::string& s) {
  return s.size() > 6 && (s.rfind("b_", 0) == 0 || s.rfind("p_", 0) == 0 || s.rfind("r_", 0) == 0) &&
         s.ends_with(".drc");
}

[[noreturn]] void out_err(const fs::path& p, const std::string& what) {
  throw Error(Stage::output, p.string() + ": " + what);
}

void remove_file(const fs::path& p) {
  std::error_code ec;
  fs::remove(p, ec);
  if (ec) out_err(p, "cannot remove: " + ec.message());
}

/// Whether the process named by a temp file ("<x>.tmp.<pid>.<n>") is alive on this host.
bool temp_writer_alive(const std::string& name) {
  const size_t p = name.rfind(".tmp.");
  const long pid = std::strtol(name.c_str() + p + 5, nullptr, 10);
  if (pid <= 0 || pid == long(::getpid())) return false;
  return ::kill(pid_t(pid), 0) == 0 || errno == EPERM;
}

/// Removes the files of `dir` ending in `ext` and temp files, then `dir` if it is empty.
void clean_subdir(const fs::path& dir, const char* ext) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return;
  for (const auto& f : fs::directory_iterator(dir, ec)) {
    const std::string fn = f.path().filename().string();
    if (f.is_regular_file() && (f.path().extension() == ext || is_atomic_temp_name(fn)))
      remove_file(f.path());
  }
  fs::remove(dir, ec);  // only succeeds when empty
}

/// Deletes only what a cache writes: chunk files and temp files in frame dirs, temp files in
/// OUTDIR, then empty frame dirs, frames/ if empty, and manifest.json last.
void clean_cache(const fs::path& outdir) {
  std::error_code ec;
  const fs::path frames = outdir / "frames";
  if (fs::is_directory(frames, ec)) {
    for (const auto& d : fs::directory_iterator(frames, ec)) {
      const std::string dn = d.path().filename().string();
      if (!d.is_directory() || !is_frame_dir_name(dn)) continue;
      for (const auto& f : fs::directory_iterator(d.path(), ec)) {
        const std::string fn = f.path().filename().string();
        if (f.is_regular_file() && (is_chunk_name(fn) || is_atomic_temp_name(fn)))
          remove_file(f.path());
      }
      fs::remove(d.path(), ec);  // only succeeds when empty
    }
    fs::remove(frames, ec);  // only succeeds when empty
  }
  for (const auto& f : fs::directory_iterator(outdir, ec)) {
    const std::string fn = f.path().filename().string();
    if (f.is_regular_file() && is_atomic_temp_name(fn)) remove_file(f.path());
  }
  clean_subdir(outdir / "state", ".state");  // carried cross-frame state (carried_state.h)
  clean_subdir(outdir / "shards", ".json");  // shard fragments (io/job/shard.h)
  const fs::path journal = outdir / "journal";
  if (fs::is_directory(journal, ec)) {
    for (const auto& f : fs::directory_iterator(journal, ec))
      if (f.is_regular_file() && f.path().extension() == ".jsonl") remove_file(f.path());
    fs::remove(journal, ec);  // only succeeds when empty
  }
  remove_file(outdir / kManifestFileName);
}

}  // namespace

namespace {
std::string brick_file_name(int64_t frame, const char* prefix, const Index3& b) {
  return "frames/" + frame_dir_name(frame) + "/" + prefix + std::to_string(b[0]) + "_" +
         std::to_string(b[1]) + "_" + std::to_string(b[2]) + ".drc";
}
}  // namespace

std::string chunk_file_name(int64_t frame, const Index3& b) {
  return brick_file_name(frame, "b_", b);
}
std::string lod_file_name(int64_t frame, const Index3& b, int level) {
  std::string f = chunk_file_name(frame, b);
  return f.insert(f.size() - 4, ".l" + std::to_string(level));
}
std::string region_file_name(int64_t frame, const Index3& r, int level) {
  std::string f = brick_file_name(frame, "r_", r);
  return f.insert(f.size() - 4, ".l" + std::to_string(level));
}
std::string point_file_name(int64_t frame, const Index3& b) {
  return brick_file_name(frame, "p_", b);
}

// ---------------------------------------------------------------------------------------------

ChunkCacheWriter::ChunkCacheWriter(fs::path outdir, bool overwrite, ManifestHeader header,
                                   bool resume, bool shared)
    : outdir_(std::move(outdir)) {
  std::error_code ec;
  const fs::file_status st = fs::status(outdir_, ec);
  if (fs::exists(st) && !fs::is_directory(st)) out_err(outdir_, "exists and is not a directory");
  if (!fs::exists(st)) {
    fs::create_directories(outdir_, ec);
    if (ec) out_err(outdir_, "cannot create directory: " + ec.message());
  }
  {  // writability probe (named like a temp file so an interrupted probe is cleaned later)
    const fs::path probe = outdir_ / (".surfstream-probe.tmp." + std::to_string(::getpid()) + "." +
                                      std::to_string(g_probe_counter.fetch_add(1)));
    const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd < 0) out_err(outdir_, std::string("not writable: ") + std::strerror(errno));
    ::close(fd);
    ::unlink(probe.c_str());
  }
  if (fs::exists(outdir_ / kManifestFileName, ec)) {
    if (resume && !overwrite) {
      Manifest old = read_manifest(outdir_ / kManifestFileName);
      const std::string a = parameters_hash(old.header.parameters),
                        b = parameters_hash(header.parameters);
      if (a != b || old.header.method != header.method ||
          old.header.brick_cells != header.brick_cells ||
          old.header.lattice.anchor != header.lattice.anchor ||
          old.header.lattice.dx != header.lattice.dx)
        throw Error(Stage::resume, outdir_.string() + ": the cache was made with other "
                                       "parameters (hash " + a + ", this run " + b +
                                       "); refusing to resume (use --overwrite to start over)");
      // Leftover temp files of the interrupted run are never part of the cache. One whose
      // writer is alive on this host is another writer's, in flight (job-array tasks resuming
      // one cache): kept; shared writers remove none.
      if (!shared)
        for (const auto& d : fs::recursive_directory_iterator(outdir_, ec))
          if (d.is_regular_file() && is_atomic_temp_name(d.path().filename().string()) &&
              !temp_writer_alive(d.path().filename().string()))
            remove_file(d.path());
      manifest_ = std::move(old);
      return;
    }
    if (!overwrite)
      out_err(outdir_, "already holds a surfstream cache (use --overwrite, or --resume)");
    clean_cache(outdir_);
  }
  manifest_.header = std::move(header);
  if (create_manifest_exclusive(outdir_ / kManifestFileName, manifest_)) return;
  // Another writer created it since the check above.
  if (!shared && !resume) out_err(outdir_, "another run created a cache here meanwhile");
  ManifestLock lock(outdir_ / kManifestFileName);
  reload_frames_locked(lock);
}

void ChunkCacheWriter::reload_frames_locked(const ManifestLock& lock) {
  Manifest disk = lock.read();
  if (parameters_hash(disk.header.parameters) != parameters_hash(manifest_.header.parameters) ||
      disk.header.method != manifest_.header.method ||
      disk.header.brick_cells != manifest_.header.brick_cells)
    throw Error(Stage::output, (outdir_ / kManifestFileName).string() +
                                   ": rewritten by another run with other parameters");
  manifest_.frames = std::move(disk.frames);
}

ChunkRecord ChunkCacheWriter::write_points(int64_t frame, Index3 brick,
                                           std::span<const uint8_t> drc, uint64_t points,
                                           const BBox& bbox) {
  ChunkRecord rec = write_chunk(frame, brick, drc, points, 0, bbox, point_file_name(frame, brick));
  return rec;
}

ChunkRecord ChunkCacheWriter::write_chunk(int64_t frame, Index3 brick,
                                          std::span<const uint8_t> drc, uint64_t vertices,
                                          uint64_t triangles, const BBox& bbox,
                                          std::string file) {
  ChunkRecord rec;
  rec.brick = brick;
  rec.file = file.empty() ? chunk_file_name(frame, brick) : std::move(file);
  rec.vertices = vertices;
  rec.triangles = triangles;
  rec.bytes = drc.size();
  rec.bbox = bbox;
  rec.xxh64 = XXH64(drc.data(), drc.size(), 0);
  const fs::path path = outdir_ / rec.file;
  std::error_code ec;
  fs::create_directories(path.parent_path(), ec);
  if (ec && !fs::is_directory(path.parent_path()))
    out_err(path.parent_path(), "cannot create directory: " + ec.message());
  write_file_atomic(path, drc, Sync::deferred);  // complete_frame syncs once for the frame
  return rec;
}

void ChunkCacheWriter::complete_frame(FrameRecord rec) {
  complete_frame_from([&] { return std::optional<FrameRecord>(std::move(rec)); });
}

bool ChunkCacheWriter::complete_frame_from(
    const std::function<std::optional<FrameRecord>()>& compose) {
  std::lock_guard<std::mutex> lock(mutex_);
  ManifestLock manifest_lock(outdir_ / kManifestFileName);
  std::optional<FrameRecord> composed = compose();
  if (!composed) return false;
  FrameRecord rec = std::move(*composed);
  std::sort(rec.chunks.begin(), rec.chunks.end(),
            [](const ChunkRecord& a, const ChunkRecord& b) { return a.brick < b.brick; });
  std::sort(rec.empty_bricks.begin(), rec.empty_bricks.end());
  std::sort(rec.points.begin(), rec.points.end(),
            [](const ChunkRecord& a, const ChunkRecord& b) { return a.brick < b.brick; });
  for (const std::vector<ChunkRecord>* list : {&rec.chunks, &rec.points})
  for (size_t i = 0; i < list->size(); ++i) {
    const ChunkRecord& c = (*list)[i];
    if (i > 0 && (*list)[i - 1].brick == c.brick)
      out_err(outdir_ / c.file, "listed twice in frame " + std::to_string(rec.index));
    std::vector<std::pair<const std::string*, uint64_t>> files = {{&c.file, c.bytes}};
    for (const LodRecord& l : c.lod) files.push_back({&l.file, l.bytes});
    for (const auto& [file, bytes] : files) {
      const fs::path p = outdir_ / *file;
      std::error_code ec;
      const uintmax_t size = fs::file_size(p, ec);
      if (ec) out_err(p, "chunk missing: " + ec.message());
      if (size != bytes)
        out_err(p, "chunk has " + std::to_string(size) + " bytes, expected " +
                       std::to_string(bytes));
    }
  }
  std::sort(rec.regions.begin(), rec.regions.end(),
            [](const RegionRecord& a, const RegionRecord& b) { return a.region < b.region; });
  for (const RegionRecord& r : rec.regions)
    for (const LodRecord& l : r.lod) {
      const fs::path p = outdir_ / l.file;
      std::error_code ec;
      const uintmax_t size = fs::file_size(p, ec);
      if (ec) out_err(p, "chunk missing: " + ec.message());
      if (size != l.bytes)
        out_err(p, "chunk has " + std::to_string(size) + " bytes, expected " +
                       std::to_string(l.bytes));
    }
  rec.complete = true;
  // Chunks were written without per-file fsync: make them durable before the manifest that
  // marks the frame complete can reach the disk.
  sync_filesystem(outdir_);

  reload_frames_locked(manifest_lock);  // frames other writers completed meanwhile
  auto it = std::lower_bound(manifest_.frames.begin(), manifest_.frames.end(), rec.index,
                             [](const FrameRecord& f, int64_t i) { return f.index < i; });
  std::vector<std::string> orphans;
  if (it != manifest_.frames.end() && it->index == rec.index) {
    std::set<std::string> keep;
    for_each_frame_file(rec, [&](const std::string& file) { keep.insert(file); });
    for_each_frame_file(*it, [&](const std::string& file) {
      if (!keep.count(file)) orphans.push_back(file);
    });
    *it = std::move(rec);
  } else {
    manifest_.frames.insert(it, std::move(rec));
  }
  write_manifest_atomic(outdir_ / kManifestFileName, manifest_);
  for (const std::string& f : orphans) {  // only after the manifest stopped referencing them
    std::error_code ec;
    fs::remove(outdir_ / f, ec);
  }
  return true;
}

// ---------------------------------------------------------------------------------------------

void canonicalize_triangles(std::vector<uint32_t>& tri) {
  const size_t n = tri.size() / 3;
  std::vector<std::array<uint32_t, 3>> t(n);
  for (size_t i = 0; i < n; ++i) {
    std::array<uint32_t, 3> a{tri[3 * i], tri[3 * i + 1], tri[3 * i + 2]};
    std::rotate(a.begin(), std::min_element(a.begin(), a.end()), a.end());  // keeps orientation
    t[i] = a;
  }
  std::sort(t.begin(), t.end());
  for (size_t i = 0; i < n; ++i)
    for (int k = 0; k < 3; ++k) tri[3 * i + k] = t[i][k];
}

ChunkCacheReader::ChunkCacheReader(const fs::path& outdir) { open(outdir); }

void ChunkCacheReader::open(const fs::path& outdir) {
  std::error_code ec;
  if (!fs::is_directory(outdir, ec))
    throw Error(Stage::input, outdir.string() + ": not a directory");
  if (!fs::exists(outdir / kManifestFileName, ec))
    throw Error(Stage::input, outdir.string() + ": no surfstream cache here (manifest.json missing)");
  manifest_ = read_manifest(outdir / kManifestFileName);
  outdir_ = outdir;
}

std::vector<uint8_t> ChunkCacheReader::read_chunk_verified(const ChunkRecord& rec) const {
  return read_chunk_file_verified(outdir_, rec);
}

DecodedMesh read_mesh_chunk(const fs::path& outdir, const ChunkRecord& rec) {
  const std::vector<uint8_t> bytes = read_chunk_file_verified(outdir, rec);
  try {
    return decode_draco_chunk(bytes);
  } catch (const Error& e) {
    throw Error(Stage::input, (outdir / rec.file).string() + ": " + e.what());
  }
}

std::vector<uint8_t> read_chunk_file_verified(const fs::path& outdir, const ChunkRecord& rec) {
  const fs::path p = outdir / rec.file;
  std::ifstream in(p, std::ios::binary | std::ios::ate);
  if (!in) throw Error(Stage::input, p.string() + ": cannot open: " + std::strerror(errno));
  const std::streamoff size = in.tellg();
  if (size < 0) throw Error(Stage::input, p.string() + ": cannot read");
  if (uint64_t(size) != rec.bytes)
    throw Error(Stage::input, p.string() + ": chunk has " + std::to_string(size) +
                                  " bytes, manifest says " + std::to_string(rec.bytes));
  std::vector<uint8_t> bytes(static_cast<size_t>(size));
  in.seekg(0);
  in.read(reinterpret_cast<char*>(bytes.data()), size);
  if (!in) throw Error(Stage::input, p.string() + ": read failed");
  const uint64_t h = XXH64(bytes.data(), bytes.size(), 0);
  if (h != rec.xxh64)
    throw Error(Stage::input, p.string() + ": corrupt chunk (xxh64 " + hex16(h) +
                                  ", manifest says " + hex16(rec.xxh64) + ")");
  return bytes;
}

PointSet ChunkCacheReader::load_frame_points(int64_t index) const {
  const FrameRecord* f = manifest_.find_frame(index);
  if (!f || !f->complete)
    throw Error(Stage::input, outdir_.string() + ": frame " + std::to_string(index) +
                                  (f ? " is incomplete" : " is not in the cache"));
  PointSet all;
  for (const ChunkRecord& c : f->points) {
    PointSet p;
    try {
      p = decode_draco_points(read_chunk_verified(c));
    } catch (const Error& e) {
      throw Error(Stage::input, (outdir_ / c.file).string() + ": " + e.what());
    }
    // Velocity / id only when every chunk has them (one run writes the same set everywhere).
    const bool first = all.size() == 0;
    if (!first && p.velocity.empty() != all.velocity.empty()) p.velocity.clear(), all.velocity.clear();
    if (!first && p.id.empty() != all.id.empty()) p.id.clear(), all.id.clear();
    all.positions.insert(all.positions.end(), p.positions.begin(), p.positions.end());
    all.radius.insert(all.radius.end(), p.radius.begin(), p.radius.end());
    all.velocity.insert(all.velocity.end(), p.velocity.begin(), p.velocity.end());
    all.id.insert(all.id.end(), p.id.begin(), p.id.end());
  }
  return all;
}

void ChunkCacheReader::select_lod(int level) {
  if (level == 0) return;
  for (FrameRecord& f : manifest_.frames) {
    if (!f.regions.empty()) {
      f.chunks = region_view(f, std::vector<int>(f.regions.size(), level));
      f.regions.clear();
      continue;
    }
    for (ChunkRecord& c : f.chunks) c = lod_chunk(c, level);
  }
}

DecodedMesh ChunkCacheReader::load_frame_welded(int64_t index) const {
  const FrameRecord* f = manifest_.find_frame(index);
  if (!f)
    throw Error(Stage::input, outdir_.string() + ": frame " + std::to_string(index) +
                                  " is not in the cache");
  if (!f->complete)
    throw Error(Stage::input, outdir_.string() + ": frame " + std::to_string(index) +
                                  " is incomplete");
  std::vector<DecodedMesh> parts(f->chunks.size());
  tbb::parallel_for(size_t(0), f->chunks.size(), [&](size_t i) {
    parts[i] = read_mesh_chunk(outdir_, f->chunks[i]);
  });
  return weld_decoded_parts(parts);
}

DecodedMesh weld_decoded_parts(std::vector<DecodedMesh>& parts) {
  DecodedMesh all;
  bool normals = !parts.empty();
  size_t nv = 0, nt = 0;
  for (const DecodedMesh& p : parts) {
    normals = normals && !p.normals.empty();
    nv += p.vertex_count();
    nt += p.triangle_count();
  }
  // Attributes: those every chunk carries (same name and components), in the first chunk's
  // order; a welded vertex keeps the values of its first occurrence (like normals).
  std::vector<VertexAttribute> attrs;
  if (!parts.empty())
    for (const VertexAttribute& a : parts.front().attributes) {
      bool everywhere = true;
      for (const DecodedMesh& p : parts) {
        bool found = false;
        for (const VertexAttribute& b : p.attributes)
          found = found || (b.name == a.name && b.components == a.components);
        everywhere = everywhere && found;
      }
      if (everywhere) attrs.push_back({a.name, a.components, {}});
    }
  for (VertexAttribute& a : attrs) a.values.reserve(nv * size_t(a.components));
  if (nv >= UINT32_MAX) throw Error(Stage::input, "frame too large for 32-bit indices");
  all.positions.reserve(nv * 3);
  all.triangles.reserve(nt * 3);
  if (normals) all.normals.reserve(nv * 3);
  for (DecodedMesh& p : parts) {
    const uint32_t base = uint32_t(all.vertex_count());
    all.positions.insert(all.positions.end(), p.positions.begin(), p.positions.end());
    if (normals) all.normals.insert(all.normals.end(), p.normals.begin(), p.normals.end());
    for (uint32_t i : p.triangles) all.triangles.push_back(base + i);
    for (VertexAttribute& a : attrs)
      for (const VertexAttribute& b : p.attributes)
        if (b.name == a.name && b.components == a.components) {
          a.values.insert(a.values.end(), b.values.begin(), b.values.end());
          break;
        }
    p = DecodedMesh{};
  }
  WeldResult w = weld_by_position(all.positions, all.triangles, all.normals);
  DecodedMesh out;
  out.positions = std::move(w.positions);
  out.normals = std::move(w.normals);
  out.triangles = std::move(w.triangles);
  if (!attrs.empty()) {  // first occurrence = lowest old index of each welded group
    const size_t welded = out.vertex_count();
    std::vector<uint8_t> set(welded, 0);
    std::vector<uint32_t> first(welded, 0);
    for (size_t v = 0; v < w.remap.size(); ++v)
      if (!set[w.remap[v]]) {
        set[w.remap[v]] = 1;
        first[w.remap[v]] = uint32_t(v);
      }
    for (VertexAttribute& a : attrs) {
      const size_t c = size_t(a.components);
      std::vector<float> vals(welded * c);
      for (size_t v = 0; v < welded; ++v)
        for (size_t k = 0; k < c; ++k) vals[v * c + k] = a.values[size_t(first[v]) * c + k];
      a.values = std::move(vals);
    }
    out.attributes = std::move(attrs);
  }
  canonicalize_triangles(out.triangles);
  parts.clear();
  return out;
}

}  // namespace surfstream
