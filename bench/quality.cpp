// quality — accuracy of a reconstructed frame against the analytic surface of the scene it came
// from: vertex distance (signed mean, RMS, spread, max) in units of r, volume error, normal
// deviation in degrees, plus topology (closedness, components, Euler characteristic).
// Reads what users get: the cache's chunks decoded and welded (ChunkCacheReader, the same code
// as `surfstream export`). Cost: O(V + F log F) time, the welded frame in memory.
//
//   quality OUTDIR [--frame F] [--scene SPEC] [--particle-radius R]
//
// SPEC (`scene:ball:N[:jitter=J]`, `scene:torus:...`) and R default to the frame's `source`
// and the manifest's `particle_radius`. It prints one JSON object on stdout.
//
// Reference surface (the same for every method; see docs/methods.md, "Reference surface"):
// the scene's particles sit on a cubic lattice of spacing h = 2r, so each stands for a fluid
// volume h³ and the fluid's volume is V = N·h³ (N counted by regenerating the scene). The
// reference is the shape with the scene's centre (and, for the torus, its major radius a)
// whose volume is exactly V: a sphere of radius R_V = ∛(3V / 4π), a torus of minor radius
// b_V = √(V / 2π²a). The distance is the exact signed distance to it (positive outside).
// The "outer" surface (farthest particle centre + r) is reported as an offset from it, in r,
// so figures can be converted to that definition.
//
// Normals: `face` = area-weighted sum of the welded mesh's face normals at each vertex (the
// geometry's own smoothness; always computed); `stored` = the chunks' per-vertex normals
// (only when the cache has them, e.g. --normals field). Both against the analytic normal at
// the closest point of the reference surface.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <numbers>
#include <numeric>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/error.h"
#include "engine/particles.h"
#include "engine/scenes.h"
#include "io/chunk_cache.h"

