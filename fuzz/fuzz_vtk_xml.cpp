// libFuzzer target: formats/vtk_xml_reader.h through open_vtk_xml_reader (every block read; Error = rejected).
#include "formats/vtk_xml_reader.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return surfstream::fuzz::run_reader(data, size, ".vtu", [&](const std::string& p) {
    return surfstream::open_vtk_xml_reader(p);
  });
}
