#include "io/verify.h"

#include <xxhash.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <optional>
#include <set>

#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include "formats/draco_chunk.h"
#include "io/chunk_cache.h"
#include "io/manifest.h"

namespace surfstream {

namespace fs = std::filesystem;

namespace {

/// A decoded position as its three float bit patterns (−0 folded onto +0): exact identity.
using PosKey = std::array<uint32_t, 3>;

PosKey pos_key(const float* p) {
  PosKey k;
  for (int a = 0; a < 3; ++a) {
    const float v = p[a] == 0.f ? 0.f : p[a];
    std::memcpy(&k[a], &v, 4);
  }
  return k;
}

/// An on-face vertex: its position and a hash of its attribute values' bit patterns (0 when
/// the chunk has no attributes), sorted by (position, hash).
struct FaceVertex {
  PosKey p;
  uint64_t attrs = 0;
  bool operator<(const FaceVertex& o) const { return p != o.p ? p < o.p : attrs < o.attrs; }
  bool operator==(const FaceVertex&) const = default;
};

/// Faces of a brick: 2·axis + side (side 0: the plane at cell b·B, side 1: at (b+1)·B).
struct ChunkScan {
  bool decoded = false;  ///< decoded with a usable grid: faces are valid for seam checks
  std::array<std::vector<FaceVertex>, 6> faces;
  std::vector<VerifyFault> faults;
};

std::string num(double v) {
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.9g", v);
  return buf;
}

std::string vec3(double x, double y, double z) {
  return "(" + num(x) + ", " + num(y) + ", " + num(z) + ")";
}

std::string brick_str(const Index3& b) {
  return "(" + std::to_string(b[0]) + "," + std::to_string(b[1]) + "," + std::to_string(b[2]) +
         ")";
}

/// The float a vertex lying on lattice plane `cell` of axis a decodes to: the encoder's input
/// is float(anchor + cell·Δx) (marching cubes), quantized and dequantized exactly as Draco 1.5.5
/// does (AttributeQuantizationTransform: q = floor((v − origin)·(maxq/range) + 0.5) in float,
/// value = float(q)·(range/maxq) + origin).
float decoded_plane(const Quantization& q, const Lattice& lat, int a, int64_t cell) {
  const float w = float(lat.world(a, cell));
  const float maxq = float(uint32_t((uint64_t(1) << q.bits) - 1));
  const float inv_delta = maxq / q.range;
  const float delta = q.range / maxq;
  float v = w - q.origin[a];
  v *= inv_delta;
  const int32_t qi = int32_t(std::floor(v + 0.5f));
  return float(qi) * delta + q.origin[a];
}

bool read_file(const fs::path& p, std::vector<uint8_t>& out, std::string& err) {
  std::ifstream in(p, std::ios::binary | std::ios::ate);
  if (!in) {
    err = std::strerror(errno);
    return false;
  }
  const std::streamoff size = in.tellg();
  if (size < 0) {
    err = "cannot determine size";
    return false;
  }
  out.resize(size_t(size));
  in.seekg(0);
  in.read(reinterpret_cast<char*>(out.data()), size);
  if (!in) {
    err = "read failed";
    return false;
  }
  return true;
}

struct FrameContext {
  const fs::path* outdir;
  const Lattice* lattice;
  int brick_cells;
  const FrameRecord* frame;
};

ChunkScan scan_chunk(const FrameContext& ctx, const ChunkRecord& rec) {
  ChunkScan s;
  auto fault = [&](std::string what) { s.faults.push_back({rec.file, std::move(what)}); };
  const FrameRecord& f = *ctx.frame;

  if (rec.file != chunk_file_name(f.index, rec.brick))
    fault("name: brick " + brick_str(rec.brick) + " of frame " + std::to_string(f.index) +
          " should be stored as " + chunk_file_name(f.index, rec.brick));

  const fs::path p = *ctx.outdir / rec.file;
  std::error_code ec;
  const fs::file_status st = fs::status(p, ec);
  if (!fs::exists(st)) {
    if (f.complete) fault("missing: chunk file not found (frame is marked complete)");
    return s;
  }
  if (!fs::is_regular_file(st)) {
    fault("missing: not a regular file");
    return s;
  }
  std::vector<uint8_t> bytes;
  std::string err;
  if (!read_file(p, bytes, err)) {
    fault("missing: cannot read: " + err);
    return s;
  }
  if (bytes.size() != rec.bytes) {
    fault("size: " + std::to_string(bytes.size()) + " bytes, manifest says " +
          std::to_string(rec.bytes));
    return s;
  }
  const uint64_t h = XXH64(bytes.data(), bytes.size(), 0);
  if (h != rec.xxh64) {
    fault("checksum: xxh64 " + hex16(h) + ", manifest says " + hex16(rec.xxh64));
    return s;
  }
  DecodedMesh m;
  try {
    m = decode_draco_chunk(bytes);
  } catch (const std::exception& e) {
    fault(std::string("decode: ") + e.what());
    return s;
  }
  bytes = {};

  if (m.vertex_count() != rec.vertices)
    fault("count: " + std::to_string(m.vertex_count()) + " vertices decoded, manifest says " +
          std::to_string(rec.vertices));
  if (m.triangle_count() != rec.triangles)
    fault("count: " + std::to_string(m.triangle_count()) + " triangles decoded, manifest says " +
          std::to_string(rec.triangles));

  // Bounds: the record's bbox (of the encoder's input) widened by one quantization step, and
  // the owned cell box widened by one cell (plus a step for the quantization).
  const std::optional<Quantization>& q = f.quantization;
  const double step = q ? double(q->step) : 0.0;
  const Lattice& lat = *ctx.lattice;
  const int64_t B = ctx.brick_cells;
  std::array<double, 3> own_lo, own_hi;
  for (int a = 0; a < 3; ++a) {
    own_lo[a] = lat.world(a, rec.brick[a] * B - 1) - step;
    own_hi[a] = lat.world(a, (rec.brick[a] + 1) * B + 1) + step;
  }
  size_t bad_bbox = 0, bad_own = 0, bad_finite = 0;
  size_t first_bbox = 0, first_own = 0;
  const size_t nv = m.vertex_count();
  for (size_t v = 0; v < nv; ++v) {
    const float* pv = &m.positions[3 * v];
    bool finite = true, in_bbox = true, in_own = true;
    for (int a = 0; a < 3; ++a) {
      const double x = pv[a];
      if (!std::isfinite(x)) finite = false;
      if (!(x >= rec.bbox[0][a] - step && x <= rec.bbox[1][a] + step)) in_bbox = false;
      if (!(x >= own_lo[a] && x <= own_hi[a])) in_own = false;
    }
    if (!finite) ++bad_finite;
    if (!in_bbox && bad_bbox++ == 0) first_bbox = v;
    if (!in_own && bad_own++ == 0) first_own = v;
  }
  auto at = [&](size_t v) {
    return vec3(m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]);
  };
  if (bad_finite) fault("decode: " + std::to_string(bad_finite) + " non-finite positions");
  if (bad_bbox)
    fault("bbox: " + std::to_string(bad_bbox) + " vertices outside the manifest bbox " +
          vec3(rec.bbox[0][0], rec.bbox[0][1], rec.bbox[0][2]) + ".." +
          vec3(rec.bbox[1][0], rec.bbox[1][1], rec.bbox[1][2]) + " (first " + at(first_bbox) +
          ")");
  if (bad_own)
    fault("owned box: " + std::to_string(bad_own) + " vertices outside brick " +
          brick_str(rec.brick) + "'s cells widened by one cell " +
          vec3(own_lo[0], own_lo[1], own_lo[2]) + ".." + vec3(own_hi[0], own_hi[1], own_hi[2]) +
          " (first " + at(first_own) + ")");

