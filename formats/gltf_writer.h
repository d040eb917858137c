// gltf_writer.h — writes existing Draco chunks as one glTF 2.0 binary (.glb), no re-encoding.
// Reference: glTF 2.0 §4.4 (GLB container), KHR_draco_mesh_compression (one primitive per chunk:
// a bufferView holding the .drc bytes verbatim + accessors without bufferView whose count,
// componentType, type and min/max come from decoding the chunk). Named generic attributes map to
// glTF custom attributes "_" + upper-case name (velocity -> _VELOCITY VEC3 float, density ->
// _DENSITY SCALAR float) in the primitive's and the extension's attribute maps.
// Limits: the whole GLB (all chunk bytes) is assembled in memory; < 4 GiB (GLB's uint32 length).
#pragma once
#include <array>
#include <cstdint>
#include <optional>
#include <ostream>
#include <span>
#include <string>
#include <vector>

#include "formats/decoded_mesh.h"

namespace surfstream {

/// What a glTF primitive needs to know about one Draco chunk, from decoding it once.
struct DracoPrimitiveInfo {
  uint64_t vertices = 0;   ///< decoded point count (accessor count of POSITION / NORMAL)
  uint64_t triangles = 0;  ///< decoded face count (indices accessor count = 3 * triangles)
  int position_id = -1;    ///< Draco unique id of POSITION in the bitstream
  int normal_id = -1;      ///< Draco unique id of NORMAL; -1 when the chunk has no normals
  std::array<float, 3> position_min{}, position_max{};
  std::array<float, 3> normal_min{}, normal_max{};
  uint32_t index_min = 0, index_max = 0;
  struct Custom {
    std::string semantic;  ///< "_VELOCITY", "_DENSITY"
    int id = -1;           ///< Draco unique id
    int components = 1;    ///< 1..4 (SCALAR, VEC2, VEC3, VEC4)
    std::vector<float> min, max;
  };
  std::vector<Custom> custom;  ///< the chunk's named generic attributes, in chunk order
};

/// The glTF custom attribute semantic of a vertex attribute name: "_" + upper case.
std::string gltf_custom_semantic(const std::string& name);

/// Decodes `drc` with decode_draco_chunk (Error(Stage::input) on bad data) and summarises it.
/// Also Error(Stage::input) for a chunk with no triangles (glTF accessors need count >= 1).
DracoPrimitiveInfo inspect_draco_chunk(std::span<const uint8_t> drc);

struct GltfDracoPrimitive {
  std::span<const uint8_t> drc;  ///< embedded verbatim as one bufferView
  DracoPrimitiveInfo info;
  std::string name;  ///< optional; recorded in the primitive's extras ("b_1_-2_3")
};

struct GltfSceneOptions {
  std::string name = "surfstream";  ///< node / mesh / scene name
  /// Up axis of the data ("x", "y", "z"); glTF is +Y up, so "z" and "x" add a node rotation
  /// (the accessor values stay the data's own). nullopt / "y": no rotation.
  std::optional<std::string> up_axis;
  std::string generator = "surfstream";
  std::string extras_json;  ///< optional JSON object text stored as the asset's extras
  /// Spray points (optional): a second node and mesh "spray" with one POINTS primitive whose
  /// accessors are plain float arrays (POSITION, _RADIUS, _VELOCITY when present; Draco's glTF
  /// extension covers triangles only). Ids are not exported (glTF has no 64-bit attributes).
  const PointSet* points = nullptr;
};

/// Writes the GLB: header (magic "glTF", version 2), JSON chunk (space padded) and BIN chunk
/// (zero padded), every bufferView 4-byte aligned; one node, one mesh with one primitive per
/// entry (none when `prims` is empty: the node then has no mesh), extensionsUsed and
/// extensionsRequired = ["KHR_draco_mesh_compression"]. Error(Stage::output) when the result
/// would exceed GLB's 4 GiB or the stream fails.
void write_glb_draco(std::ostream& out, std::span<const GltfDracoPrimitive> prims,
                     const GltfSceneOptions& options = {});

/// The GLB as bytes (same content as write_glb_draco).
std::vector<uint8_t> build_glb_draco(std::span<const GltfDracoPrimitive> prims,
                                     const GltfSceneOptions& options = {});

}  // namespace surfstream
