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

/// An open edge of a chunk (used by exactly one of its non-degenerate triangles), keyed by
/// its endpoints' decoded positions sorted so (a,b) == (b,a), with each endpoint's hash of
/// its attribute values and normal (0 when the chunk has neither) and the chunk's index in
/// the frame. 48 bytes; a frame holds ∝ its seam length of them.
struct OpenEdge {
  PosKey a, b;
  uint64_t ha = 0, hb = 0;
  uint32_t chunk = 0;
  bool same_edge(const OpenEdge& o) const { return a == o.a && b == o.b; }
  bool operator<(const OpenEdge& o) const {
    if (a != o.a) return a < o.a;
    if (b != o.b) return b < o.b;
    return chunk < o.chunk;
  }
};

struct ChunkScan {
  bool decoded = false;  ///< decoded with a usable grid: open edges are valid for seam checks
  std::vector<OpenEdge> open;  ///< sorted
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

/// `level`: the record is that level of detail of its brick (lod_chunk); `extent` > 1: of the
/// merged region rec.brick of extent³ bricks (region_view).
ChunkScan scan_chunk(const FrameContext& ctx, const ChunkRecord& rec, int level = 0,
                     int extent = 1) {
  ChunkScan s;
  auto fault = [&](std::string what) { s.faults.push_back({rec.file, std::move(what)}); };
  const FrameRecord& f = *ctx.frame;

  const std::string name = extent > 1 ? region_file_name(f.index, rec.brick, level)
                           : level     ? lod_file_name(f.index, rec.brick, level)
                                       : chunk_file_name(f.index, rec.brick);
  if (rec.file != name)
    fault(std::string(extent > 1 ? "name: region " : "name: brick ") + brick_str(rec.brick) + " of frame " + std::to_string(f.index) +
          (level ? " level " + std::to_string(level) : std::string()) + " should be stored as " +
          name);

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
  const int64_t B = int64_t(ctx.brick_cells) * extent;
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
  // Open edges: every frame's surface is closed and a chunk holds the triangles of its
  // brick's cells, so the chunk is open exactly along its seams. Edges are keyed by decoded
  // positions (Edgebreaker may split vertices; equal positions are one point); a triangle with
  // two equal positions is degenerate and skipped (its neighbours' edges then pair up).
  {
    struct Use {
      PosKey a, b;
      uint64_t ha, hb;
      bool operator<(const Use& o) const { return a != o.a ? a < o.a : b < o.b; }
    };
    std::vector<Use> uses;
    const size_t nt = m.triangle_count();
    uses.reserve(3 * nt);
    std::vector<uint64_t> hash(nv);
    std::vector<PosKey> key(nv);
    for (size_t v = 0; v < nv; ++v) {
      hash[v] = attr_hash(v);
      key[v] = pos_key(&m.positions[3 * v]);
    }
    size_t bad_index = 0;
    for (size_t t = 0; t < nt; ++t) {
      const uint32_t* tv = &m.triangles[3 * t];
      if (tv[0] >= nv || tv[1] >= nv || tv[2] >= nv) {
        ++bad_index;
        continue;
      }
      if (key[tv[0]] == key[tv[1]] || key[tv[1]] == key[tv[2]] || key[tv[0]] == key[tv[2]])
        continue;
      for (int e = 0; e < 3; ++e) {
        uint32_t i = tv[e], j = tv[(e + 1) % 3];
        if (key[j] < key[i]) std::swap(i, j);
        uses.push_back({key[i], key[j], hash[i], hash[j]});
      }
    }
    if (bad_index) fault("decode: " + std::to_string(bad_index) + " triangles index no vertex");
    std::sort(uses.begin(), uses.end());
    size_t non_manifold = 0;
    for (size_t i = 0; i < uses.size();) {
      size_t j = i + 1;
      while (j < uses.size() && uses[j].a == uses[i].a && uses[j].b == uses[i].b) ++j;
      if (j - i == 1)
        s.open.push_back({uses[i].a, uses[i].b, uses[i].ha, uses[i].hb, 0});
      else if (j - i > 2)
        ++non_manifold;
      i = j;
    }
    if (non_manifold)
      fault("topology: " + std::to_string(non_manifold) +
            " edges are used by more than two triangles of this chunk");
  }
  s.decoded = true;
  return s;
}

bool is_chunk_name(const std::string& s) {
  return s.size() > 6 && (s.rfind("b_", 0) == 0 || s.rfind("p_", 0) == 0 || s.rfind("r_", 0) == 0) &&
         s.ends_with(".drc");
}

/// A spray point chunk: name, size, hash, decoding, count, every point finite, in the record's
/// bbox (± one step) and in its owner brick's cells (± one step).
void check_points(const FrameContext& ctx, const ChunkRecord& rec, VerifyReport& rep) {
  auto fault = [&](std::string what) { rep.faults.push_back({rec.file, std::move(what)}); };
  const FrameRecord& f = *ctx.frame;
  if (rec.file != point_file_name(f.index, rec.brick))
    fault("name: points of brick " + brick_str(rec.brick) + " should be stored as " +
          point_file_name(f.index, rec.brick));
  const fs::path p = *ctx.outdir / rec.file;
  std::error_code ec;
  if (!fs::is_regular_file(p, ec)) {
    if (f.complete) fault("missing: point chunk not found (frame is marked complete)");
    return;
  }
  std::vector<uint8_t> bytes;
  std::string err;
  if (!read_file(p, bytes, err)) return fault("missing: cannot read: " + err);
  if (bytes.size() != rec.bytes)
    return fault("size: " + std::to_string(bytes.size()) + " bytes, manifest says " +
                 std::to_string(rec.bytes));
  const uint64_t h = XXH64(bytes.data(), bytes.size(), 0);
  if (h != rec.xxh64) return fault("checksum: xxh64 " + hex16(h) + ", manifest says " + hex16(rec.xxh64));
  PointSet pts;
  try {
    pts = decode_draco_points(bytes);
  } catch (const std::exception& e) {
    return fault(std::string("decode: ") + e.what());
  }
  if (pts.size() != rec.vertices)
    fault("count: " + std::to_string(pts.size()) + " points decoded, manifest says " +
          std::to_string(rec.vertices));
  const double step = f.quantization ? double(f.quantization->step) : 0.0;
  const Lattice& lat = *ctx.lattice;
  const int64_t B = ctx.brick_cells;
  size_t bad = 0;
  for (size_t v = 0; v < pts.size(); ++v)
    for (int a = 0; a < 3; ++a) {
      const double x = pts.positions[3 * v + a];
      if (!(x >= rec.bbox[0][a] - step && x <= rec.bbox[1][a] + step &&
            x >= lat.world(a, rec.brick[a] * B) - step &&
            x <= lat.world(a, (rec.brick[a] + 1) * B) + step)) {
        ++bad;
        break;
      }
    }
  if (bad)
    fault("bbox: " + std::to_string(bad) + " points outside the manifest bbox or their brick");
}

/// `levels` (null: every chunk at level 0) gives each chunk's level of detail: f's records
/// are then those levels (lod_chunk) and its point chunks are not checked again; `extents`
/// (null: all 1) each record's bricks per axis (merged regions, region_view).
void check_frame(const fs::path& outdir, const Manifest& man, const FrameRecord& f,
                 tbb::task_arena& arena, VerifyReport& rep, const std::vector<int>* levels = nullptr,
                 const std::vector<int>* extents = nullptr) {
  auto extent = [&](size_t i) { return extents ? (*extents)[i] : 1; };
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
                          scans[i] = scan_chunk(ctx, f.chunks[i], levels ? (*levels)[i] : 0, extent(i));
                        } catch (const std::exception& e) {  // e.g. out of memory
                          scans[i] = ChunkScan{};
                          scans[i].faults.push_back(
                              {f.chunks[i].file, std::string("decode: ") + e.what()});
                        }
                      },
                      tbb::simple_partitioner());
  });
  if (levels) {
    for (int l : *levels) rep.lod_chunks += l > 0;
  } else {
    rep.chunks += f.chunks.size();
    for (const ChunkRecord& pr : f.points) check_points(ctx, pr, rep);
    rep.point_chunks += f.points.size();
    for (const ChunkRecord& pr : f.points) rep.points += pr.vertices;
  }

  std::map<std::pair<Index3, int>, size_t> by_brick;
  for (size_t i = 0; i < f.chunks.size(); ++i) {
    auto [it, fresh] = by_brick.emplace(std::make_pair(f.chunks[i].brick, extent(i)), i);
    if (!fresh)
      scans[i].faults.push_back({f.chunks[i].file, "name: brick " + brick_str(f.chunks[i].brick) +
                                                       " is listed twice in frame " +
                                                       std::to_string(f.index)});
  }
  const std::set<Index3> empty(f.empty_bricks.begin(), f.empty_bricks.end());

  // Seams by open edges: every open edge of a decoded chunk must be an open edge of exactly one
  // other chunk of the frame (any neighbour, diagonal ones included), with bit-identical
  // attribute/normal hashes at both endpoints. An edge found once is a crack (this also covers
  // a chunk with geometry toward a brick the manifest lists as empty, or a chunk missing from
  // the manifest), unless it lies within one cell of an undecoded chunk's brick (that chunk's
  // own fault says why) or the frame is incomplete (chunks not yet listed); in 3+ chunks a
  // fault. Independent of face planes, so smoothed seams (vertices off the plane, owned
  // vertices on it) are checked like unsmoothed ones.
  std::vector<OpenEdge> edges;
  {
    size_t total = 0;
    for (const ChunkScan& s : scans) total += s.open.size();
    edges.reserve(total);
    for (size_t i = 0; i < scans.size(); ++i) {
      for (OpenEdge e : scans[i].open) {
        e.chunk = uint32_t(i);
        edges.push_back(e);
      }
      scans[i].open = {};
    }
  }
  std::sort(edges.begin(), edges.end());
  // Owned cell boxes (widened by one cell and one step) of listed chunks that did not decode.
  std::vector<std::array<double, 6>> excused;
  {
    const Lattice& lat = man.header.lattice;
    const int64_t B = man.header.brick_cells;
    const double step = f.quantization ? double(f.quantization->step) : 0.0;
    for (size_t i = 0; i < f.chunks.size(); ++i) {
      if (scans[i].decoded) continue;
      std::array<double, 6> box;
      const int64_t E = B * extent(i);
      for (int a = 0; a < 3; ++a) {
        box[a] = lat.world(a, f.chunks[i].brick[a] * E - 1) - step;
        box[3 + a] = lat.world(a, (f.chunks[i].brick[a] + 1) * E + 1) + step;
      }
      excused.push_back(box);
    }
  }
  auto near_undecoded = [&](const OpenEdge& e) {
    for (const auto& box : excused) {
      bool in = true;
      for (const PosKey* k : {&e.a, &e.b})
        for (int a = 0; a < 3; ++a) {
          float x;
          std::memcpy(&x, &(*k)[a], 4);
          if (!(double(x) >= box[a] && double(x) <= box[3 + a])) in = false;
        }
      if (in) return true;
    }
    return false;
  };
  std::vector<size_t> cracks(f.chunks.size(), 0), crowded(f.chunks.size(), 0);
  struct PairCount {
    uint32_t lo, hi;
    size_t differ;
  };
  std::vector<PairCount> pairs;  // one per matched edge, merged below
  std::vector<PosKey> shared;    // endpoints of matched edges
  for (size_t i = 0; i < edges.size();) {
    size_t j = i + 1;
    while (j < edges.size() && edges[j].same_edge(edges[i])) ++j;
    const size_t n = j - i;
    if (n == 1) {
      if (f.complete && !near_undecoded(edges[i])) ++cracks[edges[i].chunk];
    } else if (n > 2) {
      for (size_t k = i; k < j; ++k) ++crowded[edges[k].chunk];
    } else {
      const OpenEdge &x = edges[i], &y = edges[i + 1];
      pairs.push_back({x.chunk, y.chunk, size_t(x.ha != y.ha) + size_t(x.hb != y.hb)});
      shared.push_back(x.a);
      shared.push_back(x.b);
    }
    i = j;
  }
  edges = {};
  std::sort(pairs.begin(), pairs.end(), [](const PairCount& x, const PairCount& y) {
    return x.lo != y.lo ? x.lo < y.lo : x.hi < y.hi;
  });
  {
    size_t w = 0;
    for (size_t r = 0; r < pairs.size(); ++r) {
      if (w > 0 && pairs[w - 1].lo == pairs[r].lo && pairs[w - 1].hi == pairs[r].hi)
        pairs[w - 1].differ += pairs[r].differ;
      else
        pairs[w++] = pairs[r];
    }
    pairs.resize(w);
  }
  std::sort(shared.begin(), shared.end());
  rep.seams_checked += pairs.size();
  rep.shared_vertices += size_t(std::unique(shared.begin(), shared.end()) - shared.begin());
  shared = {};

  size_t next_pair = 0;
  for (size_t i = 0; i < f.chunks.size(); ++i) {
    for (VerifyFault& x : scans[i].faults) rep.faults.push_back(std::move(x));
    const ChunkRecord& c = f.chunks[i];
    if (extent(i) == 1 && empty.count(c.brick))
      rep.faults.push_back({c.file, "name: brick " + brick_str(c.brick) +
                                        " is also listed as empty"});
    if (cracks[i])
      rep.faults.push_back({c.file, "seam: " + std::to_string(cracks[i]) +
                                        " open edges of this chunk match no other chunk"});
    if (crowded[i])
      rep.faults.push_back({c.file, "seam: " + std::to_string(crowded[i]) +
                                        " open edges of this chunk are open edges of two or "
                                        "more other chunks"});
    for (; next_pair < pairs.size() && pairs[next_pair].lo == i; ++next_pair)
      if (pairs[next_pair].differ)
        rep.faults.push_back(
            {c.file, "seam: " + std::to_string(pairs[next_pair].differ) +
                         " shared open-edge endpoints with " + f.chunks[pairs[next_pair].hi].file +
                         " decode to different attribute values or normals"});
  }
}

