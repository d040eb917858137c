// Extended Marching Cubes. See sharp_features.h.
#include "engine/mesh/sharp_features.h"

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <unordered_map>
#include <vector>

#include "engine/eigen3.h"
#include "engine/lattice_trilinear.h"
#include "engine/mesh/marching_cubes_table.h"

namespace surfstream {
namespace {

double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

bool normalise3(double* g) {
  const double len = std::sqrt(dot3(g, g));
  if (!(len > 0.0) || !std::isfinite(len)) return false;
  for (int a = 0; a < 3; ++a) g[a] /= len;
  return true;
}

// One cell's Extended-MC data.
struct CellEval {
  int cs = 0;
  bool feature = false;     // a polygon whose normals spread beyond the angle
  int8_t comp = -1;         // that polygon: the first such one (in table order)
  int8_t comp_of[12] = {};  // polygon of each cell edge (-1: no crossing), numbered in table order
  float F[3] = {0, 0, 0};   // feature vertex, world
  int boundary = 0;         // directed boundary edges of the polygon (cell edge ids)
  int8_t bnd[24] = {};
};

class Extractor {
 public:
  Extractor(const Lattice& lattice, const NodeBox& box, std::span<const float> phi,
            const MeshingSettings& m, const SharpFeatureSettings& s)
      : L_(lattice), box_(box), phi_(phi), iso_(m.iso), eps_(m.min_edge_fraction), s_(s),
        table_(mc::case_table()) {
    nx_ = box.size(0);
    ny_ = box.size(1);
    nz_ = box.size(2);
    const double th = s.angle_deg * M_PI / 180.0;
    cos_sharp_ = std::cos(th);
    sin_sharp_ = std::sin(th);
    cos_candidate_ = std::cos(0.5 * th);
    if (s.solid) {
      // Per node, once: the cut value (as at() computed it per cell corner) and whether the
      // wall is farther than Δx, so that no edge from the node reaches the solid's term.
      cut_.resize(size_t(box.count()));
      far_.resize(size_t(box.count()));
      raw_.resize(size_t(box.count()));
      size_t n = 0;
      for (int64_t k = box.lo[2]; k <= box.hi[2]; ++k)
        for (int64_t j = box.lo[1]; j <= box.hi[1]; ++j)
          for (int64_t i = box.lo[0]; i <= box.hi[0]; ++i, ++n) {
            const double w[3] = {L_.world(0, i), L_.world(1, j), L_.world(2, k)};
            const double d = s.solid->distance(w);
            const double term = double(iso_) - s.solid->scale * d;
            cut_[n] = float(std::max(double(phi[n]), double(float(term))));
            far_[n] = d > L_.dx;
            raw_[n] = d >= s.solid->extension;  // BoundaryExtension left the node as it was
          }
    }
    // Per node, once: whether the value meshed (at()) is below iso, for case_of.
    below_.resize(size_t(box.count()));
    for (size_t n = 0; n < below_.size(); ++n)
      below_[n] = (s.solid ? cut_[n] : phi[n]) < iso_;
  }

