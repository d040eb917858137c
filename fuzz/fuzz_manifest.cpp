// libFuzzer target: io/manifest.h — read_manifest on the bytes (as manifest.json) and
// from_json on the parsed JSON; an accepted manifest must survive to_json -> from_json with
// the same serialisation (what write_manifest_atomic relies on when a cache is resumed).
#include <cstdlib>

#include "engine/error.h"
#include "fuzz_common.h"
#include "fuzz_manifest_check.h"
#include "io/manifest.h"

using namespace surfstream;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = fuzz::write_temp_input(data, size, ".manifest.json");
  try {
    (void)read_manifest(path);
  } catch (const Error&) {
  }
  nlohmann::json j = nlohmann::json::parse(data, data + size, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return 0;
  Manifest m;
  try {
    from_json(j, m);
  } catch (const Error&) {
    return 0;
  } catch (const nlohmann::json::exception&) {  // read_manifest wraps these into Error
    return 0;
  }
  fuzz::check_manifest_round_trip(m);
  return 0;
}
