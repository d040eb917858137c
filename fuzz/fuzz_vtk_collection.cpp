// libFuzzer target: formats/vtk_collection.h — a .pvd through read_pvd and a .pvtu/.pvtp through
// open_vtk_parallel_reader (its pieces resolve next to the temp file and are mostly absent).
#include "formats/vtk_collection.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = surfstream::fuzz::write_temp_input(data, size, ".pvd");
  try {
    (void)surfstream::read_pvd(path);
  } catch (const surfstream::Error&) {
  }
  return surfstream::fuzz::run_reader(data, size, ".pvtu", [&](const std::string& p) {
    return surfstream::open_vtk_parallel_reader(p);
  });
}
