// The up-front free-space check. See free_space.h.
#include "io/job/free_space.h"

#include <sys/statvfs.h>

#include <algorithm>
#include <string>

#include "engine/error.h"
#include "io/job/carried_state.h"
#include "io/memory_budget.h"

namespace surfstream {
namespace fs = std::filesystem;

void check_free_space(int64_t particles, const fs::path& outdir, const SpillSettings& spill,
                      size_t bytes_per_particle, uint64_t state_bytes_per_particle) {
  if (particles <= 0) return;
  auto free_at = [](fs::path p) -> uint64_t {
    std::error_code ec;
    while (!p.empty() && !fs::exists(p, ec)) p = p.parent_path();
    if (p.empty()) p = ".";
    struct statvfs sv {};
    if (statvfs(p.c_str(), &sv) != 0) return UINT64_MAX;
    return uint64_t(sv.f_bavail) * sv.f_frsize;
  };
  const uint64_t n = uint64_t(particles);
  // The cache, plus two frames' state files (the old one goes once the new frame is complete).
  const uint64_t cache_need =
      n * 4 + (state_bytes_per_particle ? carried_state_disk_bound(n * state_bytes_per_particle) : 0);
  const uint64_t raw = n * std::max<uint64_t>(20, bytes_per_particle);
  const uint64_t spill_need = raw > spill.buffer_budget ? raw * 6 / 20 : 0;
  const uint64_t out_free = free_at(fs::absolute(outdir));
  const uint64_t work_free = free_at(fs::absolute(spill.work_dir));
  if (out_free < cache_need + (out_free == work_free ? spill_need : 0))
    throw Error(Stage::output, outdir.string() + ": not enough free disk space (about " +
                                   format_size(cache_need + spill_need) + " needed, " +
                                   format_size(out_free) + " free)");
  if (work_free < spill_need)
    throw Error(Stage::output, spill.work_dir.string() +
                                   ": not enough free disk space for spill "
                                   "files (about " +
                                   format_size(spill_need) + " needed, " + format_size(work_free) +
                                   " free; use --work-dir)");
}

}  // namespace surfstream
