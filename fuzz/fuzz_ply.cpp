// libFuzzer target: formats/ply_reader.h through open_ply_reader (every block read; Error = rejected).
#include "formats/ply_reader.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return surfstream::fuzz::run_reader(data, size, ".ply", [&](const std::string& p) {
    return surfstream::open_ply_reader(p);
  });
}
