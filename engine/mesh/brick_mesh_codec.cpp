// Compact raw-mesh encoding. See brick_mesh_codec.h.
#include "engine/mesh/brick_mesh_codec.h"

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

struct Reader {
  std::span<const uint8_t> in;
  size_t at = 0;
  [[noreturn]] static void bad() { throw Error(Stage::mesh, "corrupt raw mesh record"); }
  uint64_t varint() {
    uint64_t v = 0;
    for (int shift = 0; shift < 64; shift += 7) {
      if (at >= in.size()) bad();
      const uint8_t b = in[at++];
      v |= uint64_t(b & 0x7f) << shift;
      if (!(b & 0x80)) return v;
    }
    bad();
  }
  /// varint() with the common one-byte case first.
  uint64_t small() {
    if (at < in.size() && in[at] < 0x80) return in[at++];
    return varint();
  }
  void floats(float* f, size_t n) {
    if (n > (in.size() - at) / 4) bad();
    if (n) std::memcpy(f, in.data() + at, 4 * n);
    at += 4 * n;
  }
};

// The two off-axis coordinates marching cubes writes for an edge key.
/// One triangle's three corners: the first delta-coded against the previous triangle's first
/// corner and the others against it (flags bit 2), or three plain varints; each must be one of
/// the record's nv vertices.
void read_triangle(Reader& r, uint64_t flags, uint64_t nv, uint32_t& first, uint32_t* c) {
  if (flags & 2) {
    c[0] = first = uint32_t(first + r.small());
    c[1] = uint32_t(c[0] + r.small());
    c[2] = uint32_t(c[0] + r.small());
  } else {
    for (int k = 0; k < 3; ++k) c[k] = uint32_t(r.varint());
  }
  for (int k = 0; k < 3; ++k)
    if (c[k] >= nv) Reader::bad();
}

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
    for (int a = 0; a < 3; ++a)
      if (a != axis && m.positions[3 * v + a] != node_coord(lattice, m.keys[v], a)) compact = false;
  }
  bool canonical = true;
  for (size_t t = 0; t < nt && canonical; ++t) {
    const uint32_t* c = &m.triangles[3 * t];
    canonical = c[0] < c[1] && c[0] < c[2] && (t == 0 || c[0] >= m.triangles[3 * t - 3]);
  }
  put_varint(out, nv);
  put_varint(out, nt);
  put_varint(out, (compact ? 1u : 0u) | (canonical ? 2u : 0u) | (m.normals.empty() ? 0u : 4u) |
                      (extra.empty() ? 0u : 8u) | (m.attributes.empty() ? 0u : 16u));
  uint64_t prev = 0;
  for (size_t v = 0; v < nv; ++v) {
    put_varint(out, m.keys[v] - prev);
    prev = m.keys[v];
  }
  if (compact) {
    for (size_t v = 0; v < nv; ++v) put_floats(out, &m.positions[3 * v + edge_key_axis(m.keys[v])], 1);
  } else {
    put_floats(out, m.positions.data(), m.positions.size());
  }
  uint32_t first = 0;
  for (size_t t = 0; t < nt; ++t) {
    const uint32_t* c = &m.triangles[3 * t];
    if (canonical) {
      put_varint(out, c[0] - first);
      first = c[0];
      put_varint(out, c[1] - c[0]);
      put_varint(out, c[2] - c[0]);
    } else {
      for (int k = 0; k < 3; ++k) put_varint(out, c[k]);
    }
  }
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
  if (nv > in.size() || nt > in.size()) Reader::bad();
  m.keys.resize(nv);
  m.positions.resize(3 * nv);
  m.triangles.resize(3 * nt);
  uint64_t prev = 0;
  for (size_t v = 0; v < nv; ++v) m.keys[v] = prev = prev + r.small();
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
  uint32_t first = 0;
  for (size_t t = 0; t < nt; ++t) {
    read_triangle(r, flags, nv, first, &m.triangles[3 * t]);
  }
  m.normals.resize(flags & 4 ? 3 * nv : 0);
  r.floats(m.normals.data(), m.normals.size());
  extra.resize(flags & 8 ? nv : 0);
  r.floats(extra.data(), extra.size());
  m.attributes.clear();
  if (flags & 16) {
    const uint64_t na = r.varint();
    if (na > 64) Reader::bad();
    m.attributes.resize(na);
    for (VertexAttribute& a : m.attributes) {
      const uint64_t len = r.varint();
      if (len > 256) Reader::bad();
      a.name.clear();
      for (uint64_t k = 0; k < len; ++k) a.name.push_back(char(r.varint()));
      const uint64_t comps = r.varint();
      if (comps == 0 || comps > 16 || comps * nv > in.size()) Reader::bad();
      a.components = int(comps);
      a.values.resize(comps * nv);
      r.floats(a.values.data(), a.values.size());
    }
  }
  if (r.at != in.size()) Reader::bad();
}

