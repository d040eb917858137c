// libFuzzer target: formats/hdf5_reader.h — an HDF5 file through list_h5part_steps and
// open_hdf5_reader (its only Step#N group, then /positions as an N×3 dataset), every block read.
// libhdf5 is Debian's uninstrumented library, and 1.10 crashes on some corrupt files (out-of-bounds
// reads of sizes it trusts): each input is parsed in a fork()ed child (fuzz/forked_parse.h); a child
// that dies with its top frame inside libhdf5 is a libhdf5 crash (counted, saved as
// hdf5-crash-<xxh64>, not a failure), one that dies in our code fails the target.
// SURFSTREAM_FUZZ_SELFTEST=ours|library forces a crash in our code / inside libhdf5 (run_all.sh --quick).
#include <H5public.h>

#include <cstdint>
#include <cstdlib>
#include <string>

#include "formats/hdf5_reader.h"
#include "forked_parse.h"
#include "fuzz_common.h"

namespace {

using namespace surfstream;

std::string g_h5part;  // the same bytes as a .h5part (the steps' path)

void selftest_crash() {
  if (fuzz::forked::selftest() == fuzz::forked::kSelftestOurs) std::abort();
  if (fuzz::forked::selftest() == fuzz::forked::kSelftestLibrary)
    H5free_memory(reinterpret_cast<void*>(uintptr_t(64)));  // libhdf5 frees a pointer it never allocated
}

void parse(const std::string& path) {
  try {
    (void)list_h5part_steps(g_h5part);
    selftest_crash();
  } catch (const Error&) {
  }
  for (const auto& [p, dataset] : {std::pair<std::string, const char*>{path, "positions"}, {g_h5part, ""}}) {
    try {
      std::unique_ptr<ParticleReader> r = open_hdf5_reader(p, dataset);
      if (!r) std::abort();
      selftest_crash();
      (void)fuzz::drain(*r);
    } catch (const Error&) {
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int* argc, char*** argv) {
  fuzz::forked::Library lib;
  lib.target = "fuzz_hdf5";
  lib.name = "libhdf5";
  lib.crash_prefix = "hdf5-crash-";
  lib.frames = {"libhdf5", "libsz", "libaec", "libz.so"};
  lib.prefixes = {"H5"};
  lib.crash_by_frame = true;
  lib.child_leak_check = false;  // libhdf5's free lists grow every child; leaks are checked in process
  (void)fuzz::forked::initialize(argc, argv, std::move(lib));
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = fuzz::write_temp_input(data, size, ".h5");
  g_h5part = fuzz::write_temp_input(data, size, ".h5part");
  return fuzz::forked::run(data, size, path, parse);
}

// libhdf5 1.10 leaks a few internal allocations on some corrupt files' error paths (LeakSanitizer:
// direct leaks allocated inside libhdf5_serial.so, nothing of ours): reported as such, not as ours.
extern "C" const char* __lsan_default_suppressions() { return "leak:libhdf5_serial.so\n"; }
// libhdf5 mallocs sizes read from the file (H5C_protect: 2^63 seen); in a release build malloc
// returns null and libhdf5 reports an error (the CLI gives one line), so here too. A small
// quarantine keeps this process's RSS (which every fork copies the page tables of) low.
extern "C" const char* __asan_default_options() { return "allocator_may_return_null=1:quarantine_size_mb=16"; }