  // Attributes: exactly the frame's recorded ones, each value inside its quantization range.
  {
    std::string have, want;
    for (const VertexAttribute& a : m.attributes)
      have += (have.empty() ? "" : ",") + a.name + "/" + std::to_string(a.components);
    for (const AttributeQuantization& a : f.attributes)
      want += (want.empty() ? "" : ",") + a.name + "/" + std::to_string(a.components);
    if (have != want)
      fault("attributes: chunk has [" + have + "], manifest says [" + want + "]");
    else
      for (size_t k = 0; k < m.attributes.size(); ++k) {
        const VertexAttribute& a = m.attributes[k];
        const AttributeQuantization& aq = f.attributes[k];
        const double tol = double(aq.step());
        size_t bad = 0;
        for (size_t i = 0; i < a.values.size(); ++i) {
          const double x = a.values[i], o = aq.origin[i % size_t(a.components)];
          if (!(x >= o - tol && x <= o + double(aq.range) + tol)) ++bad;
        }
        if (a.values.size() != nv * size_t(a.components))
          fault("attributes: '" + a.name + "' has the wrong number of values");
        else if (bad)
          fault("attributes: " + std::to_string(bad) + " values of '" + a.name +
                "' outside the manifest's range");
      }
  }
  const bool attrs_ok = [&] {
    for (const VertexAttribute& a : m.attributes)
      if (a.values.size() != nv * size_t(a.components)) return false;
    return true;
  }();
  // Normals take part in the seam check like attributes (identical input normals decode to
  // identical floats: every chunk uses the same octahedral quantization).
  const bool with_normals = m.normals.size() == 3 * nv && nv > 0;
  auto attr_hash = [&](size_t v) -> uint64_t {
    if ((m.attributes.empty() || !attrs_ok) && !with_normals) return 0;
    XXH64_state_t* st = XXH64_createState();
    XXH64_reset(st, 0);
    if (attrs_ok)
      for (const VertexAttribute& a : m.attributes)
        XXH64_update(st, &a.values[v * size_t(a.components)],
                     sizeof(float) * size_t(a.components));
    if (with_normals) {
      float nrm[3];
      for (int a = 0; a < 3; ++a) nrm[a] = m.normals[3 * v + a] == 0.f ? 0.f : m.normals[3 * v + a];
      XXH64_update(st, nrm, sizeof(nrm));
    }
    const uint64_t h = XXH64_digest(st);
    XXH64_freeState(st);
    return h;
  };