  // The node value as stored (the fluid field).
  double raw(int64_t i, int64_t j, int64_t k) const {
    i -= box_.lo[0];
    j -= box_.lo[1];
    k -= box_.lo[2];
    if (i < 0 || j < 0 || k < 0 || i >= nx_ || j >= ny_ || k >= nz_) return s_.outside;
    return phi_[size_t((k * ny_ + j) * nx_ + i)];
  }
  // The solid's term iso − k·s at a world position.
  double solid_term(const double* w) const {
    return double(iso_) - s_.solid->scale * s_.solid->distance(w);
  }
  // Index of a node in the box, or -1 outside it.
  int64_t local(int64_t i, int64_t j, int64_t k) const {
    i -= box_.lo[0];
    j -= box_.lo[1];
    k -= box_.lo[2];
    if (i < 0 || j < 0 || k < 0 || i >= nx_ || j >= ny_ || k >= nz_) return -1;
    return (k * ny_ + j) * nx_ + i;
  }
  // No solid, or both nodes g, h inside the box with their per-node flag set.
  bool both_nodes(const Index3& g, const Index3& h, const std::vector<uint8_t>& flag) const {
    if (!s_.solid) return true;
    const int64_t a = local(g[0], g[1], g[2]), b = local(h[0], h[1], h[2]);
    return a >= 0 && b >= 0 && flag[size_t(a)] && flag[size_t(b)];
  }
  // Both ends of a lattice edge more than Δx from the solid: the solid's term iso − k·s stays
  // below iso along it (s is 1-Lipschitz), so the cut does not move the edge's crossing.
  bool far_edge(const Index3& g, const Index3& h) const { return both_nodes(g, h, far_); }
  // The node value meshed: the fluid field, cut by the solid.
  double at(int64_t i, int64_t j, int64_t k) const {
    if (!s_.solid) return raw(i, j, k);
    if (const int64_t n = local(i, j, k); n >= 0) return cut_[size_t(n)];
    const double v = raw(i, j, k);
    const double w[3] = {L_.world(0, i), L_.world(1, j), L_.world(2, k)};
    return std::max(v, double(float(solid_term(w))));
  }
  // Trilinear interpolation of the stored nodes at a world position (global lattice units:
  // the same bits in every brick).
  double trilinear(const double* w) const {
    return trilinear_nodes(L_, w, [this](int64_t i, int64_t j, int64_t k) { return raw(i, j, k); });
  }
  double continuous(const double* w) const {
    if (s_.value) return s_.value(w);
    const double v = trilinear(w);
    return s_.solid ? std::max(v, solid_term(w)) : v;
  }

  int case_of(const Index3& c) const {
    int cs = 0;
    const int64_t i = c[0] - box_.lo[0], j = c[1] - box_.lo[1], k = c[2] - box_.lo[2];
    if (i >= 0 && j >= 0 && k >= 0 && i + 1 < nx_ && j + 1 < ny_ && k + 1 < nz_) {
      const uint8_t* b = &below_[size_t((k * ny_ + j) * nx_ + i)];
      const size_t y = size_t(nx_), z = size_t(nx_ * ny_);
      return b[0] | b[1] << 1 | b[y] << 2 | b[y + 1] << 3 | b[z] << 4 | b[z + 1] << 5 |
             b[z + y] << 6 | b[z + y + 1] << 7;
    }
    for (int q = 0; q < 8; ++q)
      cs |= int(at(c[0] + (q & 1), c[1] + ((q >> 1) & 1), c[2] + ((q >> 2) & 1)) < iso_) << q;
    return cs;
  }

  // Lower node and axis of cell edge e of cell c.
  void edge_node(const Index3& c, int e, Index3& g, int& axis) const {
    const mc::EdgeDef& d = table_.edge[size_t(e)];
    axis = d.axis;
    g = {c[0] + (d.lower & 1), c[1] + ((d.lower >> 1) & 1), c[2] + ((d.lower >> 2) & 1)};
  }

  // The crossing parameter along a lattice edge (marching_cubes.cpp's arithmetic without a
  // value callback), unclamped.
  double crossing(const Index3& g, int axis) const {
    Index3 h = g;
    h[size_t(axis)] += 1;
    const double fa = at(g[0], g[1], g[2]), fb = at(h[0], h[1], h[2]);
    const double linear = (double(iso_) - fa) / (fb - fa);
    if (!s_.value && !s_.solid) return linear;
    if (!s_.value && far_edge(g, h)) {
      // The crossing of the uncut field: trilinear along a lattice edge is linear in t, so
      // this is the root regula falsi would converge to (the sign of the case agrees: the
      // solid's term is below iso at both ends).
      const double ra = raw(g[0], g[1], g[2]), rb = raw(h[0], h[1], h[2]);
      return (double(iso_) - ra) / (rb - ra);
    }
    double w[3];
    for (int a = 0; a < 3; ++a) w[a] = L_.world(a, g[size_t(a)]);
    auto f = [&](double t) {
      double p[3] = {w[0], w[1], w[2]};
      p[axis] += t * L_.dx;
      return continuous(p) - double(iso_);
    };
    double t0 = 0.0, t1 = 1.0, f0 = f(0.0), f1 = f(1.0);
    if (!((f0 < 0) != (f1 < 0)) || !std::isfinite(f0) || !std::isfinite(f1)) return linear;
    int side = 0;
    for (int it = 0; it < 60 && t1 - t0 > 1e-12; ++it) {  // Illinois regula falsi
      double t = (t0 * f1 - t1 * f0) / (f1 - f0);
      if (!(t > t0 && t < t1)) t = 0.5 * (t0 + t1);
      const double ft = f(t);
      if (ft == 0.0) return t;
      if ((ft < 0) == (f0 < 0)) {
        t0 = t;
        f0 = ft;
        if (side == -1) f1 *= 0.5;
        side = -1;
      } else {
        t1 = t;
        f1 = ft;
        if (side == 1) f0 *= 0.5;
        side = 1;
      }
    }
    return 0.5 * (t0 + t1);
  }

