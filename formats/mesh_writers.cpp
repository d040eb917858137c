#include "formats/mesh_writers.h"

#include <bit>
#include <charconv>
#include <cstring>
#include <string>
#include <vector>

#include "engine/error.h"

namespace surfstream {

namespace {

void check_mesh(const DecodedMesh& m) {
  if (m.positions.size() % 3 != 0 || m.triangles.size() % 3 != 0 ||
      (!m.normals.empty() && m.normals.size() != m.positions.size()))
    throw Error(Stage::output, "mesh writer: inconsistent mesh array sizes");
  for (const VertexAttribute& a : m.attributes)
    if (a.components < 1 || a.values.size() != m.vertex_count() * size_t(a.components))
      throw Error(Stage::output, "mesh writer: attribute '" + a.name + "' has the wrong size");
}

/// PLY vertex property names of an attribute: velocity -> vx vy vz, density -> density,
/// others -> name (1 component) or name_0, name_1, ...
std::vector<std::string> ply_names(const VertexAttribute& a) {
  if (a.name == "velocity" && a.components == 3) return {"vx", "vy", "vz"};
  if (a.components == 1) return {a.name};
  std::vector<std::string> n;
  for (int c = 0; c < a.components; ++c) n.push_back(a.name + "_" + std::to_string(c));
  return n;
}

template <class T>
void put_le(std::vector<char>& buf, T v) {
  static_assert(std::endian::native == std::endian::little, "big-endian hosts need a byte swap");
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  buf.insert(buf.end(), b, b + sizeof(T));
}

void flush(std::ostream& out, std::vector<char>& buf, const char* what) {
  out.write(buf.data(), std::streamsize(buf.size()));
  buf.clear();
  if (!out) throw Error(Stage::output, std::string(what) + ": write failed");
}

}  // namespace

void write_ply(std::ostream& out, const DecodedMesh& m) {
  check_mesh(m);
  const bool nrm = !m.normals.empty();
  std::string h = "ply\nformat binary_little_endian 1.0\ncomment written by surfstream\n";
  h += "element vertex " + std::to_string(m.vertex_count()) + "\n";
  h += "property float x\nproperty float y\nproperty float z\n";
  if (nrm) h += "property float nx\nproperty float ny\nproperty float nz\n";
  for (const VertexAttribute& a : m.attributes)
    for (const std::string& n : ply_names(a)) h += "property float " + n + "\n";
  h += "element face " + std::to_string(m.triangle_count()) + "\n";
  h += "property list uchar uint vertex_indices\nend_header\n";
  out.write(h.data(), std::streamsize(h.size()));
  std::vector<char> buf;
  buf.reserve(1 << 20);
  for (size_t v = 0; v < m.vertex_count(); ++v) {
    for (int c = 0; c < 3; ++c) put_le(buf, m.positions[3 * v + c]);
    if (nrm)
      for (int c = 0; c < 3; ++c) put_le(buf, m.normals[3 * v + c]);
    for (const VertexAttribute& a : m.attributes)
      for (int c = 0; c < a.components; ++c) put_le(buf, a.values[v * size_t(a.components) + c]);
    if (buf.size() >= (1 << 20) - 64) flush(out, buf, "ply");
  }
  for (size_t t = 0; t < m.triangle_count(); ++t) {
    put_le(buf, uint8_t(3));
    for (int c = 0; c < 3; ++c) put_le(buf, m.triangles[3 * t + c]);
    if (buf.size() >= (1 << 20) - 64) flush(out, buf, "ply");
  }
  flush(out, buf, "ply");
}

void write_points_ply(std::ostream& out, const PointSet& p) {
  const size_t n = p.size();
  const bool vel = !p.velocity.empty(), ids = !p.id.empty();
  std::string h = "ply\nformat binary_little_endian 1.0\ncomment surfstream spray points\n";
  h += "element vertex " + std::to_string(n) + "\n";
  h += "property float x\nproperty float y\nproperty float z\nproperty float radius\n";
  if (vel) h += "property float vx\nproperty float vy\nproperty float vz\n";
  if (ids) h += "property uint id_lo\nproperty uint id_hi\n";
  h += "end_header\n";
  out.write(h.data(), std::streamsize(h.size()));
  std::vector<char> buf;
  buf.reserve(1 << 20);
  for (size_t v = 0; v < n; ++v) {
    for (int c = 0; c < 3; ++c) put_le(buf, p.positions[3 * v + c]);
    put_le(buf, p.radius[v]);
    if (vel)
      for (int c = 0; c < 3; ++c) put_le(buf, p.velocity[3 * v + c]);
    if (ids) {
      put_le(buf, uint32_t(uint64_t(p.id[v])));
      put_le(buf, uint32_t(uint64_t(p.id[v]) >> 32));
    }
    if (buf.size() >= (1 << 20) - 64) flush(out, buf, "ply");
  }
  flush(out, buf, "ply");
}

void write_obj(std::ostream& out, const DecodedMesh& m) {
  check_mesh(m);
  const bool nrm = !m.normals.empty();
  std::vector<char> buf;
  buf.reserve(1 << 20);
  auto put_str = [&](const char* s) { buf.insert(buf.end(), s, s + std::strlen(s)); };
  char tmp[64];
  auto put_num = [&](auto x) {
    auto res = std::to_chars(tmp, tmp + sizeof(tmp), x);
    buf.insert(buf.end(), tmp, res.ptr);
  };
  put_str("# written by surfstream\n");
  auto put_vec = [&](const char* tag, const std::vector<float>& a, size_t v) {
    put_str(tag);
    for (int c = 0; c < 3; ++c) {
      buf.push_back(' ');
      put_num(a[3 * v + c]);
    }
    buf.push_back('\n');
  };
  for (size_t v = 0; v < m.vertex_count(); ++v) {
    put_vec("v", m.positions, v);
    if (buf.size() >= (1 << 20) - 256) flush(out, buf, "obj");
  }
  if (nrm)
    for (size_t v = 0; v < m.vertex_count(); ++v) {
      put_vec("vn", m.normals, v);
      if (buf.size() >= (1 << 20) - 256) flush(out, buf, "obj");
    }
  for (size_t t = 0; t < m.triangle_count(); ++t) {
    buf.push_back('f');
    for (int c = 0; c < 3; ++c) {
      const uint64_t i = uint64_t(m.triangles[3 * t + c]) + 1;
      buf.push_back(' ');
      put_num(i);
      if (nrm) {
        put_str("//");
        put_num(i);
      }
    }
    buf.push_back('\n');
    if (buf.size() >= (1 << 20) - 256) flush(out, buf, "obj");
  }
  flush(out, buf, "obj");
}

}  // namespace surfstream