  if (!q) return s;  // reported once per frame
  std::array<float, 6> plane;
  for (int a = 0; a < 3; ++a) {
    plane[2 * a] = decoded_plane(*q, lat, a, rec.brick[a] * B);
    plane[2 * a + 1] = decoded_plane(*q, lat, a, (rec.brick[a] + 1) * B);
  }
  for (size_t v = 0; v < nv; ++v) {
    const float* pv = &m.positions[3 * v];
    for (int a = 0; a < 3; ++a) {
      if (pv[a] == plane[2 * a]) s.faces[2 * a].push_back({pos_key(pv), attr_hash(v)});
      if (pv[a] == plane[2 * a + 1]) s.faces[2 * a + 1].push_back({pos_key(pv), attr_hash(v)});
    }
  }
  for (auto& face : s.faces) std::sort(face.begin(), face.end());
  s.decoded = true;
  return s;
}

/// Size of the multiset intersection of two sorted vectors, comparing positions only
/// (positions_only) or positions and attribute values.
size_t common_count(const std::vector<FaceVertex>& a, const std::vector<FaceVertex>& b,
                    bool positions_only) {
  auto less = [&](const FaceVertex& x, const FaceVertex& y) {
    return positions_only ? x.p < y.p : x < y;
  };
  size_t n = 0, i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (less(a[i], b[j])) ++i;
    else if (less(b[j], a[i])) ++j;
    else {
      ++n;
      ++i;
      ++j;
    }
  }
  return n;
}

bool is_chunk_name(const std::string& s) {
  return s.size() > 6 && s.rfind("b_", 0) == 0 && s.ends_with(".drc");
}

constexpr const char* kAxis = "xyz";