  // The vertex on that edge: marching_cubes.cpp's, ε-clamped.
  void edge_vertex(const Index3& g, int axis, float out[3]) const {
    double t = crossing(g, axis);
    t = std::clamp(t, eps_, 1.0 - eps_);
    for (int a = 0; a < 3; ++a) {
      double w = L_.world(a, g[size_t(a)]);
      if (a == axis) w += t * L_.dx;
      out[a] = float(w);
    }
  }

  void node_grad(int64_t i, int64_t j, int64_t k, double g[3]) const {
    g[0] = 0.5 * (raw(i + 1, j, k) - raw(i - 1, j, k));
    g[1] = 0.5 * (raw(i, j + 1, k) - raw(i, j - 1, k));
    g[2] = 0.5 * (raw(i, j, k + 1) - raw(i, j, k - 1));
  }

  // The analytic gradient applies to the edge: no solid, or both nodes left unextended (the
  // crossing is then the fluid field's own).
  bool analytic_edge(const Index3& g, int axis) const {
    Index3 h = g;
    h[size_t(axis)] += 1;
    return both_nodes(g, h, raw_);
  }

  // Unit normal at the crossing of a lattice edge; false when degenerate. `analytic`: take the
  // batched analytic gradient (prepare) where it has one.
  bool edge_normal(const Index3& g, int axis, double t, double n[3], bool analytic = false) const {
    t = std::clamp(t, 0.0, 1.0);
    if (s_.gradient) {
      double w[3];
      for (int a = 0; a < 3; ++a) w[a] = L_.world(a, g[size_t(a)]) + (a == axis ? t * L_.dx : 0.0);
      if (s_.gradient(w, n) && normalise3(n)) return true;
    }
    Index3 h = g;
    h[size_t(axis)] += 1;
    if (s_.solid && !far_edge(g, h)) {  // the solid's normal where its term is the larger (−∇s)
      double w[3];
      for (int a = 0; a < 3; ++a) w[a] = L_.world(a, g[size_t(a)]) + (a == axis ? t * L_.dx : 0.0);
      if (solid_term(w) >= trilinear(w)) {
        s_.solid->gradient(w, n);
        for (int a = 0; a < 3; ++a) n[a] = -n[a];
        if (normalise3(n)) return true;
      }
    }
    if (analytic) {
      const uint64_t key = edge_key(g[0], g[1], g[2], axis);
      const auto it = std::lower_bound(akeys_.begin(), akeys_.end(), key);
      if (it != akeys_.end() && *it == key) {
        const float* a = &anorm_[3 * size_t(it - akeys_.begin())];
        for (int q = 0; q < 3; ++q) n[q] = double(a[q]);
        if (normalise3(n)) return true;
      }
    }
    double ga[3], gb[3];
    node_grad(g[0], g[1], g[2], ga);
    node_grad(h[0], h[1], h[2], gb);
    for (int a = 0; a < 3; ++a) n[a] = (1.0 - t) * ga[a] + t * gb[a];
    return normalise3(n);
  }

  // Hermite data (crossing points in cell-local units, unit normals) of the cell's edges in
  // `used`, ascending by cell edge id, skipping degenerate normals; returns their number.
  int hermite(const Index3& c, const bool used[12], double p[12][3], double n[12][3],
              bool analytic) const {
    int m = 0;
    for (int e = 0; e < 12; ++e) {
      if (!used[e]) continue;
      Index3 g;
      int axis;
      edge_node(c, e, g, axis);
      const double t = crossing(g, axis);
      if (!edge_normal(g, axis, t, n[m], analytic)) continue;
      for (int a = 0; a < 3; ++a) p[m][a] = double(g[size_t(a)] - c[size_t(a)]);
      p[m][axis] += std::clamp(t, 0.0, 1.0);
      ++m;
    }
    return m;
  }

