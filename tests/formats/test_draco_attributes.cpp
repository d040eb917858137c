// Draco chunks with vertex attributes: named GENERIC attributes decode to exactly Draco's
// quantize/dequantize of the input under the frame's explicit AttributeQuantization (so equal
// inputs in two chunks decode equal), and bad attribute input is refused.
#include <catch2/catch.hpp>

#include <cmath>
#include <map>

#include "engine/error.h"
#include "engine/quantization.h"
#include "formats/draco_chunk.h"
#include "tests/io/cache_test_meshes.h"

using namespace surfstream;
using namespace surfstream::cachetest;

namespace {

/// Draco's quantize + dequantize of v (float arithmetic as in AttributeQuantizationTransform).
float draco_roundtrip(float v, float origin, float range, int bits) {
  const float maxq = float(uint32_t((uint64_t(1) << bits) - 1));
  const int32_t n = int32_t(std::floor((v - origin) * (maxq / range) + 0.5f));
  return float(n) * (range / maxq) + origin;
}

}  // namespace

TEST_CASE("draco: vertex attributes decode exactly on the frame's attribute grid",
          "[draco][attributes]") {
  const SimpleMesh s = sphere(12, 0.5f, {0.1f, -0.2f, 0.3f});
  BrickMesh m = to_brick(s);
  const size_t nv = m.vertex_count();
  VertexAttribute vel{"velocity", 3, {}}, rho{"density", 1, {}};
  for (size_t v = 0; v < nv; ++v) {
    const float x = m.positions[3 * v], y = m.positions[3 * v + 1], z = m.positions[3 * v + 2];
    vel.values.insert(vel.values.end(), {std::sin(7.f * x), 2.f * y, -z});
    rho.values.push_back(1000.f + 10.f * x * y);
  }
  m.attributes = {vel, rho};
  const std::array<double, 3> lo{-1, -1, -1}, hi{1, 1, 1};
  const Quantization q = make_quantization(Lattice{{0, 0, 0}, 0.01}, lo, hi);
  const std::vector<AttributeQuantization> aq = {
      make_attribute_quantization("velocity", 3, {-1.1f, -1.5f, -0.9f}, {1.1f, 0.7f, 0.3f}),
      make_attribute_quantization("density", 1, {995.f, 0, 0}, {1003.f, 0, 0})};
  // One range for all components: the largest extent, one ulp up.
  CHECK(aq[0].range > 1.1f - -1.1f);
  CHECK(aq[0].range > 0.7f - -1.5f);
  CHECK(aq[0].range < 2.2f * (1.f + 1e-6f));
  CHECK(aq[0].origin == std::array<float, 3>{-1.1f, -1.5f, -0.9f});
  const std::vector<uint8_t> drc = encode_draco_chunk(m, q, kDracoMeshEncoder, aq);
  DracoAttributeIds ids;
  const DecodedMesh d = decode_draco_chunk(drc, &ids);
  REQUIRE(d.vertex_count() == nv);
  REQUIRE(d.attributes.size() == 2);
  CHECK(d.attributes[0].name == "velocity");
  CHECK(d.attributes[0].components == 3);
  CHECK(d.attributes[1].name == "density");
  CHECK(d.attributes[1].components == 1);
  CHECK(ids.generic.size() == 2);
  // Match decoded vertices to inputs by their (exactly predictable) decoded positions.
  std::map<std::array<float, 3>, size_t> input_of;
  for (size_t v = 0; v < nv; ++v) {
    std::array<float, 3> p;
    for (int a = 0; a < 3; ++a)
      p[a] = draco_roundtrip(m.positions[3 * v + a], q.origin[a], q.range, q.bits);
    input_of[p] = v;
  }
  size_t checked = 0;
  for (size_t v = 0; v < nv; ++v) {
    auto it = input_of.find({d.positions[3 * v], d.positions[3 * v + 1], d.positions[3 * v + 2]});
    REQUIRE(it != input_of.end());
    for (size_t k = 0; k < 2; ++k) {
      const int c = m.attributes[k].components;
      for (int j = 0; j < c; ++j) {
        const float in = m.attributes[k].values[it->second * c + j];
        const float out = d.attributes[k].values[v * c + j];
        REQUIRE(out == draco_roundtrip(in, aq[k].origin[j], aq[k].range, aq[k].bits));
        REQUIRE(std::fabs(out - in) <= aq[k].step());
        ++checked;
      }
    }
  }
  CHECK(checked == 4 * nv);
  // Deterministic bytes; a mesh without attributes is unchanged by passing quantizations.
  CHECK(encode_draco_chunk(m, q, kDracoMeshEncoder, aq) == drc);
  BrickMesh plain = m;
  plain.attributes.clear();
  CHECK(encode_draco_chunk(plain, q, kDracoMeshEncoder, aq) == encode_draco_chunk(plain, q));
  CHECK(decode_draco_chunk(encode_draco_chunk(plain, q)).attributes.empty());
}

TEST_CASE("draco: attributes without a quantization or outside it are refused",
          "[draco][attributes]") {
  const SimpleMesh s = sphere(6, 0.5f, {0.f, 0.f, 0.f});
  BrickMesh m = to_brick(s);
  m.attributes = {{"density", 1, std::vector<float>(m.vertex_count(), 1000.f)}};
  const Quantization q = make_quantization(Lattice{{0, 0, 0}, 0.01}, {-1, -1, -1}, {1, 1, 1});
  CHECK_THROWS_AS(encode_draco_chunk(m, q), Error);  // no quantization for "density"
  std::vector<AttributeQuantization> aq = {
      make_attribute_quantization("density", 1, {990.f, 0, 0}, {999.f, 0, 0})};
  CHECK_THROWS_AS(encode_draco_chunk(m, q, kDracoMeshEncoder, aq), Error);  // 1000 > 999
  aq = {make_attribute_quantization("density", 1, {1000.f, 0, 0}, {1000.f, 0, 0})};
  CHECK(aq[0].range == 1.f);  // constant: range 1, the value decodes exactly
  const DecodedMesh d = decode_draco_chunk(encode_draco_chunk(m, q, kDracoMeshEncoder, aq));
  REQUIRE(d.attributes.size() == 1);
  for (float x : d.attributes[0].values) REQUIRE(x == 1000.f);
  m.attributes[0].values.pop_back();
  CHECK_THROWS_AS(encode_draco_chunk(m, q, kDracoMeshEncoder, aq), Error);  // wrong size
  CHECK_THROWS_AS(make_attribute_quantization("v", 3, {0.f, NAN, 0.f}, {1.f, 1.f, 1.f}), Error);
}