void decode_brick_mesh_cut(const Lattice& lattice, std::span<const uint8_t> in, const Index3& lo,
                           const Index3& hi, bool normals, bool with_extra, BrickMesh& m,
                           std::vector<float>& extra, BrickMeshCutScratch& scratch) {
  Reader r{in};
  const uint64_t nv = r.varint(), nt = r.varint(), flags = r.varint();
  if (nv > in.size() || nt > in.size()) Reader::bad();
  m.clear();
  extra.clear();
  // Per vertex: bit a (a < 3) = its node is <= hi[a]; bit 3 = its node is >= lo on every axis.
  // A triangle's smallest node per axis is >= lo when all three are, <= hi when one is.
  std::vector<uint64_t>& keys = scratch.keys;
  std::vector<uint32_t>& fl = scratch.flags;
  keys.resize(nv);
  fl.resize(nv);
  uint64_t prev = 0;
  for (size_t v = 0; v < nv; ++v) {
    keys[v] = prev = prev + r.small();
    const Index3 n = edge_key_node(prev);
    uint32_t f = (n[0] >= lo[0] && n[1] >= lo[1] && n[2] >= lo[2]) ? 8u : 0u;
    for (int a = 0; a < 3; ++a) f |= n[a] <= hi[a] ? 1u << a : 0u;
    fl[v] = f;
  }
  const bool compact = flags & 1;
  const size_t pos_at = r.at, pos_bytes = (compact ? 4 : 12) * size_t(nv);
  if (pos_bytes > in.size() - r.at) Reader::bad();
  r.at += pos_bytes;
  constexpr uint32_t kUsed = 16;
  uint32_t first = 0;
  for (size_t t = 0; t < nt; ++t) {
    uint32_t c[3];
    read_triangle(r, flags, nv, first, c);
    const uint32_t f0 = fl[c[0]], f1 = fl[c[1]], f2 = fl[c[2]];
    if (!(f0 & f1 & f2 & 8u) || ((f0 | f1 | f2) & 7u) != 7u) continue;
    m.triangles.insert(m.triangles.end(), c, c + 3);
    fl[c[0]] |= kUsed;
    fl[c[1]] |= kUsed;
    fl[c[2]] |= kUsed;
  }
  const size_t nrm_at = r.at, nrm_bytes = flags & 4 ? 12 * size_t(nv) : 0;
  if (nrm_bytes > in.size() - r.at) Reader::bad();
  r.at += nrm_bytes;
  const size_t ext_at = r.at, ext_bytes = flags & 8 ? 4 * size_t(nv) : 0;
  if (ext_bytes > in.size() - r.at) Reader::bad();
  r.at += ext_bytes;
  if (flags & 16) {  // attributes: checked and skipped
    const uint64_t na = r.varint();
    if (na > 64) Reader::bad();
    for (uint64_t i = 0; i < na; ++i) {
      const uint64_t len = r.varint();
      if (len > 256) Reader::bad();
      for (uint64_t k = 0; k < len; ++k) r.varint();
      const uint64_t comps = r.varint();
      if (comps == 0 || comps > 16 || comps * nv > in.size()) Reader::bad();
      if (4 * comps * nv > in.size() - r.at) Reader::bad();
      r.at += 4 * comps * nv;
    }
  }
  if (r.at != in.size()) Reader::bad();
  const bool with_normals = normals && (flags & 4);
  with_extra = with_extra && (flags & 8);
  uint32_t at = 0;
  const uint8_t* base = in.data();
  for (size_t v = 0; v < nv; ++v) {
    if (!(fl[v] & kUsed)) continue;
    fl[v] = at++;
    const uint64_t key = keys[v];
    m.keys.push_back(key);
    float p[3];
    if (compact) {
      const int axis = edge_key_axis(key);
      for (int a = 0; a < 3; ++a)
        if (a != axis) p[a] = node_coord(lattice, key, a);
      std::memcpy(&p[axis], base + pos_at + 4 * v, 4);
    } else {
      std::memcpy(p, base + pos_at + 12 * v, 12);
    }
    m.positions.insert(m.positions.end(), p, p + 3);
    if (with_normals) {
      float n[3];
      std::memcpy(n, base + nrm_at + 12 * v, 12);
      m.normals.insert(m.normals.end(), n, n + 3);
    }
    if (with_extra) {
      float e;
      std::memcpy(&e, base + ext_at + 4 * v, 4);
      extra.push_back(e);
    }
  }
  for (uint32_t& c : m.triangles) c = fl[c];
}

}  // namespace surfstream