  // The smallest cosine between two of the m normals, and that pair.
  static double widest(const double n[12][3], int m, int& ia, int& ib) {
    double cmin = 2.0;
    ia = ib = 0;
    for (int x = 0; x < m; ++x)
      for (int y = x + 1; y < m; ++y) {
        const double d = dot3(n[x], n[y]);
        if (d < cmin) {
          cmin = d;
          ia = x;
          ib = y;
        }
      }
    return cmin;
  }

  // Index of cell c among the cells [lo − 1, lo + count] of prepare (the owned cells and the
  // face neighbours the flips evaluate: the only cells evaluated).
  size_t cell_index(const Index3& c) const {
    size_t n = 0;
    for (int a = 2; a >= 0; --a) {
      const int64_t d = c[size_t(a)] - cells_lo_[size_t(a)];
      assert(d >= 0 && d < cells_n_[size_t(a)]);
      n = n * size_t(cells_n_[size_t(a)]) + size_t(d);
    }
    return n;
  }

  // Before any cell(): the cells [lo − 1, lo + count], and the batched analytic gradients:
  // every edge of the candidate cells (grid normals spreading beyond θ/2) among them,
  // evaluated in one call at their crossings. Which cells are candidates depends on each
  // cell's own nodes only, so every brick that evaluates a cell gives it the same normals;
  // returns the number of points evaluated.
  size_t prepare(const Index3& lo, const Index3& count) {
    for (int a = 0; a < 3; ++a) {
      cells_lo_[size_t(a)] = lo[size_t(a)] - 1;
      cells_n_[size_t(a)] = count[size_t(a)] + 2;
    }
    flags_.assign(size_t(cells_n_[0] * cells_n_[1] * cells_n_[2]), 0);
    if (!s_.gradients || !(s_.angle_deg > 0.0)) return 0;
    std::vector<uint64_t> keys;
    for (int64_t k = lo[2] - 1; k <= lo[2] + count[2]; ++k)
      for (int64_t j = lo[1] - 1; j <= lo[1] + count[1]; ++j)
        for (int64_t i = lo[0] - 1; i <= lo[0] + count[0]; ++i) {
          const Index3 c{i, j, k};
          const int cs = case_of(c);
          if (cs == 0 || cs == 255) continue;
          bool used[12] = {};
          const int8_t* tri = table_.tri[size_t(cs)].data();
          for (int q = 0; q < 3 * table_.count[size_t(cs)]; ++q) used[tri[q]] = true;
          double p[12][3], n[12][3];
          const int m = hermite(c, used, p, n, false);
          int ia, ib;
          if (m < 2 || !(widest(n, m, ia, ib) < cos_candidate_)) continue;
          flags_[cell_index(c)] |= kCandidate;
          for (int e = 0; e < 12; ++e) {
            if (!used[e]) continue;
            Index3 g;
            int axis;
            edge_node(c, e, g, axis);
            if (analytic_edge(g, axis)) keys.push_back(edge_key(g[0], g[1], g[2], axis));
          }
        }
    std::sort(keys.begin(), keys.end());
    keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
    std::vector<float> pos(3 * keys.size());
    for (size_t q = 0; q < keys.size(); ++q) {
      const Index3 g = edge_key_node(keys[q]);
      const int axis = edge_key_axis(keys[q]);
      const double t = std::clamp(crossing(g, axis), 0.0, 1.0);
      for (int a = 0; a < 3; ++a)
        pos[3 * q + size_t(a)] = float(L_.world(a, g[size_t(a)]) + (a == axis ? t * L_.dx : 0.0));
    }
    anorm_.assign(pos.size(), 0.0f);
    if (!keys.empty()) s_.gradients(pos, anorm_);
    akeys_ = std::move(keys);
    return akeys_.size();
  }

  // Cell c's evaluation (among prepare's cells), computed once: a feature cell's is kept, a
  // plain cell's is its case alone.
  CellEval cell(const Index3& c) {
    CellEval plain;
    plain.cs = case_of(c);
    if (plain.cs == 0 || plain.cs == 255 || !(s_.angle_deg > 0.0)) return plain;
    const size_t at = cell_index(c);
    uint8_t& f = flags_[at];
    if (f & kFeature) return features_.at(at);
    if (f & kEvaluated) return plain;
    const CellEval r = eval(c, plain.cs);
    f |= kEvaluated;
    if (r.feature) {
      f |= kFeature;
      features_.emplace(at, r);
    }
    return r;
  }

