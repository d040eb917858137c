// libFuzzer target: io/manifest.h — read_manifest on the bytes (as manifest.json) and
// from_json on the parsed JSON; an accepted manifest must survive to_json -> from_json with
// the same serialisation (what write_manifest_atomic relies on when a cache is resumed).
#include <cstdlib>

#include "engine/error.h"
#include "fuzz_common.h"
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
  nlohmann::json a;
  to_json(a, m);
  Manifest m2;
  try {
    from_json(a, m2);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "accepted manifest does not re-parse after to_json: %s\n", e.what());
    std::abort();
  }
  nlohmann::json b;
  to_json(b, m2);
  if (a.dump() != b.dump()) {
    std::fprintf(stderr, "manifest round trip changed:\n%s\n%s\n", a.dump().c_str(), b.dump().c_str());
    std::abort();
  }
  return 0;
}
