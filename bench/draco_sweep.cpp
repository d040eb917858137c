// draco_sweep — bytes against encoder CPU for Draco settings on the chunks of a real cache.
//
//   draco_sweep OUTDIR [--frame F] [--reps 5] [--order pipeline|decoded]
//               CONFIG...     CONFIG = speed[/eb[/pred[/div]]] (eb, pred: -1 = Draco's
//               choice; div: position step = dx/div on the lattice-aligned grid, default N;
//               the source cache's own grid must be finer than div's for a fair figure)
//
// Decodes every mesh chunk of the frame once, restores the pipeline's vertex order (ascending
// lattice edge, rebuilt from the decoded positions; `--order decoded` keeps Draco's), then per
// CONFIG encodes all chunks --reps times on one thread and prints bytes/triangle, the minimum
// thread CPU seconds over the repetitions, triangles/s, one decode's CPU and the largest
// position error (half a step) in units of dx. One JSON line per CONFIG; on stderr first, how many
// vertices the chunks decode to (Draco copies a vertex it splits). See bench/README.md.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numeric>
#include <string>
#include <vector>

#include "engine/pipeline/thread_cpu_clock.h"
#include "engine/quantization.h"
#include "formats/draco_chunk.h"
#include "io/chunk_cache.h"

using namespace surfstream;