namespace {

using surfstream::DecodedMesh;
using V3 = std::array<double, 3>;

[[noreturn]] void usage(const char* msg) {
  if (msg) std::fprintf(stderr, "quality: %s\n", msg);
  std::fprintf(stderr,
               "usage: quality OUTDIR [--frame F] [--scene SPEC] [--particle-radius R]\n");
  std::exit(2);
}

V3 sub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
V3 cross(const V3& a, const V3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double norm(const V3& a) { return std::sqrt(dot(a, a)); }

// Reference shape: signed distance (positive outside) and unit outward normal at p.
struct Reference {
  std::string kind;  // "ball", "torus", "none"
  V3 c{0, 0, 0};
  double a = 0, b = 0;  // ball radius | torus major, minor radius (volume-equivalent)

  double distance(const V3& p, V3* n) const {
    const V3 q = sub(p, c);
    if (kind == "ball") {
      const double d = norm(q);
      if (n) *n = d > 0 ? V3{q[0] / d, q[1] / d, q[2] / d} : V3{0, 0, 1};
      return d - a;
    }
    const double rho = std::sqrt(q[0] * q[0] + q[2] * q[2]);
    const V3 onc = rho > 0 ? V3{a * q[0] / rho, 0, a * q[2] / rho} : V3{a, 0, 0};
    const V3 t = sub(q, onc);
    const double d = norm(t);
    if (n) *n = d > 0 ? V3{t[0] / d, t[1] / d, t[2] / d} : V3{0, 1, 0};
    return d - b;
  }
  double volume() const {
    if (kind == "ball") return 4.0 / 3.0 * std::numbers::pi * a * a * a;
    if (kind == "torus") return 2.0 * std::numbers::pi * std::numbers::pi * a * b * b;
    return 0;
  }
};

struct Accum {  // mean / RMS / max of a sample
  double sum = 0, sum2 = 0, maxabs = 0;
  size_t n = 0;
  void add(double v) {
    sum += v;
    sum2 += v * v;
    maxabs = std::max(maxabs, std::abs(v));
    ++n;
  }
  double mean() const { return n ? sum / n : 0; }
  double rms() const { return n ? std::sqrt(sum2 / n) : 0; }
  double stddev() const { return n ? std::sqrt(std::max(0.0, sum2 / n - mean() * mean())) : 0; }
};

uint32_t find(std::vector<uint32_t>& parent, uint32_t x) {
  while (parent[x] != x) {
    parent[x] = parent[parent[x]];
    x = parent[x];
  }
  return x;
}

double angle_deg(V3 n, const V3& ref) {
  const double l = norm(n);
  if (!(l > 0)) return 180.0;
  const double c = std::clamp(dot(n, ref) / l, -1.0, 1.0);
  return std::acos(c) * 180.0 / std::numbers::pi;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    if (argc < 2) usage(nullptr);
    std::string outdir = argv[1], scene;
    long long frame = -1;
    double r = 0;
    for (int i = 2; i < argc; ++i) {
      std::string a = argv[i];
      auto value = [&]() -> std::string {
        if (i + 1 >= argc) usage(("missing value after " + a).c_str());
        return argv[++i];
      };
      if (a == "--frame") frame = std::stoll(value());
      else if (a == "--scene") scene = value();
      else if (a == "--particle-radius" || a == "-r") r = std::stod(value());
      else usage(("unknown argument " + a).c_str());
    }
    surfstream::ChunkCacheReader cache(outdir);
    const surfstream::Manifest& m = cache.manifest();
    if (m.frames.empty()) throw surfstream::Error(surfstream::Stage::input, "cache has no frames");
    const surfstream::FrameRecord* rec = frame < 0 ? &m.frames.front() : m.find_frame(frame);
    if (!rec) throw surfstream::Error(surfstream::Stage::input, "frame not in the cache");
    if (scene.empty()) scene = rec->source;
    if (!(r > 0) && m.header.parameters.contains("particle_radius"))
      r = m.header.parameters["particle_radius"].get<double>();
    if (!(r > 0)) usage("particle radius unknown (pass --particle-radius)");

    nlohmann::json out;
    out["scene"] = scene;
    out["particle_radius"] = r;
    out["method"] = m.header.method;

    // Reference from the scene: count the particles and the farthest centre.
    Reference ref;
    uint64_t n_particles = 0;
    if (surfstream::is_scene(scene)) {
      surfstream::SceneSpec spec = surfstream::parse_scene(scene);
      spec.radius = r;
      const surfstream::SceneShape shape = surfstream::scene_shape(spec);
      ref.kind = shape.kind;
      ref.c = {shape.cx, shape.cy, shape.cz};
      ref.a = shape.a;
      ref.b = shape.b;
      surfstream::SceneGenerator gen(spec);
      surfstream::ParticleBlock block;
      const double h = 2 * r;
      double far = 0;  // farthest centre: distance from the centre | from the torus circle
      Reference raw = ref;
      raw.b = 0;
      while (gen.next(block, 1 << 16) > 0) {
        for (size_t i = 0; i < block.size(); ++i) {
          const V3 p{block.x[i], block.y[i], block.z[i]};
          if (ref.kind == "ball") far = std::max(far, raw.distance(p, nullptr) + raw.a);
          else if (ref.kind == "torus") far = std::max(far, raw.distance(p, nullptr));
        }
        n_particles += block.size();
      }
      const double v = double(n_particles) * h * h * h;
      out["particles"] = n_particles;
      out["reference_volume"] = v;
      if (ref.kind == "ball") {
        out["generator_radius_r"] = ref.a / r;
        ref.a = std::cbrt(3 * v / (4 * std::numbers::pi));
        out["reference_radius_r"] = ref.a / r;
        out["outer_offset_r"] = (far + r - ref.a) / r;
      } else if (ref.kind == "torus") {
        out["generator_minor_r"] = ref.b / r;
        ref.b = std::sqrt(v / (2 * std::numbers::pi * std::numbers::pi * ref.a));
        out["reference_major_r"] = ref.a / r;
        out["reference_minor_r"] = ref.b / r;
        out["outer_offset_r"] = (far + r - ref.b) / r;
      }
    } else {
      ref.kind = "none";
    }
    out["reference"] = ref.kind;

    const DecodedMesh mesh = cache.load_frame_welded(rec->index);
    const size_t nv = mesh.vertex_count(), nt = mesh.triangle_count();
    out["triangles"] = nt;
    out["vertices"] = nv;

    // Topology: undirected edge multiplicities, components by union-find over triangles.
    std::vector<uint64_t> edges;
    edges.reserve(3 * nt);
    std::vector<uint32_t> parent(nv);
    std::iota(parent.begin(), parent.end(), 0u);
    std::vector<char> used(nv, 0);
    for (size_t t = 0; t < nt; ++t) {
      const uint32_t* tri = &mesh.triangles[3 * t];
      for (int e = 0; e < 3; ++e) {
        uint32_t u = tri[e], w = tri[(e + 1) % 3];
        used[u] = 1;
        edges.push_back((uint64_t(std::min(u, w)) << 32) | std::max(u, w));
        uint32_t ru = find(parent, u), rw = find(parent, w);
        if (ru != rw) parent[std::max(ru, rw)] = std::min(ru, rw);
      }
    }
    std::sort(edges.begin(), edges.end());
    size_t n_edges = 0, boundary = 0, nonmanifold = 0;
    for (size_t i = 0; i < edges.size();) {
      size_t j = i;
      while (j < edges.size() && edges[j] == edges[i]) ++j;
      ++n_edges;
      if (j - i == 1) ++boundary;
      if (j - i > 2) ++nonmanifold;
      i = j;
    }
    size_t used_vertices = 0, components = 0;
    for (uint32_t v = 0; v < nv; ++v) {
      if (!used[v]) continue;
      ++used_vertices;
      if (find(parent, v) == v) ++components;
    }
    out["components"] = components;
    out["boundary_edges"] = boundary;
    out["nonmanifold_edges"] = nonmanifold;
    out["euler_characteristic"] = int64_t(used_vertices) - int64_t(n_edges) + int64_t(nt);
    out["closed"] = boundary == 0 && nonmanifold == 0;

    // Volume (divergence theorem, relative to the reference centre) and face normals.
    auto pos = [&](uint32_t v) {
      return V3{mesh.positions[3 * v], mesh.positions[3 * v + 1], mesh.positions[3 * v + 2]};
    };
    std::vector<V3> fn(nv, V3{0, 0, 0});
    double vol = 0, area = 0;
    for (size_t t = 0; t < nt; ++t) {
      const uint32_t* tri = &mesh.triangles[3 * t];
      const V3 p0 = sub(pos(tri[0]), ref.c), p1 = sub(pos(tri[1]), ref.c),
               p2 = sub(pos(tri[2]), ref.c);
      vol += dot(p0, cross(p1, p2)) / 6.0;
      const V3 an = cross(sub(p1, p0), sub(p2, p0));  // 2·area·normal
      area += norm(an) / 2;
      for (int k = 0; k < 3; ++k)
        for (int a = 0; a < 3; ++a) fn[tri[k]][a] += an[a];
    }
    out["mesh_volume"] = vol;
    out["mesh_area"] = area;

    if (ref.kind == "ball" || ref.kind == "torus") {
      const double vref = ref.volume();
      out["volume_error_pct"] = 100.0 * (vol - vref) / vref;
      Accum dist, nface, nstored;
      const bool has_normals = mesh.normals.size() == mesh.positions.size() && nv > 0;
      for (uint32_t v = 0; v < nv; ++v) {
        if (!used[v]) continue;
        V3 nref;
        dist.add(ref.distance(pos(v), &nref) / r);
        nface.add(angle_deg(fn[v], nref));
        if (has_normals)
          nstored.add(angle_deg(
              V3{mesh.normals[3 * v], mesh.normals[3 * v + 1], mesh.normals[3 * v + 2]}, nref));
      }
      out["dist_mean_r"] = dist.mean();
      out["dist_rms_r"] = dist.rms();
      out["dist_std_r"] = dist.stddev();
      out["dist_max_r"] = dist.maxabs;
      out["normal_face_rms_deg"] = nface.rms();
      out["normal_face_max_deg"] = nface.maxabs;
      if (has_normals) {
        out["normal_stored_rms_deg"] = nstored.rms();
        out["normal_stored_max_deg"] = nstored.maxabs;
      }
    }
    std::printf("%s\n", out.dump().c_str());
    return 0;
  } catch (const surfstream::Error& e) {
    std::fprintf(stderr, "quality: %s\n", e.what());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "quality: %s\n", e.what());
  }
  return 1;
}