  // Cell c's Extended-MC data (case cs: neither empty nor full).
  CellEval eval(const Index3& c, int cs) const {
    CellEval r;
    r.cs = cs;
    const int nt = table_.count[size_t(r.cs)];
    const int8_t* tri = table_.tri[size_t(r.cs)].data();
    // One polygon: the triangles connected through shared cell edges.
    int parent[12];
    for (int e = 0; e < 12; ++e) parent[e] = e;
    auto find = [&](int e) {
      while (parent[e] != e) e = parent[e] = parent[parent[e]];
      return e;
    };
    for (int t = 0; t < nt; ++t) {
      const int r0 = find(tri[3 * t]);
      for (int q = 1; q < 3; ++q) {
        const int rq = find(tri[3 * t + q]);
        if (rq != r0) parent[rq] = r0;
      }
    }
    // Polygons numbered by first appearance in the table's triangles.
    int ncomp = 0, root_of[4] = {-1, -1, -1, -1};
    for (int e = 0; e < 12; ++e) r.comp_of[e] = -1;
    for (int q = 0; q < 3 * nt; ++q) {
      const int root = find(tri[q]);
      int k = 0;
      while (k < ncomp && root_of[k] != root) ++k;
      if (k == ncomp) root_of[ncomp++] = root;
      r.comp_of[tri[q]] = int8_t(k);
    }
    bool analytic = false;
    if (s_.gradients && !akeys_.empty()) {
      // A candidate cell (grid spread over all its edges beyond θ/2, prepare's test) takes the
      // analytic normals; any other stays plain, whatever its neighbours' edges hold.
      if (!(flags_[cell_index(c)] & kCandidate)) return r;
      analytic = true;
    }
    // Each polygon on its own (KBSS01): the first whose normals spread beyond the angle gets
    // the cell's feature vertex (one key per cell), the others stay plain marching cubes.
    for (int k = 0; k < ncomp; ++k)
      if (feature_polygon(c, r, k, analytic)) break;
    return r;
  }

  // Extended MC on polygon k of cell c (its edges: r.comp_of == k): sets r's feature fields
  // and returns true when its normals spread beyond the angle.
  bool feature_polygon(const Index3& c, CellEval& r, int k, bool analytic) const {
    const int nt = table_.count[size_t(r.cs)];
    const int8_t* tri = table_.tri[size_t(r.cs)].data();
    // Hermite data of the polygon's edges, in cell-local units (Δx, origin at the cell corner).
    bool used[12] = {};
    for (int e = 0; e < 12; ++e) used[e] = r.comp_of[e] == k;
    double p[12][3], n[12][3];
    const int m = hermite(c, used, p, n, analytic);
    if (m < 2) return false;
    // The widest pair of normals.
    int ia = 0, ib = 0;
    const double cmin = widest(n, m, ia, ib);
    if (!(cmin < cos_sharp_)) return false;
    double ns[3] = {n[ia][1] * n[ib][2] - n[ia][2] * n[ib][1],
                    n[ia][2] * n[ib][0] - n[ia][0] * n[ib][2],
                    n[ia][0] * n[ib][1] - n[ia][1] * n[ib][0]};
    bool corner = true;
    if (normalise3(ns)) {
      double cmax = 0.0;
      for (int x = 0; x < m; ++x) cmax = std::max(cmax, std::fabs(dot3(ns, n[x])));
      corner = !(cmax < sin_sharp_);
    }
    // QEF about the mass point: minimise Σ (n_iᵀ(x − p_i))², pseudo-inverse of Σ n nᵀ truncated
    // to rank 2 on an edge (the free direction along the crease stays at the mass point).
    double mp[3] = {0, 0, 0};
    for (int x = 0; x < m; ++x)
      for (int a = 0; a < 3; ++a) mp[a] += p[x][a];
    for (int a = 0; a < 3; ++a) mp[a] /= double(m);
    double A[3][3] = {}, b[3] = {0, 0, 0};
    for (int x = 0; x < m; ++x) {
      double d[3] = {p[x][0] - mp[0], p[x][1] - mp[1], p[x][2] - mp[2]};
      const double nd = dot3(n[x], d);
      for (int i = 0; i < 3; ++i) {
        b[i] += n[x][i] * nd;
        for (int j = 0; j < 3; ++j) A[i][j] += n[x][i] * n[x][j];
      }
    }
    double w[3], V[3][3];
    jacobi3(A, V, w);
    const int rank = corner ? 3 : 2;
    double x[3] = {mp[0], mp[1], mp[2]};
    for (int k = 0; k < rank; ++k) {
      if (!(w[k] > 1e-3 * w[0])) break;  // truncate small singular values (σ² relative)
      double vk[3] = {V[0][k], V[1][k], V[2][k]};
      const double f = dot3(vk, b) / w[k];
      for (int a = 0; a < 3; ++a) x[a] += f * vk[a];
    }
    for (int a = 0; a < 3; ++a) {
      const double f = std::clamp(std::isfinite(x[a]) ? x[a] : mp[a], eps_, 1.0 - eps_);
      r.F[a] = float(L_.world(a, c[size_t(a)]) + f * L_.dx);
    }
    // The polygon's boundary: directed triangle edges whose reverse is not in the polygon.
    for (int t = 0; t < nt; ++t)
      for (int q = 0; q < 3 && r.comp_of[tri[3 * t]] == k; ++q) {
        const int8_t ea = tri[3 * t + q], eb = tri[3 * t + (q + 1) % 3];
        bool inner = false;
        for (int u = 0; u < nt && !inner; ++u)
          for (int v = 0; v < 3; ++v)
            if (tri[3 * u + v] == eb && tri[3 * u + (v + 1) % 3] == ea) inner = true;
        if (!inner) {
          r.bnd[2 * r.boundary] = ea;
          r.bnd[2 * r.boundary + 1] = eb;
          ++r.boundary;
        }
      }
    r.feature = true;
    r.comp = int8_t(k);
    return true;
  }

