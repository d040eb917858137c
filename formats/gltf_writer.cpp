#include "formats/gltf_writer.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include <nlohmann/json.hpp>

#include "engine/error.h"
#include "formats/draco_chunk.h"

namespace surfstream {

namespace {

using json = nlohmann::json;

constexpr uint32_t kGlbMagic = 0x46546C67;      // "glTF"
constexpr uint32_t kGlbVersion = 2;
constexpr uint32_t kChunkJson = 0x4E4F534A;     // "JSON"
constexpr uint32_t kChunkBin = 0x004E4942;      // "BIN\0"
constexpr int kFloat = 5126, kUnsignedShort = 5123, kUnsignedInt = 5125;
constexpr int kTriangles = 4;
constexpr const char* kDraco = "KHR_draco_mesh_compression";

size_t pad4(size_t n) { return (n + 3) & ~size_t(3); }

void put_u32(std::vector<uint8_t>& out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(uint8_t(v >> (8 * i)));
}

json vec3(const std::array<float, 3>& v) { return json::array({double(v[0]), double(v[1]), double(v[2])}); }

void minmax3(const std::vector<float>& xyz, std::array<float, 3>& lo, std::array<float, 3>& hi) {
  lo.fill(std::numeric_limits<float>::infinity());
  hi.fill(-std::numeric_limits<float>::infinity());
  for (size_t i = 0; i < xyz.size(); i += 3)
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], xyz[i + a]);
      hi[a] = std::max(hi[a], xyz[i + a]);
    }
}

}  // namespace

std::string gltf_custom_semantic(const std::string& name) {
  std::string s = "_";
  for (char c : name) s += (c >= 'a' && c <= 'z') ? char(c - 'a' + 'A') : c;
  return s;
}

DracoPrimitiveInfo inspect_draco_chunk(std::span<const uint8_t> drc) {
  DracoAttributeIds ids;
  const DecodedMesh m = decode_draco_chunk(drc, &ids);
  DracoPrimitiveInfo info;
  info.vertices = m.vertex_count();
  info.triangles = m.triangle_count();
  if (info.vertices == 0 || info.triangles == 0)
    throw Error(Stage::input, "draco chunk: no triangles (a glTF primitive needs at least one)");
  info.position_id = ids.position;
  info.normal_id = m.normals.empty() ? -1 : ids.normal;
  for (float x : m.positions)
    if (!std::isfinite(x)) throw Error(Stage::input, "draco chunk: non-finite position");
  minmax3(m.positions, info.position_min, info.position_max);
  if (info.normal_id >= 0) {
    for (float x : m.normals)
      if (!std::isfinite(x)) throw Error(Stage::input, "draco chunk: non-finite normal");
    minmax3(m.normals, info.normal_min, info.normal_max);
  }
  for (size_t k = 0; k < m.attributes.size(); ++k) {
    const VertexAttribute& a = m.attributes[k];
    DracoPrimitiveInfo::Custom c;
    c.semantic = gltf_custom_semantic(a.name);
    c.id = k < ids.generic.size() ? ids.generic[k] : -1;
    c.components = a.components;
    if (c.id < 0 || a.components < 1 || a.components > 4)
      throw Error(Stage::input, "draco chunk: attribute '" + a.name + "' cannot map to glTF");
    c.min.assign(size_t(a.components), std::numeric_limits<float>::infinity());
    c.max.assign(size_t(a.components), -std::numeric_limits<float>::infinity());
    for (size_t i = 0; i < a.values.size(); ++i) {
      const float x = a.values[i];
      if (!std::isfinite(x))
        throw Error(Stage::input, "draco chunk: non-finite value of attribute '" + a.name + "'");
      const size_t comp = i % size_t(a.components);
      c.min[comp] = std::min(c.min[comp], x);
      c.max[comp] = std::max(c.max[comp], x);
    }
    info.custom.push_back(std::move(c));
  }
  const auto [lo, hi] = std::minmax_element(m.triangles.begin(), m.triangles.end());
  info.index_min = *lo;
  info.index_max = *hi;
  return info;
}

