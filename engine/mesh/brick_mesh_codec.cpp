// Compact raw-mesh encoding. See brick_mesh_codec.h.
#include "engine/mesh/brick_mesh_codec.h"

#include <algorithm>
#include <cstdint>
#include <cstring>

#include "engine/error.h"

namespace surfstream {
namespace {

void put_varint(std::vector<uint8_t>& out, uint64_t v) {
  while (v >= 0x80) {
    out.push_back(uint8_t(v) | 0x80);
    v >>= 7;
  }
  out.push_back(uint8_t(v));
}

void put_floats(std::vector<uint8_t>& out, const float* f, size_t n) {
  const size_t at = out.size();
  out.resize(at + 4 * n);
  if (n) std::memcpy(out.data() + at, f, 4 * n);
}

[[noreturn]] void corrupt() { throw Error(Stage::mesh, "corrupt raw mesh record"); }

/// One varint from [p, end), the one-byte case first; a value past end (or over 64 bits) is a
/// corrupt record.
inline uint64_t next_varint(const uint8_t*& p, const uint8_t* end) {
  if (p < end && *p < 0x80) return *p++;
  uint64_t v = 0;
  for (int shift = 0; shift < 64; shift += 7) {
    if (p >= end) corrupt();
    const uint8_t b = *p++;
    v |= uint64_t(b & 0x7f) << shift;
    if (!(b & 0x80)) return v;
  }
  corrupt();
}

struct Reader {
  std::span<const uint8_t> in;
  size_t at = 0;
  uint64_t varint() {
    const uint8_t* p = in.data() + at;
    const uint64_t v = next_varint(p, in.data() + in.size());
    at = size_t(p - in.data());
    return v;
  }
  void floats(float* f, size_t n) {
    if (n > (in.size() - at) / 4) corrupt();
    if (n) std::memcpy(f, in.data() + at, 4 * n);
    at += 4 * n;
  }
};

/// One triangle's three corners from [p, end): canonical triangles (kCanonical: flags bit 2)
/// as the first corner delta-coded against the previous triangle's first corner and the others
/// against it; any other order (marching cubes' cell order) as the smallest corner against the
/// previous triangle's smallest one (zigzag, times 3 plus the corner's position in the triangle)
/// and the next two corners in cyclic order against it. `first`: the previous triangle's first
/// (smallest) corner. The caller checks the corners against the vertex count.
template <bool kCanonical>
inline void next_triangle(const uint8_t*& p, const uint8_t* end, uint32_t& first, uint32_t* c) {
  if constexpr (kCanonical) {
    c[0] = first = uint32_t(first + next_varint(p, end));
    c[1] = uint32_t(c[0] + next_varint(p, end));
    c[2] = uint32_t(c[0] + next_varint(p, end));
  } else {
    const uint64_t v = next_varint(p, end);
    const uint32_t rot = uint32_t(v % 3), z = uint32_t(v / 3);
    const uint32_t cm = first + ((z & 1) ? ~(z >> 1) : (z >> 1));  // + zigzag⁻¹, mod 2³²
    first = cm;
    const uint32_t e1 = cm + uint32_t(next_varint(p, end));
    const uint32_t e2 = cm + uint32_t(next_varint(p, end));
    // c[rot] = cm, c[rot + 1] = e1, c[rot + 2] = e2 (mod 3), as selects: a store at a variable
    // index followed by loads of the corners stalls store forwarding.
    c[0] = rot == 0 ? cm : rot == 1 ? e2 : e1;
    c[1] = rot == 0 ? e1 : rot == 1 ? cm : e2;
    c[2] = rot == 0 ? e2 : rot == 1 ? e1 : cm;
  }
}

/// The whole decode's triangle loop: `count` triangles from [p, end) into out, each corner one
/// of the record's nv vertices.
template <bool kCanonical>
void read_triangles(const uint8_t*& p, const uint8_t* end, size_t count, uint32_t nv,
                    uint32_t* out) {
  uint32_t first = 0;
  for (size_t t = 0; t < count; ++t, out += 3) {
    next_triangle<kCanonical>(p, end, first, out);
    if (out[0] >= nv || out[1] >= nv || out[2] >= nv) corrupt();
  }
}

/// The cut's triangle loop (append_brick_mesh_cut): reads `count` triangles from [p, end) as
/// next_triangle does, keeps those whose corners all lie in the window [v0, v0 + nk) and pass
/// the box test on the window's flags fl (bit 3 of all three, bits 0–2 of any), writes them
/// renumbered to the window into out, marks their corners with used_bit. Returns the kept
/// count. Corners outside [0, nv) are a corrupt record.
template <bool kCanonical>
size_t cut_triangles(const uint8_t*& p, const uint8_t* end, size_t count, uint32_t first,
                     uint32_t nv, uint32_t v0, uint32_t nk, uint32_t* fl, uint32_t used_bit,
                     uint32_t* out) {
  uint32_t* o = out;
  for (size_t t = 0; t < count; ++t) {
    uint32_t c[3];
    next_triangle<kCanonical>(p, end, first, c);
    if (c[0] >= nv || c[1] >= nv || c[2] >= nv) corrupt();
    // A corner outside the window (wraps to >= nk): the triangle lies outside the box.
    const uint32_t a0 = c[0] - v0, a1 = c[1] - v0, a2 = c[2] - v0;
    if (a0 >= nk || a1 >= nk || a2 >= nk) continue;
    const uint32_t f0 = fl[a0], f1 = fl[a1], f2 = fl[a2];
    if (!(f0 & f1 & f2 & 8u) || ((f0 | f1 | f2) & 7u) != 7u) continue;
    o[0] = a0;
    o[1] = a1;
    o[2] = a2;
    o += 3;
    fl[a0] |= used_bit;
    fl[a1] |= used_bit;
    fl[a2] |= used_bit;
  }
  return size_t(o - out) / 3;
}

/// The two off-axis coordinates marching cubes writes for an edge key.
float node_coord(const Lattice& lattice, uint64_t key, int a) {
  return float(lattice.world(a, edge_key_node(key)[a]));
}

}  // namespace

void encode_brick_mesh(const Lattice& lattice, const BrickMesh& m, std::span<const float> extra,
                       std::vector<uint8_t>& out) {
  out.clear();
  const size_t nv = m.vertex_count(), nt = m.triangle_count();
  bool compact = true;
  for (size_t v = 0; v < nv && compact; ++v) {
    const int axis = edge_key_axis(m.keys[v]);
    if (axis > 2) compact = false;  // a feature vertex: three coordinates stored
    for (int a = 0; a < 3; ++a)
      if (a != axis && m.positions[3 * v + a] != node_coord(lattice, m.keys[v], a)) compact = false;
  }
  bool canonical = true;
  for (size_t t = 0; t < nt && canonical; ++t) {
    const uint32_t* c = &m.triangles[3 * t];
    canonical = c[0] < c[1] && c[0] < c[2] && (t == 0 || c[0] >= m.triangles[3 * t - 3]);
  }
  // Keys and triangles are encoded apart first: the header carries a z-plane index into both
  // streams (see decode_brick_mesh_cut). tz(t): the smallest node z over triangle t's corners.
  // Per plane z_p = zmin + p: V = the first vertex with z >= z_p (its key's byte offset and the
  // key before it); Tlo = the first triangle whose running max of tz reaches z_p (its byte
  // offset and the smallest corner before it, for canonical deltas); Thi = the first triangle
  // from which on every tz is >= z_p; C = 1 + the largest corner of the triangles with
  // tz <= z_p. Valid for any triangle order; marching cubes' cell order makes it tight.
  const bool indexed = nv > 0;
  std::vector<uint8_t> keys_buf, tris_buf;
  int64_t zmin = 0;
  size_t planes = 0;
  std::vector<uint64_t> v_at, key_off, key_prev, t_lo, tri_off, tri_prev, t_hi, c_max;
  if (indexed) {
    zmin = edge_key_node(m.keys.front())[2];
    planes = size_t(edge_key_node(m.keys.back())[2] - zmin + 1);
  }
  uint64_t prev = 0;
  for (size_t v = 0; v < nv; ++v) {
    if (indexed) {
      const int64_t z = edge_key_node(m.keys[v])[2];
      while (int64_t(v_at.size()) <= z - zmin) {  // the planes up to z start at v
        v_at.push_back(v);
        key_off.push_back(keys_buf.size());
        key_prev.push_back(prev);
      }
    }
    put_varint(keys_buf, m.keys[v] - prev);
    prev = m.keys[v];
  }
  std::vector<int64_t> tz;
  if (indexed) {
    tz.resize(nt);
    c_max.assign(planes, 0);
    for (size_t t = 0; t < nt; ++t) {
      const uint32_t* c = &m.triangles[3 * t];
      int64_t z = INT64_MAX;
      uint64_t cm = 0;
      for (int k = 0; k < 3; ++k) {
        z = std::min(z, edge_key_node(m.keys[c[k]])[2]);
        cm = std::max<uint64_t>(cm, uint64_t(c[k]) + 1);
      }
      tz[t] = z - zmin;  // in [0, planes)
      c_max[size_t(tz[t])] = std::max(c_max[size_t(tz[t])], cm);
    }
    for (size_t p = 1; p < planes; ++p) c_max[p] = std::max(c_max[p], c_max[p - 1]);
    // Thi from the suffix minima (non-decreasing in t).
    std::vector<int64_t> suffix(nt);
    int64_t low = INT64_MAX;
    for (size_t t = nt; t-- > 0;) suffix[t] = low = std::min(low, tz[t]);
    t_hi.resize(planes);
    size_t t = 0;
    for (size_t p = 0; p < planes; ++p) {
      while (t < nt && suffix[t] < int64_t(p)) ++t;
      t_hi[p] = t;
    }
  }
  uint32_t first = 0;
  int64_t running = -1;
  for (size_t t = 0; t < nt; ++t) {
    const uint32_t* c = &m.triangles[3 * t];
    if (indexed) {
      running = std::max(running, tz[t]);
      while (int64_t(t_lo.size()) <= running) {  // the planes up to the running max start at t
        t_lo.push_back(t);
        tri_off.push_back(tris_buf.size());
        tri_prev.push_back(first);
      }
    }
    if (canonical) {
      put_varint(tris_buf, c[0] - first);
      first = c[0];
      put_varint(tris_buf, c[1] - c[0]);
      put_varint(tris_buf, c[2] - c[0]);
    } else {
      // The smallest corner (the first of equal ones) and its position; the triangle's corner
      // order is kept: the decoder puts the two others back after it in cyclic order.
      const int rot = c[0] <= c[1] ? (c[0] <= c[2] ? 0 : 2) : (c[1] <= c[2] ? 1 : 2);
      const uint32_t cm = c[rot];
      const uint32_t d = cm - first;  // mod 2³², zigzag: small for nearby cells
      const uint32_t z = (d << 1) ^ uint32_t(int32_t(d) >> 31);
      put_varint(tris_buf, uint64_t(z) * 3 + uint64_t(rot));
      put_varint(tris_buf, c[(rot + 1) % 3] - cm);
      put_varint(tris_buf, c[(rot + 2) % 3] - cm);
      first = cm;
    }
  }
  while (indexed && t_lo.size() < planes) {
    t_lo.push_back(nt);
    tri_off.push_back(tris_buf.size());
    tri_prev.push_back(first);
  }
  put_varint(out, nv);
  put_varint(out, nt);
  put_varint(out, (compact ? 1u : 0u) | (canonical ? 2u : 0u) | (m.normals.empty() ? 0u : 4u) |
                      (extra.empty() ? 0u : 8u) | (m.attributes.empty() ? 0u : 16u) |
                      (indexed ? 32u : 0u));
  if (indexed) {
    put_varint(out, keys_buf.size());
    put_varint(out, tris_buf.size());
    put_varint(out, uint64_t(zmin + kEdgeKeyBias));
    put_varint(out, planes);
    for (size_t i = 0; i < planes; ++i) {
      put_varint(out, v_at[i] - (i ? v_at[i - 1] : 0));
      put_varint(out, key_off[i] - (i ? key_off[i - 1] : 0));
      put_varint(out, key_prev[i]);
      put_varint(out, t_lo[i] - (i ? t_lo[i - 1] : 0));
      put_varint(out, tri_off[i] - (i ? tri_off[i - 1] : 0));
      put_varint(out, tri_prev[i]);
      put_varint(out, t_hi[i] - (i ? t_hi[i - 1] : 0));
      put_varint(out, c_max[i] - (i ? c_max[i - 1] : 0));
    }
  }
  out.insert(out.end(), keys_buf.begin(), keys_buf.end());
  if (compact) {
    for (size_t v = 0; v < nv; ++v) put_floats(out, &m.positions[3 * v + edge_key_axis(m.keys[v])], 1);
  } else {
    put_floats(out, m.positions.data(), m.positions.size());
  }
  out.insert(out.end(), tris_buf.begin(), tris_buf.end());
  if (!m.normals.empty()) put_floats(out, m.normals.data(), m.normals.size());
  if (!extra.empty()) put_floats(out, extra.data(), extra.size());
  if (!m.attributes.empty()) {  // vertex attributes: count, then name, components, raw floats
    put_varint(out, m.attributes.size());
    for (const VertexAttribute& a : m.attributes) {
      put_varint(out, a.name.size());
      for (char ch : a.name) put_varint(out, uint8_t(ch));
      put_varint(out, uint64_t(a.components));
      put_floats(out, a.values.data(), a.values.size());
    }
  }
}

void decode_brick_mesh(const Lattice& lattice, std::span<const uint8_t> in, BrickMesh& m,
                       std::vector<float>& extra) {
  Reader r{in};
  const uint64_t nv = r.varint(), nt = r.varint(), flags = r.varint();
  // Every vertex and triangle takes at least one byte.
  if (nv > in.size() || nt > in.size()) corrupt();
  if (flags & 32) {  // the z-plane index (decode_brick_mesh_cut): skipped
    r.varint();
    r.varint();
    r.varint();
    const uint64_t planes = r.varint();
    if (planes > in.size()) corrupt();
    for (uint64_t p = 0; p < 8 * planes; ++p) r.varint();
  }
  m.keys.resize(nv);
  m.positions.resize(3 * nv);
  m.triangles.resize(3 * nt);
  uint64_t prev = 0;
  for (size_t v = 0; v < nv; ++v) {
    m.keys[v] = prev = prev + r.varint();
    // An edge runs along x, y or z; axis 3 keys a cell's feature vertex (sharp_features.h),
    // stored with all three coordinates.
    if (edge_key_axis(prev) > 2 && (flags & 1)) corrupt();
  }
  if (flags & 1) {
    for (size_t v = 0; v < nv; ++v) {
      const int axis = edge_key_axis(m.keys[v]);
      for (int a = 0; a < 3; ++a)
        if (a != axis) m.positions[3 * v + a] = node_coord(lattice, m.keys[v], a);
      r.floats(&m.positions[3 * v + axis], 1);
    }
  } else {
    r.floats(m.positions.data(), 3 * nv);
  }
  {
    const uint8_t* p = in.data() + r.at;
    const uint8_t* const end = in.data() + in.size();
    if (flags & 2) read_triangles<true>(p, end, nt, uint32_t(nv), m.triangles.data());
    else read_triangles<false>(p, end, nt, uint32_t(nv), m.triangles.data());
    r.at = size_t(p - in.data());
  }
  m.normals.resize(flags & 4 ? 3 * nv : 0);
  r.floats(m.normals.data(), m.normals.size());
  extra.resize(flags & 8 ? nv : 0);
  r.floats(extra.data(), extra.size());
  m.attributes.clear();
  if (flags & 16) {
    const uint64_t na = r.varint();
    if (na > 64) corrupt();
    m.attributes.resize(na);
    for (VertexAttribute& a : m.attributes) {
      const uint64_t len = r.varint();
      if (len > 256) corrupt();
      a.name.clear();
      for (uint64_t k = 0; k < len; ++k) a.name.push_back(char(r.varint()));
      const uint64_t comps = r.varint();
      if (comps == 0 || comps > 16 || comps * nv > in.size()) corrupt();
      a.components = int(comps);
      a.values.resize(comps * nv);
      r.floats(a.values.data(), a.values.size());
    }
  }
  if (r.at != in.size()) corrupt();
}

void decode_brick_mesh_cut(const Lattice& lattice, std::span<const uint8_t> in, const Index3& lo,
                           const Index3& hi, bool normals, bool with_extra, BrickMesh& m,
                           std::vector<float>& extra, BrickMeshCutScratch& scratch) {
  m.clear();
  extra.clear();
  const unsigned has = append_brick_mesh_cut(lattice, in, lo, hi, normals, with_extra, m, extra,
                                             scratch);
  if (!(has & 1)) m.normals.clear();
  if (!(has & 2)) extra.clear();
}

unsigned append_brick_mesh_cut(const Lattice& lattice, std::span<const uint8_t> in,
                               const Index3& lo, const Index3& hi, bool normals, bool with_extra,
                               BrickMesh& m, std::vector<float>& extra,
                               BrickMeshCutScratch& scratch) {
  Reader r{in};
  const uint64_t nv = r.varint(), nt = r.varint(), flags = r.varint();
  if (nv > in.size() || nt > in.size()) corrupt();
  const size_t v_base = m.keys.size(), t_base = m.triangles.size();
  // The vertices [v0, v1) and triangles [t0, t1) that can hold a kept triangle, starting at
  // key byte k_at (previous key k_prev) and triangle byte t_at (previous first corner t_prev).
  // A kept triangle has every corner at z >= lo_z and its smallest corner z (tz) <= hi_z: with
  // the z-plane index only the keys from lo_z's plane to the largest corner of the triangles
  // with tz <= hi_z, and the triangles from the first whose running max of tz reaches lo_z to
  // the first from which on every tz exceeds hi_z, are read.
  uint64_t v0 = 0, v1 = nv, t0 = 0, t1 = nt, k_prev = 0, t_prev = 0;
  size_t keys_at = 0, keys_bytes = 0, tris_bytes = 0, k_at = 0, t_at = 0;
  const bool indexed = flags & 32;
  if (indexed) {
    keys_bytes = r.varint();
    tris_bytes = r.varint();
    const int64_t zmin = int64_t(r.varint()) - kEdgeKeyBias;
    const uint64_t planes = r.varint();
    if (planes > in.size() || keys_bytes > in.size() || tris_bytes > in.size()) corrupt();
    // Per plane (see encode_brick_mesh): from the plane of lo_z on the vertices and the
    // triangles can matter; the triangles end at Thi of hi_z + 1, the vertices at C of hi_z.
    const int64_t p_lo = lo[2] - zmin, p_end = hi[2] + 1 - zmin, p_c = hi[2] - zmin;
    if (p_lo >= int64_t(planes)) v0 = nv, t0 = nt, k_at = keys_bytes, t_at = tris_bytes;
    if (p_end <= 0) t1 = 0;
    if (p_c < 0) v1 = 0;
    uint64_t v = 0, ko = 0, t = 0, to = 0, th = 0, cm = 0;
    for (uint64_t i = 0; i < planes; ++i) {
      v += r.varint();
      ko += r.varint();
      const uint64_t kp = r.varint();
      t += r.varint();
      to += r.varint();
      const uint64_t tp = r.varint();
      th += r.varint();
      cm += r.varint();
      const int64_t pi = int64_t(i);
      if (pi == std::max<int64_t>(p_lo, 0) && p_lo < int64_t(planes))
        v0 = v, k_at = ko, k_prev = kp, t0 = t, t_at = to, t_prev = tp;
      if (pi == p_end) t1 = th;
      if (pi == p_c) v1 = cm;
    }
    if (v1 < v0) v1 = v0;
    if (t1 < t0) t1 = t0;
    if (v1 > nv || t1 > nt || k_at > keys_bytes || t_at > tris_bytes) corrupt();
    keys_at = r.at;
  }
  // Per vertex: bit a (a < 3) = its node is <= hi[a]; bit 3 = its node is >= lo on every axis.
  // A triangle's smallest node per axis is >= lo when all three are, <= hi when one is.
  std::vector<uint64_t>& keys = scratch.keys;
  std::vector<uint32_t>& fl = scratch.flags;
  const size_t nk = size_t(v1 - v0);
  keys.resize(nk);
  fl.resize(nk);
  if (indexed) r.at = keys_at + k_at;
  uint64_t prev = k_prev;
  for (size_t i = 0; i < nk; ++i) {
    keys[i] = prev = prev + r.varint();
    if (edge_key_axis(prev) > 2 && (flags & 1)) corrupt();  // as decode_brick_mesh
    const Index3 n = edge_key_node(prev);
    uint32_t f = (n[0] >= lo[0] && n[1] >= lo[1] && n[2] >= lo[2]) ? 8u : 0u;
    for (int a = 0; a < 3; ++a) f |= n[a] <= hi[a] ? 1u << a : 0u;
    fl[i] = f;
  }
  const bool compact = flags & 1;
  if (indexed) {
    if (r.at > keys_at + keys_bytes) corrupt();
    r.at = keys_at + keys_bytes;
  }
  const size_t pos_at = r.at, pos_bytes = (compact ? 4 : 12) * size_t(nv);
  if (pos_bytes > in.size() - r.at) corrupt();
  r.at += pos_bytes;
  const size_t tris_at = r.at;
  if (indexed) {
    if (tris_bytes > in.size() - r.at) corrupt();
    r.at = tris_at + t_at;
  }
  constexpr uint32_t kUsed = 16;
  {
    // Room for every triangle read, cut back to the kept ones (the capacity is a transient of
    // the caller's arrays).
    const size_t count = size_t(t1 - t0);
    m.triangles.resize(t_base + 3 * count);
    const uint8_t* p = in.data() + r.at;
    const uint8_t* const end = in.data() + in.size();
    const uint32_t first = uint32_t(t_prev);
    const size_t kept =
        (flags & 2) ? cut_triangles<true>(p, end, count, first, uint32_t(nv), uint32_t(v0),
                                          uint32_t(nk), fl.data(), kUsed,
                                          m.triangles.data() + t_base)
                    : cut_triangles<false>(p, end, count, first, uint32_t(nv), uint32_t(v0),
                                           uint32_t(nk), fl.data(), kUsed,
                                           m.triangles.data() + t_base);
    m.triangles.resize(t_base + 3 * kept);
    r.at = size_t(p - in.data());
  }
  if (indexed) {
    if (r.at > tris_at + tris_bytes) corrupt();
    r.at = tris_at + tris_bytes;
  }
  const size_t nrm_at = r.at, nrm_bytes = flags & 4 ? 12 * size_t(nv) : 0;
  if (nrm_bytes > in.size() - r.at) corrupt();
  r.at += nrm_bytes;
  const size_t ext_at = r.at, ext_bytes = flags & 8 ? 4 * size_t(nv) : 0;
  if (ext_bytes > in.size() - r.at) corrupt();
  r.at += ext_bytes;
  if (flags & 16) {  // attributes: checked and skipped
    const uint64_t na = r.varint();
    if (na > 64) corrupt();
    for (uint64_t i = 0; i < na; ++i) {
      const uint64_t len = r.varint();
      if (len > 256) corrupt();
      for (uint64_t k = 0; k < len; ++k) r.varint();
      const uint64_t comps = r.varint();
      if (comps == 0 || comps > 16 || comps * nv > in.size()) corrupt();
      if (4 * comps * nv > in.size() - r.at) corrupt();
      r.at += 4 * comps * nv;
    }
  }
  if (r.at != in.size()) corrupt();
  const bool with_normals = normals && (flags & 4);
  const bool has_extra = with_extra && (flags & 8);
  // The kept vertices, ascending, each array sized once (asked-for arrays the record lacks are
  // zero-filled, so that they stay aligned with the keys).
  size_t used = 0;
  for (size_t i = 0; i < nk; ++i) used += (fl[i] & kUsed) != 0;
  m.keys.resize(v_base + used);
  m.positions.resize(3 * (v_base + used));
  if (normals) m.normals.resize(3 * (v_base + used), 0.0f);
  if (with_extra) extra.resize(v_base + used, 0.0f);
  uint32_t at = uint32_t(v_base);
  const uint8_t* base = in.data();
  for (size_t i = 0; i < nk; ++i) {
    if (!(fl[i] & kUsed)) continue;
    const size_t v = v0 + i;
    fl[i] = at;
    const uint64_t key = keys[i];
    m.keys[at] = key;
    float* p = &m.positions[3 * size_t(at)];
    if (compact) {
      const int axis = edge_key_axis(key);
      for (int a = 0; a < 3; ++a)
        if (a != axis) p[a] = node_coord(lattice, key, a);
      std::memcpy(&p[axis], base + pos_at + 4 * v, 4);
    } else {
      std::memcpy(p, base + pos_at + 12 * v, 12);
    }
    if (with_normals) std::memcpy(&m.normals[3 * size_t(at)], base + nrm_at + 12 * v, 12);
    if (has_extra) std::memcpy(&extra[at], base + ext_at + 4 * v, 4);
    ++at;
  }
  for (size_t c = t_base; c < m.triangles.size(); ++c) m.triangles[c] = fl[m.triangles[c]];
  return (with_normals ? 1u : 0u) | (has_extra ? 2u : 0u);
}

}  // namespace surfstream
