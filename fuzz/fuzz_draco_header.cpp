// libFuzzer target: decode_draco_chunk's (and inspect_draco_chunk's) own header validation.
// Debian's libdraco is not instrumented, so only inputs that FAIL our header checks (length,
// "DRACO" magic, bitstream major version 2, triangle-mesh geometry type) are passed in — they
// must be rejected with Error before Draco sees them; header-valid inputs are skipped.
#include <cstdlib>
#include <cstring>

#include "formats/draco_chunk.h"
#include "formats/gltf_writer.h"
#include "fuzz_common.h"

using namespace surfstream;

namespace {
// Mirrors decode_draco_chunk: "DRACO", major, minor, geometry type (1 = TRIANGULAR_MESH), ...
bool passes_header_checks(const uint8_t* d, size_t n) {
  return n >= 11 && std::memcmp(d, "DRACO", 5) == 0 && d[5] == 2 && d[7] == 1;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (passes_header_checks(data, size)) return 0;  // would reach uninstrumented Draco
  const std::span<const uint8_t> bytes(data, size);
  bool threw = false;
  try {
    (void)decode_draco_chunk(bytes);
  } catch (const Error&) {
    threw = true;
  }
  if (!threw) std::abort();
  threw = false;
  try {
    (void)inspect_draco_chunk(bytes);
  } catch (const Error&) {
    threw = true;
  }
  if (!threw) std::abort();
  return 0;
}