namespace {

/// Emits the GLB through sink(const void*, size_t); returns the total byte count.
template <class Sink>
size_t emit_glb(std::span<const GltfDracoPrimitive> prims, const GltfSceneOptions& options,
                Sink&& sink) {
  json buffer_views = json::array(), accessors = json::array(), primitives = json::array();
  size_t bin_size = 0;
  for (const GltfDracoPrimitive& p : prims) {
    const DracoPrimitiveInfo& in = p.info;
    if (in.position_id < 0 || in.vertices == 0 || in.triangles == 0)
      throw Error(Stage::output, "glb: primitive '" + p.name + "' has no positions or triangles");
    const size_t view = buffer_views.size();
    buffer_views.push_back({{"buffer", 0}, {"byteOffset", bin_size}, {"byteLength", p.drc.size()}});
    bin_size = pad4(bin_size + p.drc.size());

    json attributes = json::object(), draco_attributes = json::object();
    attributes["POSITION"] = accessors.size();
    draco_attributes["POSITION"] = in.position_id;
    accessors.push_back({{"componentType", kFloat},
                         {"count", in.vertices},
                         {"type", "VEC3"},
                         {"min", vec3(in.position_min)},
                         {"max", vec3(in.position_max)}});
    if (in.normal_id >= 0) {
      attributes["NORMAL"] = accessors.size();
      draco_attributes["NORMAL"] = in.normal_id;
      accessors.push_back({{"componentType", kFloat},
                           {"count", in.vertices},
                           {"type", "VEC3"},
                           {"min", vec3(in.normal_min)},
                           {"max", vec3(in.normal_max)}});
    }
    static const char* const kTypes[] = {"SCALAR", "VEC2", "VEC3", "VEC4"};
    for (const DracoPrimitiveInfo::Custom& c : in.custom) {
      attributes[c.semantic] = accessors.size();
      draco_attributes[c.semantic] = c.id;
      json mn = json::array(), mx = json::array();
      for (float x : c.min) mn.push_back(double(x));
      for (float x : c.max) mx.push_back(double(x));
      accessors.push_back({{"componentType", kFloat},
                           {"count", in.vertices},
                           {"type", kTypes[c.components - 1]},
                           {"min", mn},
                           {"max", mx}});
    }
    // Index 65535 is the primitive-restart value of UNSIGNED_SHORT, which glTF forbids.
    const bool short_indices = in.vertices <= 65535;
    const size_t indices = accessors.size();
    accessors.push_back({{"componentType", short_indices ? kUnsignedShort : kUnsignedInt},
                         {"count", 3 * in.triangles},
                         {"type", "SCALAR"},
                         {"min", json::array({in.index_min})},
                         {"max", json::array({in.index_max})}});
    json prim = {{"attributes", attributes},
                 {"indices", indices},
                 {"mode", kTriangles},
                 {"extensions",
                  {{kDraco, {{"bufferView", view}, {"attributes", draco_attributes}}}}}};
    if (!p.name.empty()) prim["extras"] = {{"chunk", p.name}};
    primitives.push_back(std::move(prim));
  }

  // Spray points: plain float views after the Draco chunks.
  const PointSet* pts = options.points && options.points->size() > 0 ? options.points : nullptr;
  std::vector<std::span<const float>> raw;
  json point_attributes = json::object();
  if (pts) {
    const size_t n = pts->size();
    auto add_view = [&](const std::vector<float>& v, int comps, const char* type,
                        const char* semantic) {
      std::vector<double> mn(size_t(comps), INFINITY), mx(size_t(comps), -INFINITY);
      for (size_t i = 0; i < v.size(); ++i) {
        if (!std::isfinite(v[i]))
          throw Error(Stage::output, std::string("glb: non-finite point ") + semantic);
        mn[i % size_t(comps)] = std::min(mn[i % size_t(comps)], double(v[i]));
        mx[i % size_t(comps)] = std::max(mx[i % size_t(comps)], double(v[i]));
      }
      const size_t view = buffer_views.size();
      buffer_views.push_back(
          {{"buffer", 0}, {"byteOffset", bin_size}, {"byteLength", v.size() * sizeof(float)}});
      bin_size = pad4(bin_size + v.size() * sizeof(float));
      point_attributes[semantic] = accessors.size();
      accessors.push_back({{"bufferView", view},
                           {"componentType", kFloat},
                           {"count", n},
                           {"type", type},
                           {"min", mn},
                           {"max", mx}});
      raw.push_back(v);
    };
    add_view(pts->positions, 3, "VEC3", "POSITION");
    add_view(pts->radius, 1, "SCALAR", "_RADIUS");
    if (!pts->velocity.empty()) add_view(pts->velocity, 3, "VEC3", "_VELOCITY");
  }
  json asset = {{"version", "2.0"}, {"generator", options.generator}};
  if (!options.extras_json.empty()) {
    json extras = json::parse(options.extras_json, nullptr, false);
    if (!extras.is_object()) throw Error(Stage::output, "glb: extras must be a JSON object");
    asset["extras"] = std::move(extras);
  }
  json node = {{"name", options.name}};
  constexpr double h = 0.70710678118654752;  // sin(45°) = cos(45°)
  if (options.up_axis == "z")
    node["rotation"] = json::array({-h, 0.0, 0.0, h});  // -90° about X: +Z -> +Y
  else if (options.up_axis == "x")
    node["rotation"] = json::array({0.0, 0.0, h, h});  // +90° about Z: +X -> +Y
  json scene_nodes = json::array({0});
  if (pts) scene_nodes.push_back(1);
  json doc = {{"asset", asset},
              {"scene", 0},
              {"scenes", json::array({{{"name", options.name}, {"nodes", scene_nodes}}})}};
  json meshes = json::array();
  json nodes = json::array();
  if (!primitives.empty()) {
    node["mesh"] = meshes.size();
    meshes.push_back({{"name", options.name}, {"primitives", primitives}});
    doc["extensionsUsed"] = json::array({kDraco});
    doc["extensionsRequired"] = json::array({kDraco});
  }
  nodes.push_back(node);
  if (pts) {
    json pnode = node;
    pnode["name"] = options.name + " spray";
    pnode["mesh"] = meshes.size();
    meshes.push_back({{"name", options.name + " spray"},
                      {"primitives", json::array({{{"attributes", point_attributes},
                                                   {"mode", 0}}})}});  // POINTS
    nodes.push_back(std::move(pnode));
  }
  if (!meshes.empty()) {
    doc["meshes"] = std::move(meshes);
    doc["accessors"] = std::move(accessors);
    doc["bufferViews"] = std::move(buffer_views);
    doc["buffers"] = json::array({{{"byteLength", bin_size}}});
  }
  doc["nodes"] = std::move(nodes);

  std::string text = doc.dump();
  text.resize(pad4(text.size()), ' ');  // JSON chunk padding: spaces
  const size_t total = 12 + 8 + text.size() + (bin_size ? 8 + bin_size : 0);
  if (total > std::numeric_limits<uint32_t>::max())
    throw Error(Stage::output, "glb: " + std::to_string(total) +
                                   " bytes exceeds the GLB limit of 4 GiB (export fewer chunks)");
  std::vector<uint8_t> head;
  put_u32(head, kGlbMagic);
  put_u32(head, kGlbVersion);
  put_u32(head, uint32_t(total));
  put_u32(head, uint32_t(text.size()));
  put_u32(head, kChunkJson);
  sink(head.data(), head.size());
  sink(text.data(), text.size());
  size_t written = head.size() + text.size();
  if (bin_size) {
    head.clear();
    put_u32(head, uint32_t(bin_size));
    put_u32(head, kChunkBin);
    sink(head.data(), head.size());
    written += head.size();
    static constexpr uint8_t zeros[4] = {0, 0, 0, 0};
    for (const GltfDracoPrimitive& p : prims) {
      sink(p.drc.data(), p.drc.size());
      // Each view starts 4-aligned (the BIN data itself starts at 28 + padded JSON).
      const size_t pad = pad4(p.drc.size()) - p.drc.size();
      if (pad) sink(zeros, pad);
      written += p.drc.size() + pad;
    }
    for (std::span<const float> v : raw) {
      const size_t bytes = v.size() * sizeof(float);
      sink(v.data(), bytes);
      const size_t pad = pad4(bytes) - bytes;
      if (pad) sink(zeros, pad);
      written += bytes + pad;
    }
  }
  if (written != total) throw Error(Stage::output, "glb: internal size mismatch");
  return total;
}

}  // namespace

std::vector<uint8_t> build_glb_draco(std::span<const GltfDracoPrimitive> prims,
                                     const GltfSceneOptions& options) {
  std::vector<uint8_t> out;
  emit_glb(prims, options, [&](const void* p, size_t n) {
    out.insert(out.end(), static_cast<const uint8_t*>(p), static_cast<const uint8_t*>(p) + n);
  });
  return out;
}

void write_glb_draco(std::ostream& out, std::span<const GltfDracoPrimitive> prims,
                     const GltfSceneOptions& options) {
  emit_glb(prims, options, [&](const void* p, size_t n) {
    out.write(static_cast<const char*>(p), std::streamsize(n));
  });
  if (!out) throw Error(Stage::output, "glb: write failed");
}

}  // namespace surfstream