  // The face (axis u, side s) both cell edges lie on; false if none.
  bool common_face(int ea, int eb, int& u, int& side) const {
    const mc::EdgeDef& a = table_.edge[size_t(ea)];
    const mc::EdgeDef& b = table_.edge[size_t(eb)];
    for (u = 0; u < 3; ++u) {
      if (a.axis == u || b.axis == u) continue;
      const int sa = (a.lower >> u) & 1, sb = (b.lower >> u) & 1;
      if (sa == sb) {
        side = sa;
        return true;
      }
    }
    return false;
  }

  // Sign changes on the cell's face (u, side): 2 = the face holds exactly one segment.
  int face_crossings(int cs, int u, int side) const {
    int count = 0;
    for (int e = 0; e < 12; ++e) {
      const mc::EdgeDef& d = table_.edge[size_t(e)];
      if (d.axis == u || ((d.lower >> u) & 1) != side) continue;
      const int hi = d.lower | (1 << d.axis);
      count += ((cs >> d.lower) & 1) != ((cs >> hi) & 1);
    }
    return count;
  }

  uint64_t edge_vertex_key(const Index3& c, int e) const {
    Index3 g;
    int axis;
    edge_node(c, e, g, axis);
    return edge_key(g[0], g[1], g[2], axis);
  }

  const mc::CaseTable& table() const { return table_; }

