// libFuzzer target: formats/csv_reader.h through open_csv_reader (every block read; Error = rejected).
#include "formats/csv_reader.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return surfstream::fuzz::run_reader(data, size, ".csv", [&](const std::string& p) {
    return surfstream::open_csv_reader(p);
  });
}
