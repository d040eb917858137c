// USD stage export. See usd_export.h.
#include "io/usd_export.h"

#include <zlib.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <memory>
#include <ostream>
#include <sstream>
#include <string>

#include "engine/error.h"
#include "io/atomic_file.h"

namespace surfstream {
namespace fs = std::filesystem;
namespace {

/// Shortest text that reads back as the same float (std::to_chars), so values round-trip.
void put(std::string& s, float v) {
  char buf[32];
  if (v == 0.f) v = 0.f;  // no "-0"
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  s.append(buf, r.ptr);
}
void put(std::string& s, double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  s.append(buf, r.ptr);
}
void put(std::string& s, uint64_t v) {
  char buf[24];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  s.append(buf, r.ptr);
}

void vec3_array(std::string& s, const float* v, size_t n) {
  s += '[';
  for (size_t i = 0; i < n; ++i) {
    s += i ? ", (" : "(";
    put(s, v[3 * i]);
    s += ", ";
    put(s, v[3 * i + 1]);
    s += ", ";
    put(s, v[3 * i + 2]);
    s += ')';
  }
  s += ']';
}

/// The mesh attributes a stage writes, in this order.
enum Part { kPoints, kCounts, kIndices, kExtent, kNormals, kVelocities, kParts };
constexpr const char* kDecl[kParts] = {"point3f[] points",      "int[] faceVertexCounts",
                                       "int[] faceVertexIndices", "float3[] extent",
                                       "normal3f[] normals",    "vector3f[] velocities"};

/// One frame's value of each part (empty string: the frame lacks it).
std::array<std::string, kParts> frame_values(const DecodedMesh& m) {
  std::array<std::string, kParts> v;
  const size_t nv = m.vertex_count(), nt = m.triangle_count();
  vec3_array(v[kPoints], m.positions.data(), nv);
  v[kCounts].reserve(3 * nt + 2);
  v[kCounts] += '[';
  for (size_t t = 0; t < nt; ++t) v[kCounts] += t ? ", 3" : "3";
  v[kCounts] += ']';
  v[kIndices] += '[';
  for (size_t i = 0; i < m.triangles.size(); ++i) {
    if (i) v[kIndices] += ", ";
    put(v[kIndices], uint64_t(m.triangles[i]));
  }
  v[kIndices] += ']';
  float box[6] = {0, 0, 0, 0, 0, 0};
  for (size_t i = 0; i < nv; ++i)
    for (int a = 0; a < 3; ++a) {
      const float x = m.positions[3 * i + a];
      box[a] = i ? std::min(box[a], x) : x;
      box[3 + a] = i ? std::max(box[3 + a], x) : x;
    }
  vec3_array(v[kExtent], box, 2);
  if (m.normals.size() == 3 * nv && nv) vec3_array(v[kNormals], m.normals.data(), nv);
  for (const VertexAttribute& a : m.attributes)
    if (a.name == "velocity" && a.components == 3 && a.values.size() == 3 * nv && nv)
      vec3_array(v[kVelocities], a.values.data(), nv);
  return v;
}

std::string stage_header(const ManifestHeader& h, int64_t first, int64_t last, bool samples) {
  const double fps = h.fps && *h.fps > 0 ? *h.fps : 24.0;
  // USD knows only Y and Z up; a cache recorded with x up is written Y up (docs/export.md).
  const std::string up = h.up_axis && *h.up_axis == "z" ? "Z" : "Y";
  double mpu = 1;
  if (h.units) {
    if (*h.units == "cm") mpu = 0.01;
    else if (*h.units == "mm") mpu = 0.001;
    else if (*h.units == "km") mpu = 1000;
    else if (*h.units == "dm") mpu = 0.1;
  }
  std::string s = "#usda 1.0\n(\n    defaultPrim = \"fluid\"\n    doc = \"surfstream mesh cache export\"\n";
  if (samples) {
    s += "    startTimeCode = ";
    put(s, double(first));
    s += "\n    endTimeCode = ";
    put(s, double(last));
    s += "\n";
  }
  s += "    framesPerSecond = ";
  put(s, fps);
  s += "\n    timeCodesPerSecond = ";
  put(s, fps);
  s += "\n    metersPerUnit = ";
  put(s, mpu);
  s += "\n    upAxis = \"" + up + "\"\n)\n\n";
  s += "def Xform \"fluid\" (\n    kind = \"component\"\n)\n{\n";
  s += "    def Mesh \"surface\"\n    {\n";
  s += "        uniform bool doubleSided = 0\n";
  s += "        uniform token orientation = \"rightHanded\"\n";
  s += "        uniform token subdivisionScheme = \"none\"\n";
  return s;
}

constexpr const char* kFooter = "    }\n}\n";

/// The normals' and velocities' interpolation (one value per point).
void vertex_interpolation(std::ostream& os, Part p) {
  if (p == kNormals || p == kVelocities)
    os << "        " << kDecl[p] << " (\n            interpolation = \"vertex\"\n        )\n";
}

DecodedMesh load(const ChunkCacheReader& reader, int64_t frame) {
  return reader.load_frame_welded(frame);  // Error(Stage::input) when absent or incomplete
}

/// One frame, plain values, as .usda text.
std::string single_frame_usda(const ChunkCacheReader& reader, int64_t frame) {
  const std::array<std::string, kParts> v = frame_values(load(reader, frame));
  std::ostringstream os;
  os << stage_header(reader.manifest().header, frame, frame, false);
  for (int p = 0; p < kParts; ++p) {
    if (v[p].empty()) continue;
    os << "        " << kDecl[p] << " = " << v[p];
    if (p == kNormals || p == kVelocities) os << " (\n            interpolation = \"vertex\"\n        )";
    os << "\n";
  }
  os << kFooter;
  return os.str();
}

void le16(std::string& s, uint32_t v) {
  s += char(v & 0xff);
  s += char((v >> 8) & 0xff);
}
void le32(std::string& s, uint32_t v) {
  le16(s, v & 0xffff);
  le16(s, v >> 16);
}

/// A zip (stored, no compression, no data descriptor) holding one file whose data starts at a
/// multiple of 64 bytes (an extra field of padding, as usdzip writes).
std::string usdz_bytes(const std::string& name, const std::string& data) {
  if (data.size() > 0xffffffffu) throw Error(Stage::output, name + ": too large for a .usdz");
  const uint32_t crc = uint32_t(crc32(0L, reinterpret_cast<const Bytef*>(data.data()),
                                      uInt(data.size())));
  size_t extra = (64 - (30 + name.size() + 4) % 64) % 64 + 4;  // 4: the extra block's header
  std::string local;
  le32(local, 0x04034b50);
  le16(local, 20);  // version needed
  le16(local, 0);   // flags
  le16(local, 0);   // stored
  le16(local, 0);   // time
  le16(local, 0x21);  // date 1980-01-01
  le32(local, crc);
  le32(local, uint32_t(data.size()));
  le32(local, uint32_t(data.size()));
  le16(local, uint32_t(name.size()));
  le16(local, uint32_t(extra));
  local += name;
  le16(local, 0x1986);  // padding block id (usdzip's)
  le16(local, uint32_t(extra - 4));
  local.append(extra - 4, '\0');
  std::string out = local + data;
  const uint32_t cd_offset = uint32_t(out.size());
  std::string cd;
  le32(cd, 0x02014b50);
  le16(cd, 20);  // made by
  le16(cd, 20);
  le16(cd, 0);
  le16(cd, 0);
  le16(cd, 0);
  le16(cd, 0x21);
  le32(cd, crc);
  le32(cd, uint32_t(data.size()));
  le32(cd, uint32_t(data.size()));
  le16(cd, uint32_t(name.size()));
  le16(cd, 0);  // extra
  le16(cd, 0);  // comment
  le16(cd, 0);  // disk
  le16(cd, 0);  // internal attributes
  le32(cd, 0);  // external attributes
  le32(cd, 0);  // local header offset
  cd += name;
  out += cd;
  le32(out, 0x06054b50);
  le16(out, 0);
  le16(out, 0);
  le16(out, 1);
  le16(out, 1);
  le32(out, uint32_t(cd.size()));
  le32(out, cd_offset);
  le16(out, 0);
  return out;
}

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};

}  // namespace

