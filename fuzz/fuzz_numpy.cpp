// libFuzzer target: formats/numpy_reader.h — .npy through open_npy_reader and .npz (zip members,
// stored or deflated) through open_npz_reader, chosen by the input's magic (Error = rejected).
#include "formats/numpy_reader.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const bool zip = size >= 2 && data[0] == 'P' && data[1] == 'K';
  return surfstream::fuzz::run_reader(data, size, zip ? ".npz" : ".npy", [&](const std::string& p) {
    return zip ? surfstream::open_npz_reader(p) : surfstream::open_npy_reader(p);
  });
}