void check_frame(const fs::path& outdir, const Manifest& man, const FrameRecord& f,
                 tbb::task_arena& arena, VerifyReport& rep) {
  const std::string frame_dir = fs::path(chunk_file_name(f.index, {0, 0, 0})).parent_path().generic_string();
  if (!f.chunks.empty() && !f.quantization)
    rep.faults.push_back({frame_dir, "frame: " + std::to_string(f.index) +
                                         " has chunks but no quantization grid; seams not checked"});

  FrameContext ctx{&outdir, &man.header.lattice, man.header.brick_cells, &f};
  std::vector<ChunkScan> scans(f.chunks.size());
  arena.execute([&] {
    tbb::parallel_for(size_t(0), f.chunks.size(),
                      [&](size_t i) {
                        try {
                          scans[i] = scan_chunk(ctx, f.chunks[i]);
                        } catch (const std::exception& e) {  // e.g. out of memory
                          scans[i] = ChunkScan{};
                          scans[i].faults.push_back(
                              {f.chunks[i].file, std::string("decode: ") + e.what()});
                        }
                      },
                      tbb::simple_partitioner());
  });
  rep.chunks += f.chunks.size();

  std::map<Index3, size_t> by_brick;
  for (size_t i = 0; i < f.chunks.size(); ++i) {
    auto [it, fresh] = by_brick.emplace(f.chunks[i].brick, i);
    if (!fresh)
      scans[i].faults.push_back({f.chunks[i].file, "name: brick " + brick_str(f.chunks[i].brick) +
                                                       " is listed twice in frame " +
                                                       std::to_string(f.index)});
  }
  const std::set<Index3> empty(f.empty_bricks.begin(), f.empty_bricks.end());

  for (size_t i = 0; i < f.chunks.size(); ++i) {
    for (VerifyFault& x : scans[i].faults) rep.faults.push_back(std::move(x));
    const ChunkScan& s = scans[i];
    const ChunkRecord& c = f.chunks[i];
    if (empty.count(c.brick))
      rep.faults.push_back({c.file, "name: brick " + brick_str(c.brick) +
                                        " is also listed as empty"});
    if (!s.decoded) continue;
    for (int a = 0; a < 3; ++a) {
      for (int side = 0; side < 2; ++side) {
        Index3 n = c.brick;
        n[a] += side ? 1 : -1;
        const std::vector<FaceVertex>& mine = s.faces[2 * a + side];
        auto it = by_brick.find(n);
        if (it != by_brick.end()) {
          if (side == 0) continue;  // each pair once, from its lower brick
          const ChunkScan& o = scans[it->second];
          if (!o.decoded) continue;  // that chunk's own fault says why
          const std::vector<FaceVertex>& theirs = o.faces[2 * a];
          const size_t common = common_count(mine, theirs, true);
          const size_t same_attrs = common_count(mine, theirs, false);
          ++rep.seams_checked;
          rep.shared_vertices += common;
          const size_t unmatched = mine.size() + theirs.size() - 2 * common;
          if (unmatched)
            rep.faults.push_back(
                {c.file, "seam: " + std::to_string(unmatched) + " unmatched vertices on the " +
                             kAxis[a] + " face shared with " + f.chunks[it->second].file +
                             " (this chunk has " + std::to_string(mine.size()) +
                             " on the face, that one " + std::to_string(theirs.size()) + ", " +
                             std::to_string(common) + " in common)"});
          else if (same_attrs != common)
            rep.faults.push_back(
                {c.file, "seam: " + std::to_string(common - same_attrs) +
                             " shared vertices on the " + kAxis[a] + " face with " +
                             f.chunks[it->second].file +
                             " decode to different attribute values or normals"});
        } else if (!mine.empty() && empty.count(n)) {
          rep.faults.push_back(
              {c.file, "seam: " + std::to_string(mine.size()) + " vertices on the " +
                           std::string(side ? "+" : "-") + kAxis[a] + " face toward brick " +
                           brick_str(n) + ", which the manifest lists as empty"});
        }
      }
    }
  }
}

void check_orphans(const fs::path& outdir, const Manifest& man, VerifyReport& rep) {
  std::set<std::string> listed;
  for (const FrameRecord& f : man.frames)
    for (const ChunkRecord& c : f.chunks) listed.insert(c.file);
  std::vector<std::string> orphans;
  std::error_code ec;
  const fs::path frames = outdir / "frames";
  if (!fs::is_directory(frames, ec)) return;
  for (const auto& d : fs::directory_iterator(frames, ec)) {
    std::error_code ec2;
    if (!d.is_directory(ec2)) continue;
    const std::string dn = d.path().filename().string();
    for (const auto& e : fs::directory_iterator(d.path(), ec2)) {
      std::error_code ec3;
      const std::string fn = e.path().filename().string();
      if (!is_chunk_name(fn) || !e.is_regular_file(ec3)) continue;
      const std::string rel = "frames/" + dn + "/" + fn;
      if (!listed.count(rel)) orphans.push_back(rel);
    }
  }
  std::sort(orphans.begin(), orphans.end());
  for (std::string& o : orphans)
    rep.faults.push_back({std::move(o), "orphan: chunk file listed by no frame of the manifest"});
}

}  // namespace

VerifyReport verify_cache(const fs::path& outdir, int threads_hint) {
  VerifyReport rep;
  ChunkCacheReader reader;
  try {
    reader.open(outdir);
  } catch (const std::exception& e) {
    rep.faults.push_back({kManifestFileName, std::string("manifest: ") + e.what()});
    return rep;
  }
  const Manifest& man = reader.manifest();
  tbb::task_arena arena(threads_hint > 0 ? threads_hint : tbb::task_arena::automatic);
  for (const FrameRecord& f : man.frames) {
    ++rep.frames;
    check_frame(outdir, man, f, arena, rep);
  }
  check_orphans(outdir, man, rep);
  return rep;
}

}  // namespace surfstream
