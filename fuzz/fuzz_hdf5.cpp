// libFuzzer target: formats/hdf5_reader.h — an HDF5 file through list_h5part_steps and
// open_hdf5_reader (its only Step#N group, then /positions as an N×3 dataset). libhdf5 itself is
// not instrumented: what it does wrong inside shows as a crash or leak only through our calls.
#include "formats/hdf5_reader.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = surfstream::fuzz::write_temp_input(data, size, ".h5part");
  try {
    (void)surfstream::list_h5part_steps(path);
  } catch (const surfstream::Error&) {
  }
  surfstream::fuzz::run_reader(data, size, ".h5", [&](const std::string& p) {
    return surfstream::open_hdf5_reader(p, "positions");
  });
  return surfstream::fuzz::run_reader(data, size, ".h5part", [&](const std::string& p) {
    return surfstream::open_hdf5_reader(p, "");
  });
}

// libhdf5 1.10 leaks a few internal allocations on some corrupt files' error paths (LeakSanitizer:
// direct leaks allocated inside libhdf5_serial.so, nothing of ours): reported as such, not as ours.
extern "C" const char* __lsan_default_suppressions() { return "leak:libhdf5_serial.so\n"; }
// libhdf5 mallocs sizes read from the file (H5C_protect: 2^63 seen); in a release build malloc
// returns null and libhdf5 reports an error (the CLI gives one line), so here too.
extern "C" const char* __asan_default_options() { return "allocator_may_return_null=1"; }
