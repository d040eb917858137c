// Manifest vertex attributes: a frame's attribute quantizations round-trip exactly, are
// omitted from the JSON when a frame has none (older manifests read as none), and malformed
// records are refused with a one-line error naming the field.
#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>

#include "engine/error.h"
#include "io/manifest.h"

using namespace surfstream;
using json = nlohmann::json;

namespace {

Manifest attr_manifest() {
  Manifest m;
  m.header.lattice.dx = 0.005;
  m.header.brick_cells = 16;
  m.header.method = "zb05";
  m.header.parameters = {{"attributes", {"velocity", "density"}}};
  FrameRecord f;
  f.index = 3;
  f.source = "p.ply";
  f.complete = true;
  f.quantization = make_quantization(Lattice{{0, 0, 0}, 0.005}, {-1, -1, -1}, {1, 1, 1});
  f.attributes = {
      make_attribute_quantization("velocity", 3, {-1.0f / 3.0f, -2.5f, 0.1f}, {1.f, 0.5f, 0.2f}),
      make_attribute_quantization("density", 1, {997.25f, 0, 0}, {1003.125f, 0, 0})};
  m.frames.push_back(f);
  FrameRecord g = f;
  g.index = 4;
  g.attributes.clear();
  m.frames.push_back(g);
  return m;
}

}  // namespace

TEST_CASE("manifest: vertex attributes round trip, absent when a frame has none",
          "[manifest][attributes]") {
  const Manifest m = attr_manifest();
  json j;
  to_json(j, m);
  const json& ja = j["frames"][0]["attributes"];
  REQUIRE(ja.size() == 2);
  CHECK(ja[0]["name"] == "velocity");
  CHECK(ja[0]["components"] == 3);
  CHECK(ja[0]["origin"].size() == 3);
  CHECK(ja[0]["bits"] == 16);
  CHECK(ja[1]["origin"].size() == 1);
  CHECK(ja[1]["step"].get<double>() == double(m.frames[0].attributes[1].step()));
  CHECK_FALSE(j["frames"][1].contains("attributes"));
  Manifest r;
  from_json(json::parse(j.dump()), r);
  REQUIRE(r.frames.size() == 2);
  CHECK(r.frames[0].attributes == m.frames[0].attributes);
  CHECK(r.frames[1].attributes.empty());

  auto broken = [&](auto edit) {
    json b = j;
    edit(b["frames"][0]["attributes"]);
    Manifest x;
    try {
      from_json(b, x);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  CHECK(broken([](json& a) { a[0]["components"] = 4; }).find("attributes[0].components") !=
        std::string::npos);
  CHECK(broken([](json& a) { a[0]["origin"] = {1.0, 2.0}; }).find("origin") != std::string::npos);
  CHECK(broken([](json& a) { a[1]["range"] = 0.0; }).find("range") != std::string::npos);
  CHECK(broken([](json& a) { a[1]["name"] = "velocity"; }).find("duplicate") != std::string::npos);
  CHECK(broken([](json& a) { a[0]["origin"][0] = 0.1; }).find("float32") != std::string::npos);
  CHECK(broken([](json& a) { a = "x"; }).find("expected an array") != std::string::npos);
}
