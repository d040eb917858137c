// libFuzzer target: formats/xyz_reader.h through open_xyz_reader, float32 or (first byte odd)
// float64 triples (every block read; Error = rejected).
#include "formats/xyz_reader.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return surfstream::fuzz::run_reader(data, size, ".xyz", [&](const std::string& p) {
    return surfstream::open_xyz_reader(p, size > 0 && (data[0] & 1));
  });
}
