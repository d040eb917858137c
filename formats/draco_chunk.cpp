#include "formats/draco_chunk.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <type_traits>

#include "draco/compression/config/compression_shared.h"
#include "draco/compression/decode.h"
#include "draco/compression/expert_encode.h"
#include "draco/core/decoder_buffer.h"
#include "draco/core/encoder_buffer.h"
#include "draco/core/options.h"
#include "draco/metadata/geometry_metadata.h"
#include "draco/mesh/mesh.h"
#include "draco/point_cloud/point_cloud.h"
#include "engine/error.h"
#include "engine/mesh/sharp_features.h"

namespace surfstream {

namespace {

// Draco header: "DRACO", major, minor, geometry type, method, uint16 flags.
constexpr size_t kDracoHeaderBytes = 11;

draco::GeometryAttribute float_attribute(draco::GeometryAttribute::Type type, int components) {
  draco::GeometryAttribute att;
  att.Init(type, nullptr, int8_t(components), draco::DT_FLOAT32, false,
           int64_t(sizeof(float)) * components, 0);
  return att;
}
draco::GeometryAttribute float3_attribute(draco::GeometryAttribute::Type type) {
  return float_attribute(type, 3);
}

// A point's value index, checked against the attribute's stored values (a corrupt bitstream
// may map a point past them).
draco::AttributeValueIndex checked_value_index(const draco::PointAttribute& att, uint32_t p) {
  const draco::AttributeValueIndex avi = att.mapped_index(draco::PointIndex(p));
  if (avi.value() >= att.size())
    throw Error(Stage::input, "draco chunk: attribute value index out of range");
  return avi;
}

// Decoded values are finite (a corrupt quantization origin or range can make them Inf/NaN).
void require_finite(const std::vector<float>& v) {
  for (float x : v)
    if (!std::isfinite(x)) throw Error(Stage::input, "draco chunk: non-finite attribute value");
}

void copy_floats(const draco::PointAttribute& att, uint32_t num_points, int comps,
                 std::vector<float>& out) {
  out.resize(size_t(num_points) * size_t(comps));
  for (uint32_t p = 0; p < num_points; ++p) {
    const draco::AttributeValueIndex avi = checked_value_index(att, p);
    if (!att.ConvertValue<float>(avi, int8_t(comps), &out[size_t(comps) * p]))
      throw Error(Stage::input, "draco chunk: attribute value cannot be read as float");
  }
  require_finite(out);
}

void copy_float3(const draco::PointAttribute& att, uint32_t num_points, std::vector<float>& out) {
  out.resize(size_t(num_points) * 3);
  const bool raw = att.data_type() == draco::DT_FLOAT32 && att.num_components() == 3 &&
                   att.byte_stride() == 12;
  for (uint32_t p = 0; p < num_points; ++p) {
    const draco::AttributeValueIndex avi = checked_value_index(att, p);
    if (raw) {
      std::memcpy(&out[3 * size_t(p)], att.GetAddress(avi), 12);
    } else if (!att.ConvertValue<float>(avi, 3, &out[3 * size_t(p)])) {
      throw Error(Stage::input, "draco chunk: attribute value cannot be read as float");
    }
  }
  require_finite(out);
}

// Draco 1.5.5 keeps encoder options as strings and SetAttributeExplicitQuantization formats the
// origin and range with std::to_string ("%f", 6 decimals), so e.g. origin -1.050048828125
// reaches the encoder as -1.050049: the grid silently moves off origin + n·step (and tiny
// origins/ranges lose all precision). Replace both strings with 17-significant-digit text,
// which Draco's strtof/atof parse back to the exact floats, and verify the round trip (a
// non-"C" LC_NUMERIC locale would break Draco's parsing).
void set_exact_quantization_options(draco::ExpertEncoder& enc, int att_id, int dims,
                                    const float* q_origin, float q_range) {
  const draco::Options* found = enc.options().FindAttributeOptions(att_id);
  draco::Options opts = found ? *found : draco::Options();
  char buf[128];
  std::string text;
  for (int c = 0; c < dims; ++c) {
    std::snprintf(buf, sizeof(buf), "%s%.17g", c ? " " : "", double(q_origin[c]));
    text += buf;
  }
  opts.SetString("quantization_origin", text);
  std::snprintf(buf, sizeof(buf), "%.17g", double(q_range));
  opts.SetString("quantization_range", buf);
  enc.options().SetAttributeOptions(att_id, opts);

  float origin[3] = {NAN, NAN, NAN};
  enc.options().GetAttributeVector(att_id, "quantization_origin", dims, origin);
  const float range = enc.options().GetAttributeFloat(att_id, "quantization_range", NAN);
  if (std::memcmp(origin, q_origin, sizeof(float) * size_t(dims)) != 0 ||
      std::memcmp(&range, &q_range, sizeof(float)) != 0)
    throw Error(Stage::encode,
                "draco chunk: quantization parameters do not survive Draco's option parsing "
                "(is LC_NUMERIC set to a locale without '.' decimals?)");
}

/// A valid grid, and every position inside its box (and finite); `what` starts the message.
void check_positions(const std::vector<float>& pos, const Quantization& q, const std::string& what) {
  const std::string kind = what.substr(0, what.find(':'));
  if (q.bits < 1 || q.bits > 30 || !(q.range > 0.f))
    throw Error(Stage::encode, kind + ": invalid quantization");
  for (size_t i = 0; i < pos.size(); ++i) {
    const int a = int(i % 3);
    const float x = pos[i];
    if (!(x >= q.origin[a]) || !(double(x) <= double(q.origin[a]) + double(q.range)))
      throw Error(Stage::encode, what + std::to_string(i / 3) +
                                     " lies outside the quantization box (or is not finite)");
  }
}

/// Header checks (length, magic, bitstream version, geometry type), then Draco's decoder.
template <class Geometry>
std::unique_ptr<Geometry> decode_geometry(std::span<const uint8_t> bytes, const std::string& what) {
  constexpr bool mesh = std::is_same_v<Geometry, draco::Mesh>;
  if (bytes.size() < kDracoHeaderBytes)
    throw Error(Stage::input, what + ": " + std::to_string(bytes.size()) +
                                  " bytes is too short for a Draco file");
  if (std::memcmp(bytes.data(), "DRACO", 5) != 0)
    throw Error(Stage::input, what + ": missing DRACO header");
  if (bytes[5] != 2)
    throw Error(Stage::input, what + ": unsupported Draco bitstream version " +
                                  std::to_string(bytes[5]) + "." + std::to_string(bytes[6]));
  if (bytes[7] != (mesh ? draco::TRIANGULAR_MESH : draco::POINT_CLOUD))
    throw Error(Stage::input, what + (mesh ? ": not a triangle mesh" : ": not a point cloud"));
  draco::DecoderBuffer buf;
  buf.Init(reinterpret_cast<const char*>(bytes.data()), bytes.size());
  draco::Decoder dec;
  auto decoded = [&] {
    if constexpr (mesh)
      return dec.DecodeMeshFromBuffer(&buf);
    else
      return dec.DecodePointCloudFromBuffer(&buf);
  }();
  if (!decoded.ok())
    throw Error(Stage::input, what + ": cannot decode: " + decoded.status().error_msg_string());
  std::unique_ptr<Geometry> g = std::move(decoded).value();
  if (!g) throw Error(Stage::input, what + ": cannot decode");
  return g;
}

// Runs a configured encoder: its bytes, or a one-line encode error prefixed by `what`.
std::vector<uint8_t> encode_to_bytes(draco::ExpertEncoder& enc, const char* what) {
  draco::EncoderBuffer buf;
  const draco::Status st = enc.EncodeToBuffer(&buf);
  if (!st.ok()) throw Error(Stage::encode, what + st.error_msg_string());
  return std::vector<uint8_t>(reinterpret_cast<const uint8_t*>(buf.data()),
                              reinterpret_cast<const uint8_t*>(buf.data()) + buf.size());
}

}  // namespace

std::vector<uint8_t> encode_draco_chunk(const BrickMesh& mesh, const Quantization& q, int speed,
                                        std::span<const AttributeQuantization> attributes,
                                        size_t* encoded_vertices) {
  return encode_draco_chunk(mesh, q, DracoEncoderSettings{.speed = speed}, attributes,
                            encoded_vertices);
}

std::vector<uint8_t> encode_draco_chunk(const BrickMesh& mesh, const Quantization& q,
                                        const DracoEncoderSettings& settings,
                                        std::span<const AttributeQuantization> attributes,
                                        size_t* encoded_vertices) {
  const int speed = settings.speed;
  const size_t nv = mesh.positions.size() / 3;
  const size_t nt = mesh.triangles.size() / 3;
  if (nv == 0 || nt == 0)
    throw Error(Stage::encode, "draco chunk: refusing to encode an empty mesh");
  if (mesh.positions.size() % 3 != 0 || mesh.triangles.size() % 3 != 0 ||
      (!mesh.normals.empty() && mesh.normals.size() != mesh.positions.size()))
    throw Error(Stage::encode, "draco chunk: inconsistent mesh array sizes");
  if (nv > uint32_t(INT32_MAX) || nt > uint32_t(INT32_MAX))
    throw Error(Stage::encode, "draco chunk: mesh too large for one chunk");
  if (speed < 0 || speed > 9)
    throw Error(Stage::encode, "draco chunk: speed must be 0..9 (10 selects sequential coding)");
  for (uint32_t i : mesh.triangles)
    if (i >= nv) throw Error(Stage::encode, "draco chunk: triangle index out of range");
  check_positions(mesh.positions, q, "draco chunk: vertex ");

  draco::Mesh dm;
  dm.set_num_points(uint32_t(nv));
  const int pos_id = dm.AddAttribute(float3_attribute(draco::GeometryAttribute::POSITION), true,
                                     uint32_t(nv));
  draco::PointAttribute* pos = dm.attribute(pos_id);
  for (size_t v = 0; v < nv; ++v)
    pos->SetAttributeValue(draco::AttributeValueIndex(uint32_t(v)), &mesh.positions[3 * v]);
  int nrm_id = -1;
  if (!mesh.normals.empty()) {
    nrm_id = dm.AddAttribute(float3_attribute(draco::GeometryAttribute::NORMAL), true,
                             uint32_t(nv));
    draco::PointAttribute* nrm = dm.attribute(nrm_id);
    for (size_t v = 0; v < nv; ++v)
      nrm->SetAttributeValue(draco::AttributeValueIndex(uint32_t(v)), &mesh.normals[3 * v]);
  }
  // Generic attributes, each with its frame-wide explicit quantization and its name.
  std::vector<std::pair<int, const AttributeQuantization*>> generic;
  for (const VertexAttribute& a : mesh.attributes) {
    const AttributeQuantization* aq = nullptr;
    for (const AttributeQuantization& x : attributes)
      if (x.name == a.name) aq = &x;
    if (!aq || aq->components != a.components || a.components < 1 || a.components > 3)
      throw Error(Stage::encode, "draco chunk: attribute '" + a.name +
                                     "' has no matching quantization");
    if (a.values.size() != nv * size_t(a.components))
      throw Error(Stage::encode, "draco chunk: attribute '" + a.name + "' has the wrong size");
    if (aq->bits < 1 || aq->bits > 30 || !(aq->range > 0.f))
      throw Error(Stage::encode, "draco chunk: invalid quantization of '" + a.name + "'");
    for (size_t i = 0; i < a.values.size(); ++i) {
      const int c = int(i % size_t(a.components));
      const float x = a.values[i];
      if (!(x >= aq->origin[c]) || !(double(x) <= double(aq->origin[c]) + double(aq->range)))
        throw Error(Stage::encode, "draco chunk: attribute '" + a.name + "' value " +
                                       std::to_string(x) + " lies outside its quantization range");
    }
    const int id = dm.AddAttribute(float_attribute(draco::GeometryAttribute::GENERIC,
                                                   a.components),
                                   true, uint32_t(nv));
    draco::PointAttribute* att = dm.attribute(id);
    for (size_t v = 0; v < nv; ++v)
      att->SetAttributeValue(draco::AttributeValueIndex(uint32_t(v)),
                             &a.values[v * size_t(a.components)]);
    auto md = std::make_unique<draco::AttributeMetadata>();
    md->AddEntryString("name", a.name);
    dm.AddAttributeMetadata(id, std::move(md));
    generic.push_back({id, aq});
  }
  dm.SetNumFaces(nt);
  for (size_t t = 0; t < nt; ++t) {
    draco::Mesh::Face f;
    for (int c = 0; c < 3; ++c) f[c] = draco::PointIndex(mesh.triangles[3 * t + c]);
    dm.SetFace(draco::FaceIndex(uint32_t(t)), f);
  }

  draco::ExpertEncoder enc(dm);
  enc.SetAttributeExplicitQuantization(pos_id, q.bits, 3, q.origin.data(), q.range);
  set_exact_quantization_options(enc, pos_id, 3, q.origin.data(), q.range);
  if (nrm_id >= 0) enc.SetAttributeQuantization(nrm_id, kDracoNormalBits);
  for (const auto& [id, aq] : generic) {
    enc.SetAttributeExplicitQuantization(id, aq->bits, aq->components, aq->origin.data(),
                                         aq->range);
    set_exact_quantization_options(enc, id, aq->components, aq->origin.data(), aq->range);
  }
  enc.SetSpeedOptions(speed, speed);
  if (settings.edgebreaker >= 0)
    enc.options().SetGlobalInt("edgebreaker_method", settings.edgebreaker);
  if (settings.position_prediction >= 0)
    enc.SetAttributePredictionScheme(pos_id, settings.position_prediction);
  // Edgebreaker. A brick with Extended-MC feature vertices can hold a neighbour cell's feature
  // vertex in separate fans (its flipped triangles), which edgebreaker splits into copies at
  // the same position (the weld by exact position joins them again): the chunk then decodes to
  // more vertices than the mesh had, and *encoded_vertices says how many (Draco 1.5.5's
  // ExpertEncoder does not report it: such chunks are decoded once to count).
  enc.SetEncodingMethod(draco::MESH_EDGEBREAKER_ENCODING);
  std::vector<uint8_t> bytes = encode_to_bytes(enc, "draco chunk: ");
  if (encoded_vertices) {
    const bool features = std::any_of(mesh.keys.begin(), mesh.keys.end(),
                                      is_feature_key);
    *encoded_vertices = features ? decode_draco_chunk(bytes).vertex_count() : nv;
  }
  return bytes;
}

std::vector<uint8_t> encode_draco_points(const PointSet& p, const Quantization& q) {
  const size_t n = p.size();
  if (n == 0) throw Error(Stage::encode, "draco points: refusing to encode an empty point set");
  if (p.positions.size() != 3 * n || p.radius.size() != n ||
      (!p.velocity.empty() && p.velocity.size() != 3 * n) || (!p.id.empty() && p.id.size() != n))
    throw Error(Stage::encode, "draco points: inconsistent array sizes");
  if (n > uint32_t(INT32_MAX)) throw Error(Stage::encode, "draco points: too many points");
  check_positions(p.positions, q, "draco points: point ");
  draco::PointCloud pc;
  pc.set_num_points(uint32_t(n));
  auto add = [&](draco::GeometryAttribute::Type type, draco::DataType dt, int comps,
                 const void* data, size_t elem_bytes, const char* name) {
    draco::GeometryAttribute ga;
    ga.Init(type, nullptr, int8_t(comps), dt, false, int64_t(elem_bytes) * comps, 0);
    const int id = pc.AddAttribute(ga, true, uint32_t(n));
    draco::PointAttribute* att = pc.attribute(id);
    const uint8_t* bytes = static_cast<const uint8_t*>(data);
    for (size_t v = 0; v < n; ++v)
      att->SetAttributeValue(draco::AttributeValueIndex(uint32_t(v)),
                             bytes + v * elem_bytes * size_t(comps));
    if (name) {
      auto md = std::make_unique<draco::AttributeMetadata>();
      md->AddEntryString("name", name);
      pc.AddAttributeMetadata(id, std::move(md));
    }
    return id;
  };
  const int pos_id = add(draco::GeometryAttribute::POSITION, draco::DT_FLOAT32, 3,
                         p.positions.data(), 4, nullptr);
  add(draco::GeometryAttribute::GENERIC, draco::DT_FLOAT32, 1, p.radius.data(), 4, "radius");
  if (!p.velocity.empty())
    add(draco::GeometryAttribute::GENERIC, draco::DT_FLOAT32, 3, p.velocity.data(), 4, "velocity");
  int id_id = -1;
  if (!p.id.empty()) {
    // Four 16-bit words, low first: Draco's entropy coder sizes a histogram by the largest
    // symbol, so 32-bit words of large ids fail in 1.5.5.
    std::vector<uint16_t> words(4 * n);
    for (size_t v = 0; v < n; ++v)
      for (int w = 0; w < 4; ++w) words[4 * v + w] = uint16_t(uint64_t(p.id[v]) >> (16 * w));
    id_id = add(draco::GeometryAttribute::GENERIC, draco::DT_UINT16, 4, words.data(), 2, "id");
  }
  draco::ExpertEncoder enc(pc);
  enc.SetAttributeExplicitQuantization(pos_id, q.bits, 3, q.origin.data(), q.range);
  set_exact_quantization_options(enc, pos_id, 3, q.origin.data(), q.range);
  if (id_id >= 0) enc.SetAttributePredictionScheme(id_id, draco::PREDICTION_NONE);
  enc.SetSpeedOptions(kDracoPointSpeed, kDracoPointSpeed);
  enc.SetEncodingMethod(draco::POINT_CLOUD_SEQUENTIAL_ENCODING);
  return encode_to_bytes(enc, "draco points: ");
}

PointSet decode_draco_points(std::span<const uint8_t> bytes, DracoAttributeIds* ids) {
  const std::unique_ptr<draco::PointCloud> pc =
      decode_geometry<draco::PointCloud>(bytes, "draco points");
  const draco::PointAttribute* pos = pc->GetNamedAttribute(draco::GeometryAttribute::POSITION);
  if (!pos || pos->num_components() != 3)
    throw Error(Stage::input, "draco points: no 3-component position attribute");
  PointSet out;
  const uint32_t np = pc->num_points();
  copy_float3(*pos, np, out.positions);
  if (ids) ids->position = int(pos->unique_id());
  for (int32_t i = 0; i < pc->num_attributes(); ++i) {
    const draco::PointAttribute* att = pc->attribute(i);
    if (att->attribute_type() != draco::GeometryAttribute::GENERIC) continue;
    const draco::AttributeMetadata* md = pc->GetAttributeMetadataByAttributeId(i);
    std::string name;
    if (!md || !md->GetEntryString("name", &name)) continue;
    if (name == "radius" && att->num_components() == 1) {
      copy_floats(*att, np, 1, out.radius);
      if (ids) ids->generic.push_back(int(att->unique_id()));
    } else if (name == "velocity" && att->num_components() == 3) {
      copy_floats(*att, np, 3, out.velocity);
      if (ids) ids->generic.push_back(int(att->unique_id()));
    } else if (name == "id" && att->num_components() == 4) {
      out.id.resize(np);
      for (uint32_t v = 0; v < np; ++v) {
        uint16_t w[4];
        if (!att->ConvertValue<uint16_t>(att->mapped_index(draco::PointIndex(v)), 4, w))
          throw Error(Stage::input, "draco points: id cannot be read");
        uint64_t u = 0;
        for (int k = 0; k < 4; ++k) u |= uint64_t(w[k]) << (16 * k);
        out.id[v] = int64_t(u);
      }
    }
  }
  if (out.radius.size() != np)
    throw Error(Stage::input, "draco points: no radius attribute");
  return out;
}

DecodedMesh decode_draco_chunk(std::span<const uint8_t> bytes, DracoAttributeIds* ids) {
  const std::unique_ptr<draco::Mesh> m = decode_geometry<draco::Mesh>(bytes, "draco chunk");

  const draco::PointAttribute* pos = m->GetNamedAttribute(draco::GeometryAttribute::POSITION);
  if (!pos || pos->num_components() != 3)
    throw Error(Stage::input, "draco chunk: no 3-component position attribute");
  DecodedMesh out;
  const uint32_t np = m->num_points();
  copy_float3(*pos, np, out.positions);
  if (const draco::PointAttribute* nrm = m->GetNamedAttribute(draco::GeometryAttribute::NORMAL)) {
    if (nrm->num_components() != 3)
      throw Error(Stage::input, "draco chunk: normal attribute is not 3-component");
    copy_float3(*nrm, np, out.normals);
    if (ids) ids->normal = int(nrm->unique_id());
  }
  if (ids) ids->position = int(pos->unique_id());
  for (int32_t i = 0; i < m->num_attributes(); ++i) {
    const draco::PointAttribute* att = m->attribute(i);
    if (att->attribute_type() != draco::GeometryAttribute::GENERIC) continue;
    const draco::AttributeMetadata* md = m->GetAttributeMetadataByAttributeId(i);
    std::string name;
    if (!md || !md->GetEntryString("name", &name) || name.empty()) continue;
    const int comps = att->num_components();
    if (comps < 1 || comps > 4)
      throw Error(Stage::input, "draco chunk: attribute '" + name + "' has " +
                                    std::to_string(comps) + " components");
    VertexAttribute a;
    a.name = name;
    a.components = comps;
    copy_floats(*att, np, comps, a.values);
    out.attributes.push_back(std::move(a));
    if (ids) ids->generic.push_back(int(att->unique_id()));
  }
  const uint32_t nf = m->num_faces();
  out.triangles.resize(size_t(nf) * 3);
  for (uint32_t f = 0; f < nf; ++f) {
    const draco::Mesh::Face& face = m->face(draco::FaceIndex(f));
    for (int c = 0; c < 3; ++c) {
      const uint32_t p = face[c].value();
      if (p >= np) throw Error(Stage::input, "draco chunk: face index out of range");
      out.triangles[3 * size_t(f) + c] = p;
    }
  }
  return out;
}

}  // namespace surfstream