void export_usd(const ChunkCacheReader& reader, const std::vector<int64_t>& frames,
                const fs::path& out, bool time_samples) {
  std::string ext = out.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  if (frames.empty()) throw Error(Stage::input, out.string() + ": no frames to export");
  if (ext == ".usdz") {
    if (frames.size() != 1)
      throw Error(Stage::settings, out.string() + ": a .usdz holds one frame (use --frame F, or "
                                                  "a .usda for every frame)");
    const std::string z = usdz_bytes(out.stem().string() + ".usda", single_frame_usda(reader, frames[0]));
    write_file_atomic(out, std::string_view(z));
    return;
  }
  if (frames.size() == 1 && !time_samples) {
    write_file_atomic(out, std::string_view(single_frame_usda(reader, frames[0])));
    return;
  }
  // Every part's samples go to a temporary file as the frames stream by (one frame decoded at
  // a time), then the stage is assembled part by part.
  std::array<std::unique_ptr<std::FILE, FileCloser>, kParts> parts;
  std::array<bool, kParts> any{};
  for (auto& p : parts) {
    p.reset(std::tmpfile());
    if (!p) throw Error(Stage::output, out.string() + ": cannot create a temporary file");
  }
  for (int64_t frame : frames) {
    const std::array<std::string, kParts> v = frame_values(load(reader, frame));
    std::string key = "            ";
    put(key, double(frame));
    key += ": ";
    for (int p = 0; p < kParts; ++p) {
      if (v[p].empty()) continue;
      any[p] = true;
      std::string line = key + v[p] + ",\n";
      if (std::fwrite(line.data(), 1, line.size(), parts[p].get()) != line.size())
        throw Error(Stage::output, out.string() + ": temporary file write failed");
    }
  }
  write_file_atomic(out, [&](std::ostream& os) {
    os << stage_header(reader.manifest().header, frames.front(), frames.back(), true);
    std::vector<char> buf(1 << 20);
    for (int p = 0; p < kParts; ++p) {
      if (!any[p]) continue;
      vertex_interpolation(os, Part(p));
      os << "        " << kDecl[p] << ".timeSamples = {\n";
      std::FILE* f = parts[p].get();
      std::rewind(f);
      size_t n;
      while ((n = std::fread(buf.data(), 1, buf.size(), f)) > 0) os.write(buf.data(), std::streamsize(n));
      if (std::ferror(f)) throw Error(Stage::output, out.string() + ": temporary file read failed");
      os << "        }\n";
    }
    os << kFooter;
  });
}

}  // namespace surfstream