/// Levels of detail: every chunk of the frame has the same number of levels, each inside its
/// level 0's bbox; then each level is checked as a frame of its own (seams closed at every
/// level), and one mix (brick (i,j,k) at level (i+j+k+L) mod (N+1), so face neighbours differ)
/// per level L checks that levels of neighbouring bricks weld too.
void check_lod(const fs::path& outdir, const Manifest& man, const FrameRecord& f,
               tbb::task_arena& arena, VerifyReport& rep) {
  size_t most = 0;
  for (const ChunkRecord& c : f.chunks) most = std::max(most, c.lod.size());
  if (most == 0) return;
  const int n = frame_lod_levels(f);
  for (const ChunkRecord& c : f.chunks) {
    if (c.lod.size() != most)
      rep.faults.push_back({c.file, "lod: " + std::to_string(c.lod.size()) +
                                        " levels of detail, other chunks of the frame have " +
                                        std::to_string(most)});
    for (const LodRecord& l : c.lod)
      for (int a = 0; a < 3; ++a)
        if (!(l.bbox[0][a] >= c.bbox[0][a] && l.bbox[1][a] <= c.bbox[1][a])) {
          rep.faults.push_back({l.file, "lod: bbox outside level 0's"});
          break;
        }
  }
  for (int mix = 0; mix < 2; ++mix)
    for (int level = 1; level <= n; ++level) {
      FrameRecord view = f;
      std::vector<int> levels(f.chunks.size());
      for (size_t i = 0; i < f.chunks.size(); ++i) {
        const Index3& b = f.chunks[i].brick;
        levels[i] = mix ? int((((b[0] + b[1] + b[2] + level) % (n + 1)) + n + 1) % (n + 1)) : level;
        view.chunks[i] = lod_chunk(f.chunks[i], levels[i]);
      }
      check_frame(outdir, man, view, arena, rep, &levels);
    }
}

