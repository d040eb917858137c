// fuzz_common.h — shared helpers of the libFuzzer targets (fuzz/build.sh builds them).
// Readers take a path, so each input is written to one per-process temp file and read back
// through the reader's open_* function; surfstream::Error is the expected rejection.
#pragma once
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "engine/error.h"
#include "formats/particle_reader.h"

namespace surfstream::fuzz {

/// $TMPDIR/surfstream_fuzz_<name>_<pid>, created now and removed at exit (call once per name:
/// keep the result in a static).
inline std::filesystem::path scratch_dir(const std::string& name) {
  static std::vector<std::filesystem::path>* dirs = [] {
    auto* v = new std::vector<std::filesystem::path>;
    std::atexit([] {
      for (const auto& d : *dirs) {
        std::error_code ec;
        std::filesystem::remove_all(d, ec);
      }
    });
    return v;
  }();
  auto d = std::filesystem::temp_directory_path() /
           ("surfstream_fuzz_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(d);
  dirs->push_back(d);
  return d;
}

/// Writes the input to $TMPDIR/surfstream_fuzz_input_<pid>/input<ext> (rewritten per input).
inline std::string write_temp_input(const uint8_t* data, size_t size, const std::string& ext) {
  static const std::filesystem::path dir = scratch_dir("input");
  const std::string path = (dir / ("input" + ext)).string();
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) std::abort();
  if (size && std::fwrite(data, 1, size, f) != size) std::abort();
  std::fclose(f);
  return path;
}

[[noreturn]] inline void invariant_failed(const char* what) {
  std::fprintf(stderr, "fuzz reader: invariant violated: %s\n", what);
  std::abort();
}

/// Reads every block; checks the invariants the pipeline relies on: each block's arrays have
/// one entry per particle (attribute arrays exactly for the attributes info() declares), and
/// a reader that reaches the end of its data without an error delivered exactly the particle
/// count its header declared (when it declared one). Returns the count delivered.
inline uint64_t drain(ParticleReader& r) {
  const ParticleFileInfo& info = r.info();
  const AttributeSet want = info.attributes;
  ParticleBlock b;
  uint64_t total = 0;
  for (int guard = 0; guard < (1 << 20); ++guard) {
    const size_t n = r.read(b, 997);
    if (n == 0) break;
    if (n > 997 || b.size() != n || b.y.size() != n || b.z.size() != n)
      invariant_failed("position arrays differ from the block count");
    if (b.id.size() != (want.id ? n : 0)) invariant_failed("id array vs declared attributes");
    const size_t nv = want.velocity ? n : 0;
    if (b.vx.size() != nv || b.vy.size() != nv || b.vz.size() != nv)
      invariant_failed("velocity arrays vs declared attributes");
    if (b.density.size() != (want.density ? n : 0))
      invariant_failed("density array vs declared attributes");
    total += n;
  }
  if (info.declared_count >= 0 && total != uint64_t(info.declared_count))
    invariant_failed("particles delivered differ from the header's declared count");
  return total;
}

/// Opens the file with `open` (a callable returning unique_ptr<ParticleReader>) and drains it.
template <class Open>
int run_reader(const uint8_t* data, size_t size, const std::string& ext, Open&& open) {
  const std::string path = write_temp_input(data, size, ext);
  try {
    std::unique_ptr<ParticleReader> r = open(path);
    if (!r) std::abort();
    (void)drain(*r);
  } catch (const Error&) {
  }
  return 0;
}

}  // namespace surfstream::fuzz