 private:
  const Lattice& L_;
  const NodeBox& box_;
  std::span<const float> phi_;
  float iso_;
  double eps_;
  const SharpFeatureSettings& s_;
  const mc::CaseTable& table_;
  int64_t nx_, ny_, nz_;
  double cos_sharp_, sin_sharp_, cos_candidate_;
  std::vector<float> cut_;     // with a solid: the cut node values
  std::vector<uint8_t> far_;   // with a solid: node more than Δx from it
  std::vector<uint8_t> raw_;   // with a solid: node at least the extension from it (unchanged)
  std::vector<uint8_t> below_;  // per node: the value meshed is below iso
  std::vector<uint64_t> akeys_;  // edges with a batched analytic gradient, ascending
  std::vector<float> anorm_;     // their unit normals, 3 per key
  static constexpr uint8_t kCandidate = 1, kEvaluated = 2, kFeature = 4;
  Index3 cells_lo_{0, 0, 0}, cells_n_{0, 0, 0};  // prepare's cells
  std::vector<uint8_t> flags_;                   // per prepare's cell: k* bits
  std::unordered_map<size_t, CellEval> features_;  // the feature cells evaluated, by cell_index
};

}  // namespace

size_t count_feature_vertices(const BrickMesh& mesh) {
  size_t n = 0;
  for (uint64_t k : mesh.keys) n += is_feature_key(k);
  return n;
}

void march_cubes_sharp(const Lattice& lattice, const NodeBox& box, std::span<const float> phi,
                       const Index3& cell_lo, const Index3& cell_count,
                       const MeshingSettings& settings, const SharpFeatureSettings& sharp,
                       BrickMesh& out) {
  out.clear();
  assert(int64_t(phi.size()) == box.count());
  Extractor ex(lattice, box, phi, settings, sharp);
  ex.prepare(cell_lo, cell_count);
  const mc::CaseTable& table = ex.table();
  std::vector<uint64_t> corners;  // vertex keys, 3 per triangle
  struct Feature {
    uint64_t key;
    float p[3];
  };
  std::vector<Feature> features;
  for (int64_t k = 0; k < cell_count[2]; ++k)
    for (int64_t j = 0; j < cell_count[1]; ++j)
      for (int64_t i = 0; i < cell_count[0]; ++i) {
        const Index3 c{cell_lo[0] + i, cell_lo[1] + j, cell_lo[2] + k};
        const CellEval ce = ex.cell(c);
        if (ce.cs == 0 || ce.cs == 255) continue;
        // Plain marching cubes: a plain cell's triangles, a feature cell's other polygons.
        const int8_t* tri = table.tri[size_t(ce.cs)].data();
        for (int t = 0; t < table.count[size_t(ce.cs)]; ++t)
          if (!ce.feature || ce.comp_of[tri[3 * t]] != ce.comp)
            for (int q = 0; q < 3; ++q) corners.push_back(ex.edge_vertex_key(c, tri[3 * t + q]));
        if (!ce.feature) continue;
        const uint64_t fk = edge_key(c[0], c[1], c[2], kFeatureAxis);
        features.push_back({fk, {ce.F[0], ce.F[1], ce.F[2]}});
        for (int q = 0; q < ce.boundary; ++q) {
          const int ea = ce.bnd[2 * q], eb = ce.bnd[2 * q + 1];
          const uint64_t ka = ex.edge_vertex_key(c, ea);
          uint64_t third = ex.edge_vertex_key(c, eb);
          int u, side;
          // Flip: the fan edge (a, b) on a face with one segment whose other cell is a
          // feature cell too becomes the edge between the two feature vertices. Both cells
          // decide alike (the test is symmetric), each emitting its half (F_C, a, F_D).
          if (ex.common_face(ea, eb, u, side) && ex.face_crossings(ce.cs, u, side) == 2) {
            Index3 d = c;
            d[size_t(u)] += side ? 1 : -1;
            const CellEval de = ex.cell(d);
            // The segment's polygon in d must be d's feature polygon (the test is symmetric).
            bool same = false;
            for (int e = 0; e < 12 && de.feature; ++e)
              if (de.comp_of[e] == de.comp && ex.edge_vertex_key(d, e) == ka) same = true;
            if (same) {
              third = edge_key(d[0], d[1], d[2], kFeatureAxis);
              features.push_back({third, {de.F[0], de.F[1], de.F[2]}});
            }
          }
          corners.push_back(fk);
          corners.push_back(ka);
          corners.push_back(third);
        }
      }
  if (corners.empty()) return;
  std::vector<uint64_t> keys = corners;
  std::sort(keys.begin(), keys.end());
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  std::sort(features.begin(), features.end(),
            [](const Feature& a, const Feature& b) { return a.key < b.key; });
  out.keys = keys;
  out.positions.resize(keys.size() * 3);
  size_t f = 0;
  for (size_t v = 0; v < keys.size(); ++v) {
    const int axis = edge_key_axis(keys[v]);
    if (axis == kFeatureAxis) {
      while (features[f].key != keys[v]) ++f;
      for (int a = 0; a < 3; ++a) out.positions[3 * v + a] = features[f].p[a];
    } else {
      ex.edge_vertex(edge_key_node(keys[v]), axis, &out.positions[3 * v]);
    }
  }
  out.triangles.resize(corners.size());
  for (size_t q = 0; q < corners.size(); ++q)
    out.triangles[q] =
        uint32_t(std::lower_bound(keys.begin(), keys.end(), corners[q]) - keys.begin());
}

}  // namespace surfstream
