// libFuzzer target: formats/bgeo_reader.h through open_bgeo_reader (every block read; Error = rejected).
#include "formats/bgeo_reader.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return surfstream::fuzz::run_reader(data, size, ".bgeo", [&](const std::string& p) {
    return surfstream::open_bgeo_reader(p);
  });
}