namespace {

struct Config {
  std::string label;
  DracoEncoderSettings s;
  double div = kQuantizationCellDivisor;
};

Config parse_config(const std::string& text) {
  Config c;
  c.label = text;
  int v[4] = {7, -1, -1, int(kQuantizationCellDivisor)};
  size_t pos = 0;
  for (int i = 0; i < 4 && pos <= text.size(); ++i) {
    const size_t end = text.find('/', pos);
    v[i] = std::atoi(text.substr(pos, end - pos).c_str());
    if (end == std::string::npos) break;
    pos = end + 1;
  }
  c.s.speed = v[0];
  c.s.edgebreaker = v[1];
  c.s.position_prediction = v[2];
  c.div = v[3];
  return c;
}

// Vertices in ascending (k, j, i, axis) of the lattice edge they lie on, axis = the coordinate
// farthest from a lattice plane; triangles in ascending order of their smallest new index —
// close to what marching cubes hands the encoder (keys ascending, cells in order).
BrickMesh pipeline_order(const DecodedMesh& d, const Lattice& lat) {
  const size_t nv = d.positions.size() / 3;
  std::vector<std::array<int64_t, 4>> key(nv);
  for (size_t v = 0; v < nv; ++v) {
    double best = -1;
    for (int a = 0; a < 3; ++a) {
      const double u = (double(d.positions[3 * v + a]) - lat.anchor[a]) / lat.dx;
      const double off = std::fabs(u - std::round(u));
      key[v][2 - a] = int64_t(std::floor(u + 1e-3));
      if (off > best) best = off, key[v][3] = a;
    }
  }
  std::vector<uint32_t> order(nv), rank(nv);
  std::iota(order.begin(), order.end(), 0u);
  std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return key[a] < key[b]; });
  for (size_t i = 0; i < nv; ++i) rank[order[i]] = uint32_t(i);
  BrickMesh m;
  m.positions.resize(3 * nv);
  m.keys.resize(nv);
  for (size_t i = 0; i < nv; ++i) {
    for (int a = 0; a < 3; ++a) m.positions[3 * i + a] = d.positions[3 * order[i] + a];
    m.keys[i] = i << 2;  // ascending, axis bits 0 (no feature vertices)
  }
  const size_t nt = d.triangles.size() / 3;
  std::vector<std::array<uint32_t, 3>> tris(nt);
  for (size_t t = 0; t < nt; ++t) {
    std::array<uint32_t, 3> x{rank[d.triangles[3 * t]], rank[d.triangles[3 * t + 1]],
                              rank[d.triangles[3 * t + 2]]};
    while (x[0] > x[1] || x[0] > x[2]) std::rotate(x.begin(), x.begin() + 1, x.end());
    tris[t] = x;
  }
  std::sort(tris.begin(), tris.end());
  for (const auto& x : tris) m.triangles.insert(m.triangles.end(), x.begin(), x.end());
  return m;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: draco_sweep OUTDIR [--frame F] [--reps N] [--order pipeline|decoded] CONFIG...\n");
    return 2;
  }
  ChunkCacheReader reader(argv[1]);
  int64_t frame = -1;
  int reps = 5;
  bool decoded_order = false;
  std::vector<Config> configs;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--frame" && i + 1 < argc) frame = std::atoll(argv[++i]);
    else if (a == "--reps" && i + 1 < argc) reps = std::max(1, std::atoi(argv[++i]));
    else if (a == "--order" && i + 1 < argc) decoded_order = std::string(argv[++i]) == "decoded";
    else configs.push_back(parse_config(a));
  }
  const Manifest& man = reader.manifest();
  if (man.frames.empty()) { std::fprintf(stderr, "draco_sweep: no frames\n"); return 1; }
  const FrameRecord* fr = frame < 0 ? &man.frames.front() : man.find_frame(frame);
  if (!fr || !fr->quantization) { std::fprintf(stderr, "draco_sweep: frame not found\n"); return 1; }
  const Lattice& lat = man.header.lattice;
  const Quantization& q0 = *fr->quantization;
  std::vector<BrickMesh> meshes;
  size_t tris = 0, decoded_vertices = 0, manifest_vertices = 0;
  for (const ChunkRecord& c : fr->chunks) {
    const DecodedMesh d = decode_draco_chunk(reader.read_chunk_verified(c));
    decoded_vertices += d.positions.size() / 3;
    manifest_vertices += c.vertices;
    if (decoded_order) {
      BrickMesh m;
      m.positions = d.positions;
      m.triangles = d.triangles;
      m.keys.resize(d.positions.size() / 3);
      for (size_t v = 0; v < m.keys.size(); ++v) m.keys[v] = uint64_t(v) << 2;
      meshes.push_back(std::move(m));
    } else {
      meshes.push_back(pipeline_order(d, lat));
    }
    tris += meshes.back().triangle_count();
  }
  // Draco splits non-manifold vertices (a fan cut by the brick boundary) into copies.
  std::fprintf(stderr, "draco_sweep: %zu vertices decode to %zu\n", manifest_vertices,
               decoded_vertices);
  const std::array<double, 3> lo{q0.origin[0], q0.origin[1], q0.origin[2]};
  const std::array<double, 3> hi{q0.origin[0] + q0.range, q0.origin[1] + q0.range,
                                 q0.origin[2] + q0.range};
  for (const Config& c : configs) {
    Lattice scaled = lat;
    scaled.dx = lat.dx * kQuantizationCellDivisor / c.div;  // make_quantization: step dx/D
    scaled.anchor = lat.anchor;
    const Quantization q = make_quantization(scaled, lo, hi);
    double best = 1e300;
    size_t bytes = 0;
    std::vector<std::vector<uint8_t>> out(meshes.size());
    for (int r = 0; r < reps; ++r) {
      const double t0 = thread_cpu_seconds();
      bytes = 0;
      for (size_t i = 0; i < meshes.size(); ++i) {
        out[i] = encode_draco_chunk(meshes[i], q, c.s);
        bytes += out[i].size();
      }
      best = std::min(best, thread_cpu_seconds() - t0);
    }
    double dec_cpu = thread_cpu_seconds();
    for (size_t i = 0; i < meshes.size(); ++i) {
      const DecodedMesh d = decode_draco_chunk(out[i]);
      if (d.triangles.size() != meshes[i].triangles.size()) {
        std::fprintf(stderr, "draco_sweep: %s: triangle count changed\n", c.label.c_str());
        return 1;
      }
    }
    dec_cpu = thread_cpu_seconds() - dec_cpu;
    const double max_err = 0.5 * q.step / lat.dx;  // half a step, by construction
    std::printf(
        "{\"config\":\"%s\",\"speed\":%d,\"edgebreaker\":%d,\"prediction\":%d,\"step_dx\":%.6g,"
        "\"bits\":%d,\"chunks\":%zu,\"triangles\":%zu,\"bytes\":%zu,\"bytes_per_triangle\":%.4f,"
        "\"encode_cpu_s\":%.4f,\"mtri_per_s\":%.3f,\"decode_cpu_s\":%.4f,\"max_error_dx\":%.6g}\n",
        c.label.c_str(), c.s.speed, c.s.edgebreaker, c.s.position_prediction, q.step / lat.dx,
        q.bits, meshes.size(), tris, bytes, double(bytes) / double(tris), best,
        double(tris) / best / 1e6, dec_cpu, max_err);
    std::fflush(stdout);
  }
  return 0;
}
