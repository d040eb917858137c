// Memory limit parsing and discovery. See memory_budget.h.
#include "io/memory_budget.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <unistd.h>

#include "engine/error.h"

namespace surfstream {

uint64_t parse_size(const std::string& text) {
  size_t used = 0;
  double v = 0;
  try {
    v = std::stod(text, &used);
  } catch (const std::exception&) {
    throw Error(Stage::settings, "bad size '" + text + "' (use e.g. 512M or 4G)");
  }
  std::string unit = text.substr(used);
  if (!unit.empty() && (unit.back() == 'B' || unit.back() == 'b') && unit.size() > 1)
    unit.pop_back();
  double mul = 1;
  if (unit.empty()) mul = 1;
  else if (unit == "k" || unit == "K") mul = 1024.0;
  else if (unit == "m" || unit == "M") mul = 1024.0 * 1024;
  else if (unit == "g" || unit == "G") mul = 1024.0 * 1024 * 1024;
  else if (unit == "t" || unit == "T") mul = 1024.0 * 1024 * 1024 * 1024;
  else throw Error(Stage::settings, "bad size unit in '" + text + "' (use k, M, G or T)");
  const double bytes = v * mul;
  if (!std::isfinite(bytes) || bytes < 1 || bytes > 1e18)
    throw Error(Stage::settings, "size '" + text + "' out of range");
  return uint64_t(bytes);
}

std::string format_size(uint64_t b) {
  char buf[64];
  if (b >= (1ull << 30)) std::snprintf(buf, sizeof buf, "%.2fG", double(b) / (1ull << 30));
  else std::snprintf(buf, sizeof buf, "%.0fM", std::ceil(double(b) / (1ull << 20)));
  return buf;
}

uint64_t available_memory() {
  uint64_t phys = uint64_t(sysconf(_SC_PHYS_PAGES)) * uint64_t(sysconf(_SC_PAGESIZE));
  for (const char* path : {"/sys/fs/cgroup/memory.max",
                           "/sys/fs/cgroup/memory/memory.limit_in_bytes"}) {
    std::ifstream f(path);
    std::string s;
    if (f >> s && s != "max") {
      try {
        uint64_t v = std::stoull(s);
        if (v > 0 && v < phys) phys = v;
      } catch (const std::exception&) {
      }
    }
  }
  return phys;
}

uint64_t default_memory_limit() { return uint64_t(double(available_memory()) * kDefaultMemoryFraction); }

}  // namespace surfstream
