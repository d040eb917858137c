// libFuzzer target: formats/vdb_points_reader.h (the OpenVDB PointDataGrid reader).
//
// Our code is built with the sanitizers; OpenVDB is Debian's uninstrumented libopenvdb. Per input:
//  1. check_vdb_points_file (our container pre-validation) runs in this process: Error = rejected.
//  2. An input it accepts is parsed (open_vdb_points_reader + every block) in a fork()ed child by
//     fuzz/forked_parse.h. The reader stores in a shared page which OpenVDB call is running
//     (detail::vdb_openvdb_call: nonzero only while OpenVDB parses file bytes): a child that dies
//     inside one is an OpenVDB crash (counted, saved as openvdb-crash-<xxh64>, not a failure); one
//     that dies outside is ours (re-run in process: a failure). A leak is OpenVDB's when its
//     allocation's first frame is in OpenVDB or its libraries.
// Why fork per input rather than libFuzzer's -fork mode: -fork=N runs whole fuzzing jobs in children and
// treats every crash alike (stop, or -ignore_crashes), with no -runs determinism for the test suite;
// per-input fork keeps -seed/-runs reproducible and lets us tell OpenVDB's crashes from ours.
// TBB is limited to one thread (no worker threads exist when we fork).
// SURFSTREAM_FUZZ_SELFTEST=ours|library makes every accepted input crash outside / inside an OpenVDB
// call (the harness's own test, run by fuzz/run_all.sh --quick).
#include <signal.h>

#include <tbb/global_control.h>

#include <cstdint>
#include <cstdlib>
#include <memory>
#include <string>

#include "formats/vdb_points_reader.h"
#include "forked_parse.h"
#include "fuzz_common.h"

// Child allocations above 1 GiB are reported by ASan (allocation-size-too-big) before libFuzzer's
// -malloc_limit_mb hook (which would write an oom- artifact from the child) sees them.
// A small quarantine keeps this process's RSS (which every fork copies the page tables of) low.
extern "C" const char* __asan_default_options() { return "max_allocation_size_mb=1024:quarantine_size_mb=16"; }

namespace {

using namespace surfstream;

const char* call_name(int c) {
  switch (c) {
    case detail::kVdbCallOpen: return "io::File::open (header, file metadata, grid descriptors)";
    case detail::kVdbCallMetadata: return "io::File::readAllGridMetadata";
    case detail::kVdbCallReadGrid: return "io::File::readGrid (topology)";
    case detail::kVdbCallPointCount: return "points::pointCount (delay-loaded voxel buffers)";
    case detail::kVdbCallLeafAttributes: return "AttributeHandle (delay-loaded attribute arrays)";
    case detail::kVdbCallRelease: return "grid release";
    default: return "an OpenVDB call";
  }
}

// Parses the file as the CLI does: open, info, every block.
void parse(const std::string& path) {
  try {
    std::unique_ptr<ParticleReader> r = open_vdb_points_reader(path);
    if (!r) std::abort();
    if (fuzz::forked::selftest() == fuzz::forked::kSelftestOurs) std::abort();  // a crash in our code
    if (fuzz::forked::selftest() == fuzz::forked::kSelftestLibrary) {           // inside an OpenVDB call
      if (detail::vdb_openvdb_call) *detail::vdb_openvdb_call = detail::kVdbCallReadGrid;
      ::raise(SIGSEGV);
    }
    const ParticleFileInfo& info = r->info();
    ParticleBlock b;
    int64_t total = 0;
    for (int guard = 0; guard < (1 << 20); ++guard) {
      const size_t n = r->read(b, 997);
      if (n == 0) break;
      if (n > 997 || b.size() != n || b.y.size() != n || b.z.size() != n) std::abort();
      total += int64_t(n);
    }
    // No more points than the leaves' offsets declare (fewer: points in inactive voxels are skipped).
    if (total > info.declared_count) std::abort();
  } catch (const Error&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int* argc, char*** argv) {
  static tbb::global_control one_thread(tbb::global_control::max_allowed_parallelism, 1);
  fuzz::forked::Library lib;
  lib.target = "fuzz_vdb_points";
  lib.name = "OpenVDB";
  lib.crash_prefix = "openvdb-crash-";
  lib.frames = {"libopenvdb", "openvdb::", "libtbb", "libblosc", "libboost", "libImath", "liblog4cplus", "libz.so"};
  lib.call_name = call_name;
  detail::vdb_openvdb_call = fuzz::forked::initialize(argc, argv, std::move(lib));
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = fuzz::write_temp_input(data, size, ".vdb");
  try {
    check_vdb_points_file(path);  // our code, in this process
  } catch (const Error&) {
    return 0;
  }
  return fuzz::forked::run(data, size, path, parse);
}
