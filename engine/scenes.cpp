// Built-in scenes. See scenes.h.
#include "engine/scenes.h"

#include <cmath>
#include <numbers>
#include <vector>

#include "engine/error.h"

namespace surfstream {
namespace {

// A shape is a union of lattice regions: each region is a box of lattice points (spacing
// 2r, origin offset) with a membership predicate; regions are emitted one after another.
struct Region {
  double ox, oy, oz;        // world position of lattice point (0,0,0)
  int64_t nx, ny, nz;       // lattice points per axis
  int kind;                 // 0 box, 1 ball, 2 torus
  double cx, cy, cz, a, b;  // centre and radii (ball: a; torus: major a, minor b)
  // Animation (moved only): p' = (ox + sx·(x − ox) + k·(y − oy) + tx, oy + sy·(y − oy) + ty, z).
  bool moved = false;
  double k = 0, sx = 1, sy = 1, tx = 0, ty = 0;
};

bool member(const Region& g, double x, double y, double z) {
  const double dx = x - g.cx, dy = y - g.cy, dz = z - g.cz;
  switch (g.kind) {
    case 1: return dx * dx + dy * dy + dz * dz <= g.a * g.a;
    case 2: {
      double q = std::sqrt(dx * dx + dz * dz) - g.a;
      return q * q + dy * dy <= g.b * g.b;
    }
    default: return true;
  }
}

uint64_t mix(uint64_t h) {
  h ^= h >> 33;
  h *= 0xff51afd7ed558ccdULL;
  h ^= h >> 33;
  h *= 0xc4ceb9fe1a85ec53ULL;
  h ^= h >> 33;
  return h;
}

double unit(uint64_t h) { return double(h >> 11) * (1.0 / 9007199254740992.0) * 2.0 - 1.0; }

}  // namespace

bool is_scene(const std::string& text) { return text.rfind("scene:", 0) == 0; }

SceneSpec parse_scene(const std::string& text) {
  SceneSpec s;
  if (!is_scene(text)) throw Error(Stage::settings, "not a scene: " + text);
  std::vector<std::string> parts;
  size_t pos = 6;
  while (true) {
    size_t c = text.find(':', pos);
    parts.push_back(text.substr(pos, c == std::string::npos ? std::string::npos : c - pos));
    if (c == std::string::npos) break;
    pos = c + 1;
  }
  s.name = parts[0];
  static const char* names[] = {"ball", "torus", "dambreak", "single", "gap", "block", "spray"};
  bool known = false;
  for (const char* n : names) known |= s.name == n;
  if (!known)
    throw Error(Stage::settings, "unknown scene '" + s.name +
                                     "' (known: ball, torus, dambreak, single, gap, block, spray)");
  for (size_t i = 1; i < parts.size(); ++i) {
    const std::string& p = parts[i];
    try {
      if (p.rfind("jitter=", 0) == 0) {
        s.jitter = std::stod(p.substr(7));
      } else if (p.rfind("frame=", 0) == 0) {
        size_t used = 0;
        const long long f = std::stoll(p.substr(6), &used);
        if (used != p.size() - 6 || f < 0 || f > 1000000) throw std::invalid_argument(p);
        s.frame = f;
      } else {
        size_t used = 0;
        double v = std::stod(p, &used);
        if (used != p.size() || !(v >= 1) || v > 1e10) throw std::invalid_argument(p);
        s.count = uint64_t(v);
      }
    } catch (const std::exception&) {
      throw Error(Stage::settings, "bad scene parameter '" + p + "' in " + text);
    }
  }
  return s;
}

SceneShape scene_shape(const SceneSpec& spec) {
  SceneShape shape;
  const double h = 2 * spec.radius;
  const double n = double(std::max<uint64_t>(spec.count, 1));
  if (spec.name == "ball") {
    shape.kind = "ball";
    shape.a = h * std::cbrt(3 * n / (4 * std::numbers::pi));
  } else if (spec.name == "torus") {
    // Major radius 3× minor; volume 2π² a b².
    shape.kind = "torus";
    shape.b = h * std::cbrt(n / (6 * std::numbers::pi * std::numbers::pi));
    shape.a = 3 * shape.b;
  }
  return shape;
}

struct SceneGenerator::Impl {
  SceneSpec spec;
  std::vector<Region> regions;
  size_t region = 0;
  int64_t cursor = 0;  // linear lattice index within the current region
  int64_t emitted = 0;
};

SceneGenerator::SceneGenerator(const SceneSpec& spec) : impl_(std::make_unique<Impl>()) {
  impl_->spec = spec;
  const double r = spec.radius, h = 2 * r;
  if (!(r > 0) || !std::isfinite(r)) throw Error(Stage::settings, "scene radius must be > 0");
  const double n = double(std::max<uint64_t>(spec.count, 1));
  auto& R = impl_->regions;
  auto box = [&](double x0, double y0, double z0, int64_t nx, int64_t ny, int64_t nz) {
    R.push_back({x0, y0, z0, nx, ny, nz, 0, 0, 0, 0, 0, 0});
  };
  auto ball = [&](double cx, double cy, double cz, double rad) {
    int64_t m = int64_t(std::ceil(rad / h));
    R.push_back({cx - m * h, cy - m * h, cz - m * h, 2 * m + 1, 2 * m + 1, 2 * m + 1, 1, cx, cy,
                 cz, rad, 0});
  };
  if (spec.name == "single") {
    box(0, 0, 0, 1, 1, 1);
  } else if (spec.name == "ball") {
    const SceneShape shape = scene_shape(spec);
    ball(shape.cx, shape.cy, shape.cz, shape.a);
  } else if (spec.name == "torus") {
    const SceneShape shape = scene_shape(spec);
    const double a = shape.a, b = shape.b;
    int64_t mx = int64_t(std::ceil((a + b) / h)), my = int64_t(std::ceil(b / h));
    R.push_back({-mx * h, -my * h, -mx * h, 2 * mx + 1, 2 * my + 1, 2 * mx + 1, 2, 0, 0, 0, a, b});
  } else if (spec.name == "block") {
    int64_t m = std::max<int64_t>(1, int64_t(std::llround(std::cbrt(n))));
    box(0, 0, 0, m, m, m);
  } else if (spec.name == "gap") {
    // Two slabs whose facing layers are 3 spacings apart (methods.md §1 gap test).
    int64_t m = std::max<int64_t>(4, int64_t(std::sqrt(n / 8)));
    box(0, 0, 0, m, 4, m);
    box(0, 3 * h + 3 * h, 0, m, 4, m);
  } else if (spec.name == "spray") {
    // A 3-layer slab m × m and isolated particles 5 spacings above its top layer, one every
    // 6 spacings (bench/quality.py's 'spray' scene at m = 30).
    int64_t m = std::max<int64_t>(8, int64_t(std::sqrt(n / 3)));
    box(0, 0, 0, m, 3, m);
    for (int64_t i = 0; 3 + 6 * i < m; ++i)
      for (int64_t k = 0; 3 + 6 * k < m; ++k) box((3 + 6 * i) * h, 7 * h, (3 + 6 * k) * h, 1, 1, 1);
  } else {  // dambreak: a water column, a pool, a drop and droplets.
    // Column 2m³ + pool ~0.5m³ hold 88% of the count, the drop 12%.
    int64_t m = std::max<int64_t>(4, int64_t(std::cbrt(n * 0.352)));
    box(0, 0, 0, m, 2 * m, m);                        // column
    box((m + 2) * h, 0, 0, 2 * m, m / 4 + 1, m);      // pool
    double rd = h * std::cbrt(3 * n * 0.12 / (4 * std::numbers::pi));
    ball((2 * m) * h, (m + 6) * h + rd, 0.5 * m * h, rd);  // falling drop
    for (int d = 0; d < 24; ++d) {                    // droplets: singles and small clusters
      double x = (m + 4 + (d % 6) * 5) * h, y = (m / 2 + 6 + (d / 6) * 5) * h,
             z = (m / 2 + (d % 5) * 3) * h * 0.5;
      int64_t s = 1 + d % 3;
      box(x, y, z, s, (d % 4 == 0) ? 2 : 1, 1);
    }
    if (spec.frame >= 0) {
      // 24 frames per second. The column shears and sinks (area-preserving in x-y) over the
      // first second; the drop falls from rest and stops half sunk into the pool; the droplets
      // fly ballistic arcs and stop at the pool's height.
      const double t = double(spec.frame) / 24.0, H = 2.0 * m * h;
      const double u = std::min(t, 1.0), e = u * u * (3 - 2 * u);  // smoothstep
      Region& col = R[0];
      col.moved = true;
      col.sy = 1.0 - 0.45 * e;
      col.sx = 1.0 / col.sy;
      col.k = 0.6 * e;
      const double pool_top = (m / 4) * h, y0 = (m + 6) * h + rd;
      const double g = 2.0 * (y0 - pool_top) / (0.75 * 0.75);  // the drop lands at t = 0.75 s
      Region& drop = R[2];
      drop.moved = true;
      drop.ty = -std::min(0.5 * g * t * t, y0 - pool_top);
      for (size_t d = 3; d < R.size(); ++d) {
        Region& q = R[d];
        q.moved = true;
        const double vx = (double(d % 5) - 2.0) * 0.2 * H, vy = 0.3 * H + 0.1 * H * double(d % 3);
        const double fall = q.oy - pool_top;  // time to come back down to the pool's height
        double tt = t;
        const double t_land = (vy + std::sqrt(vy * vy + 2 * g * fall)) / g;
        tt = std::min(tt, t_land);
        q.tx = vx * tt;
        q.ty = vy * tt - 0.5 * g * tt * tt;
      }
    }
  }
}

SceneGenerator::~SceneGenerator() = default;
const SceneSpec& SceneGenerator::spec() const { return impl_->spec; }

size_t SceneGenerator::next(ParticleBlock& block, size_t max_count) {
  block.clear();
  Impl& s = *impl_;
  const double h = 2 * s.spec.radius, jit = s.spec.jitter * s.spec.radius;
  while (block.size() < max_count && s.region < s.regions.size()) {
    const Region& g = s.regions[s.region];
    const int64_t total = g.nx * g.ny * g.nz;
    if (s.cursor >= total) {
      ++s.region;
      s.cursor = 0;
      continue;
    }
    const int64_t c = s.cursor++;
    const int64_t i = c % g.nx, j = (c / g.nx) % g.ny, k = c / (g.nx * g.ny);
    double x = g.ox + i * h, y = g.oy + j * h, z = g.oz + k * h;
    if (!member(g, x, y, z)) continue;
    if (jit > 0) {
      uint64_t key = mix(uint64_t(s.emitted) * 0x9e3779b97f4a7c15ULL + 1);
      x += jit * unit(key);
      y += jit * unit(mix(key + 1));
      z += jit * unit(mix(key + 2));
    }
    if (g.moved) {
      const double ux = x - g.ox, uy = y - g.oy;
      x = g.ox + g.sx * ux + g.k * uy + g.tx;
      y = g.oy + g.sy * uy + g.ty;
    }
    block.x.push_back(x);
    block.y.push_back(y);
    block.z.push_back(z);
    if (s.spec.ids) block.id.push_back(s.emitted);
    ++s.emitted;
  }
  return block.size();
}

}  // namespace surfstream
