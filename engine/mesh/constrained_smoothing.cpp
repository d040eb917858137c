// The envelope projection of constrained mesh smoothing. See constrained_smoothing.h.
// This work is based on:
//   B. Williams, "Fluid surface reconstruction from particles", MSc thesis, UBC, 2008.
#include "engine/mesh/constrained_smoothing.h"

#include <algorithm>
#include <cmath>

#include "engine/mesh/mesh_smoothing.h"
#include "engine/particle_bins.h"

namespace surfstream {

bool constrained_smoothing(const MeshSmoothingSettings& s) {
  return s.envelope_outer > 0 && s.iterations > 0;
}

double envelope_search_radius(const MeshSmoothingSettings& s, double dx) {
  // A hair more, so that rounding never drops a particle a projection could read.
  return (s.envelope_outer + std::sqrt(3.0) * s.max_displacement_cells * dx) * (1.0 + 1e-6);
}

namespace {

// The lattice-relative box of the flagged raw positions, and the grid of R_c cells over it
// widened by one cell; occupied[c] = a flagged vertex lies in cell c or next to it.
struct Occupancy {
  std::array<double, 3> lo{0, 0, 0};
  std::array<int64_t, 3> dim{0, 0, 0};
  double cell = 1;
  std::vector<uint8_t> occupied;
  bool any = false;
  int64_t index(int a, double x) const {
    return std::clamp<int64_t>(int64_t(std::floor((x - lo[a]) / cell)), 0, dim[a] - 1);
  }
  bool inside(const float* p) const {
    size_t c = 0;
    for (int a = 2; a >= 0; --a) {
      const double f = std::floor((double(p[a]) - lo[a]) / cell);
      if (f < 0 || f >= double(dim[a])) return false;
      c = c * size_t(dim[a]) + size_t(f);
    }
    return occupied[c] != 0;
  }
};

Occupancy occupancy(const Lattice& lattice, double search, std::span<const float> positions,
                    std::span<const uint8_t> wanted) {
  Occupancy o;
  // A hair wider than R_c: a particle within R_c of a vertex is in its cell or a neighbour
  // whatever the rounding of the cell indices.
  o.cell = search * (1.0 + 1e-7);
  const size_t nv = positions.size() / 3;
  std::array<double, 3> lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
  for (size_t v = 0; v < nv; ++v) {
    if (!wanted.empty() && !wanted[v]) continue;
    o.any = true;
    for (int a = 0; a < 3; ++a) {
      const double x = double(positions[3 * v + a]) - lattice.anchor[a];
      lo[a] = std::min(lo[a], x);
      hi[a] = std::max(hi[a], x);
    }
  }
  if (!o.any) return o;
  for (int a = 0; a < 3; ++a) {
    o.lo[a] = lo[a] - o.cell;
    o.dim[a] = int64_t(std::floor((hi[a] + o.cell - o.lo[a]) / o.cell)) + 1;
  }
  std::vector<uint8_t> seed(size_t(o.dim[0] * o.dim[1] * o.dim[2]), 0);
  for (size_t v = 0; v < nv; ++v) {
    if (!wanted.empty() && !wanted[v]) continue;
    int64_t c[3];
    for (int a = 0; a < 3; ++a) c[a] = o.index(a, double(positions[3 * v + a]) - lattice.anchor[a]);
    seed[size_t((c[2] * o.dim[1] + c[1]) * o.dim[0] + c[0])] = 1;
  }
  o.occupied.assign(seed.size(), 0);
  for (int64_t z = 0; z < o.dim[2]; ++z)
    for (int64_t y = 0; y < o.dim[1]; ++y)
      for (int64_t x = 0; x < o.dim[0]; ++x) {
        if (!seed[size_t((z * o.dim[1] + y) * o.dim[0] + x)]) continue;
        for (int64_t k = std::max<int64_t>(z - 1, 0); k <= std::min(z + 1, o.dim[2] - 1); ++k)
          for (int64_t j = std::max<int64_t>(y - 1, 0); j <= std::min(y + 1, o.dim[1] - 1); ++j)
            for (int64_t i = std::max<int64_t>(x - 1, 0); i <= std::min(x + 1, o.dim[0] - 1); ++i)
              o.occupied[size_t((k * o.dim[1] + j) * o.dim[0] + i)] = 1;
      }
  return o;
}

// Bins the kept particles into the grid of the occupancy (counting sort). Their order within a
// cell is the gather's: build_envelope_state sorts each vertex's candidates by position.
void finish_particles(const Occupancy& o, std::vector<float>& kept, EnvelopeParticles& out) {
  const size_t n = kept.size() / 3;
  out.lo = o.lo;
  out.dim = o.dim;
  out.cell = o.cell;
  const size_t cells = size_t(o.dim[0] * o.dim[1] * o.dim[2]);
  std::vector<uint32_t> cell_of(n);
  out.begin.assign(cells + 1, 0);
  for (size_t k = 0; k < n; ++k) {
    const float* p = &kept[3 * k];
    const size_t c = size_t((o.index(2, p[2]) * o.dim[1] + o.index(1, p[1])) * o.dim[0] +
                            o.index(0, p[0]));
    cell_of[k] = uint32_t(c);
    ++out.begin[c + 1];
  }
  for (size_t c = 1; c <= cells; ++c) out.begin[c] += out.begin[c - 1];
  out.xyz.assign(3 * n, 0.0f);
  std::vector<uint32_t> fill(out.begin.begin(), out.begin.end() - 1);
  for (size_t k = 0; k < n; ++k) {
    const uint32_t at = fill[cell_of[k]]++;
    for (int a = 0; a < 3; ++a) out.xyz[3 * size_t(at) + a] = kept[3 * k + a];
  }
  kept = {};
}

void set_bounds(const Lattice& lattice, const MeshSmoothingSettings& s, EnvelopeParticles& out) {
  out.anchor = lattice.anchor;
  out.inner = s.envelope_inner;
  out.outer = s.envelope_outer;
  out.search = envelope_search_radius(s, lattice.dx);
  out.limit = s.max_displacement_cells * lattice.dx;
}

}  // namespace

void envelope_particles_from(const Lattice& lattice, const MeshSmoothingSettings& s,
                             std::span<const float> positions, std::span<const uint8_t> wanted,
                             std::span<const float> particles, EnvelopeParticles& out) {
  set_bounds(lattice, s, out);
  const Occupancy o = occupancy(lattice, out.search, positions, wanted);
  std::vector<float> kept;
  if (o.any)
    for (size_t i = 0; i + 2 < particles.size(); i += 3)
      if (o.inside(&particles[i])) kept.insert(kept.end(), &particles[i], &particles[i] + 3);
  finish_particles(o, kept, out);
}

void gather_envelope_particles(const BrickSource& source, const BrickPlan& plan,
                               const MeshSmoothingSettings& s, std::span<const float> positions,
                               std::span<const uint8_t> wanted, EnvelopeParticles& out) {
  set_bounds(plan.lattice, s, out);
  const Occupancy o = occupancy(plan.lattice, out.search, positions, wanted);
  std::vector<float> kept;
  if (o.any) {
    // The bins of every brick the occupancy box touches (home bricks of its corners).
    Index3 b_lo, b_hi;
    for (int a = 0; a < 3; ++a) {
      const double l = o.lo[a], h = o.lo[a] + double(o.dim[a]) * o.cell;
      b_lo[a] = floor_div(plan.lattice.cell_of(float(l)) - 1 - plan.brick_origin[a],
                          plan.brick_cells);
      b_hi[a] = floor_div(plan.lattice.cell_of(float(h)) + 1 - plan.brick_origin[a],
                          plan.brick_cells);
    }
    const std::vector<uint64_t>& keys = source.bin_keys();
    BinHold hold;
    for (int64_t z = b_lo[2]; z <= b_hi[2]; ++z)
      for (int64_t y = b_lo[1]; y <= b_hi[1]; ++y)
        for (int64_t x = b_lo[0]; x <= b_hi[0]; ++x) {
          const uint64_t k = pack_index3({x, y, z});
          auto it = std::lower_bound(keys.begin(), keys.end(), k);
          if (it == keys.end() || *it != k) continue;
          hold.clear();
          const ParticleSpan sp = source.bin(size_t(it - keys.begin()), hold);
          for (size_t i = 0; i < sp.size; ++i) {
            const float p[3] = {sp.x[i], sp.y[i], sp.z[i]};
            if (o.inside(p)) kept.insert(kept.end(), p, p + 3);
          }
        }
  }
  finish_particles(o, kept, out);
}

namespace {

// Squared distance from a lattice-relative double point to particle k.
inline double dist2(const EnvelopeParticles& p, const double* y, uint32_t k) {
  const float* q = &p.xyz[3 * size_t(k)];
  const double dx = y[0] - double(q[0]), dy = y[1] - double(q[1]), dz = y[2] - double(q[2]);
  return dx * dx + dy * dy + dz * dz;
}

// The nearest candidate of a point (first in position order on ties) and its distance;
// UINT32_MAX when there is none.
inline uint32_t nearest(const EnvelopeParticles& p, const uint32_t* c, uint32_t n,
                        const double* y, double& d) {
  uint32_t best = UINT32_MAX;
  double b2 = INFINITY;
  for (uint32_t q = 0; q < n; ++q) {
    const double e = dist2(p, y, c[q]);
    if (e < b2) {
      b2 = e;
      best = c[q];
    }
  }
  d = std::sqrt(b2);
  return best;
}

inline double violation_of(const EnvelopeParticles& p, double d, bool any) {
  if (!any) return 0.0;
  return std::max({0.0, p.inner - d, d - p.outer});
}

bool position_less(const float* a, const float* b) {
  if (a[0] != b[0]) return a[0] < b[0];
  if (a[1] != b[1]) return a[1] < b[1];
  return a[2] < b[2];
}

}  // namespace

void build_envelope_state(const EnvelopeParticles& p, std::span<const double> raw, size_t count,
                          EnvelopeState& st) {
  st.first.assign(count + 1, 0);
  st.items.clear();
  st.violation.assign(count, 0.0);
  st.inside_at.assign(raw.begin(), raw.begin() + 3 * count);
  st.inside_d.assign(count, -1.0);
  const double r2 = p.search * p.search;
  for (size_t i = 0; i < count; ++i) {
    st.first[i] = uint32_t(st.items.size());
    if (p.xyz.empty()) continue;
    double y[3];
    int64_t c[3];
    for (int a = 0; a < 3; ++a) {
      y[a] = raw[3 * i + a] - p.anchor[a];
      c[a] = std::clamp<int64_t>(int64_t(std::floor((y[a] - p.lo[a]) / p.cell)), 0, p.dim[a] - 1);
    }
    const size_t b = st.items.size();
    for (int64_t k = std::max<int64_t>(c[2] - 1, 0); k <= std::min(c[2] + 1, p.dim[2] - 1); ++k)
      for (int64_t j = std::max<int64_t>(c[1] - 1, 0); j <= std::min(c[1] + 1, p.dim[1] - 1); ++j)
        for (int64_t x = std::max<int64_t>(c[0] - 1, 0); x <= std::min(c[0] + 1, p.dim[0] - 1);
             ++x) {
          const size_t cell = size_t((k * p.dim[1] + j) * p.dim[0] + x);
          for (uint32_t q = p.begin[cell]; q < p.begin[cell + 1]; ++q)
            if (dist2(p, y, q) <= r2) st.items.push_back(q);
        }
    // Position order (the binned array is cell-major): the same order in every group.
    std::sort(st.items.begin() + b, st.items.end(), [&](uint32_t u, uint32_t v) {
      return position_less(&p.xyz[3 * size_t(u)], &p.xyz[3 * size_t(v)]);
    });
    double d;
    const uint32_t n = uint32_t(st.items.size() - b);
    nearest(p, st.items.data() + b, n, y, d);
    st.violation[i] = violation_of(p, d, n > 0);
    if (n > 0 && st.violation[i] == 0) st.inside_d[i] = d;
  }
  st.first[count] = uint32_t(st.items.size());
}

void project_into_envelope(const EnvelopeParticles& p, EnvelopeState& st,
                           std::span<const double> raw, size_t count, const double* cur,
                           double* nxt) {
  // Targets a hair inside the band, so the float output still lies in it.
  const double in_t = p.inner + 1e-5 * p.outer, out_t = p.outer * (1.0 - 1e-5);
  for (size_t i = 0; i < count; ++i) {
    const uint32_t* c = st.items.data() + st.first[i];
    const uint32_t n = st.first[i + 1] - st.first[i];
    double* w = nxt + 3 * i;
    const double* r = raw.data() + 3 * i;
    double yw[3], y[3];  // world, lattice-relative
    for (int a = 0; a < 3; ++a) {
      yw[a] = std::clamp(w[a], r[a] - p.limit, r[a] + p.limit);
      y[a] = yw[a] - p.anchor[a];
    }
    // Within the margin of the last point found inside the band: inside, as the search would
    // find (the margin is shrunk by a hair against rounding).
    if (st.inside_d[i] >= 0) {
      const double* a = &st.inside_at[3 * i];
      const double m2 = (yw[0] - a[0]) * (yw[0] - a[0]) + (yw[1] - a[1]) * (yw[1] - a[1]) +
                        (yw[2] - a[2]) * (yw[2] - a[2]);
      const double margin =
          std::min(st.inside_d[i] - p.inner, p.outer - st.inside_d[i]) - 1e-9 * p.outer;
      if (margin > 0 && m2 <= margin * margin) {
        for (int a3 = 0; a3 < 3; ++a3) w[a3] = yw[a3];
        continue;
      }
    }
    double d = 0;
    bool moved = false;  // by the projection
    if (n > 0) {
      for (int round = 0; round < 4; ++round) {
        const uint32_t k = nearest(p, c, n, y, d);
        const double target = d < p.inner ? in_t : d > p.outer ? out_t : -1.0;
        if (target < 0 || !(d > 0)) break;
        const float* q = &p.xyz[3 * size_t(k)];
        const double f = target / d;
        for (int a = 0; a < 3; ++a) y[a] = double(q[a]) + (y[a] - double(q[a])) * f;
        moved = true;
      }
    }
    // Where the projection moved the vertex: back to world units, clamped again, its distance
    // taken anew (else the clamped step stands, whose distance d is known).
    double v = violation_of(p, d, n > 0);
    if (moved) {
      for (int a = 0; a < 3; ++a) yw[a] = std::clamp(y[a] + p.anchor[a], r[a] - p.limit, r[a] + p.limit);
      const double rel[3] = {yw[0] - p.anchor[0], yw[1] - p.anchor[1], yw[2] - p.anchor[2]};
      nearest(p, c, n, rel, d);
      v = violation_of(p, d, n > 0);
    }
    if (v <= st.violation[i]) {
      st.violation[i] = v;
      for (int a = 0; a < 3; ++a) w[a] = yw[a];
      if (n > 0 && v == 0) {
        for (int a = 0; a < 3; ++a) st.inside_at[3 * i + a] = yw[a];
        st.inside_d[i] = d;
      }
    } else {
      for (int a = 0; a < 3; ++a) w[a] = cur[3 * i + a];
    }
  }
}

}  // namespace surfstream