/// Merged regions (--lod-region): every region has as many levels as the others, lies inside
/// its bricks' level-0 boxes and holds at least one chunk, every chunk's region is listed; then
/// as check_lod with regions for bricks: each level as a frame of its own, and one mix per
/// level (region (i,j,k) at level (i+j+k+L) mod (N+1), level 0 = its bricks' chunks).
void check_regions(const fs::path& outdir, const Manifest& man, const FrameRecord& f,
                   tbb::task_arena& arena, VerifyReport& rep) {
  if (f.regions.empty()) return;
  const int R = f.regions.front().bricks;
  size_t most = 0;
  for (const RegionRecord& r : f.regions) most = std::max(most, r.lod.size());
  std::map<Index3, BBox> boxes;  // union of the region's level-0 boxes
  for (const ChunkRecord& c : f.chunks) {
    auto [it, fresh] = boxes.emplace(region_of(c.brick, R), c.bbox);
    for (int a = 0; a < 3 && !fresh; ++a) {
      it->second[0][a] = std::min(it->second[0][a], c.bbox[0][a]);
      it->second[1][a] = std::max(it->second[1][a], c.bbox[1][a]);
    }
  }
  std::set<Index3> listed;
  for (const RegionRecord& r : f.regions) {
    listed.insert(r.region);
    const std::string where = "region " + brick_str(r.region) + " of frame " + std::to_string(f.index);
    if (r.lod.size() != most)
      rep.faults.push_back({where, "lod: " + std::to_string(r.lod.size()) +
                                       " levels of detail, other regions of the frame have " +
                                       std::to_string(most)});
    auto it = boxes.find(r.region);
    if (it == boxes.end()) {
      rep.faults.push_back({where, "lod: region holds no mesh chunk"});
      continue;
    }
    // Region levels are made of decoded level-0 positions; level-0 boxes are of the encoder's
    // input: one quantization step apart at most.
    const double step = f.quantization ? double(f.quantization->step) : 0.0;
    for (const LodRecord& l : r.lod)
      for (int a = 0; a < 3; ++a)
        if (!(l.bbox[0][a] >= it->second[0][a] - step && l.bbox[1][a] <= it->second[1][a] + step)) {
          rep.faults.push_back({l.file, "lod: bbox outside its bricks' level 0"});
          break;
        }
  }
  for (const auto& [region, box] : boxes)
    if (!listed.count(region))
      rep.faults.push_back({"region " + brick_str(region) + " of frame " + std::to_string(f.index),
                            "lod: mesh chunks in a region the frame does not list"});
  const int n = frame_lod_levels(f);
  for (int mix = 0; mix < 2; ++mix)
    for (int level = 1; level <= n; ++level) {
      std::vector<int> region_levels(f.regions.size());
      for (size_t i = 0; i < f.regions.size(); ++i) {
        const Index3& b = f.regions[i].region;
        region_levels[i] =
            mix ? int((((b[0] + b[1] + b[2] + level) % (n + 1)) + n + 1) % (n + 1)) : level;
      }
      FrameRecord view = f;
      std::vector<int> extents;
      view.chunks = region_view(f, region_levels, &extents);
      std::map<Index3, int> level_of;  // region -> its level in this view (the last listed)
      for (size_t r = 0; r < f.regions.size(); ++r) level_of[f.regions[r].region] = region_levels[r];
      std::vector<int> levels(view.chunks.size(), 0);
      for (size_t i = 0; i < view.chunks.size(); ++i)
        if (extents[i] > 1) levels[i] = level_of.at(view.chunks[i].brick);
      check_frame(outdir, man, view, arena, rep, &levels, &extents);
    }
}

void check_orphans(const fs::path& outdir, const Manifest& man, VerifyReport& rep) {
  std::set<std::string> listed;
  for (const FrameRecord& f : man.frames)
    for_each_frame_file(f, [&](const std::string& file) { listed.insert(file); });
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
    check_lod(outdir, man, f, arena, rep);
    check_regions(outdir, man, f, arena, rep);
  }
  check_orphans(outdir, man, rep);
  return rep;
}

}  // namespace surfstream
