// memory_budget.h — the hard memory limit and how it is split between the run's buffers.
// Parses --memory-limit sizes ("512M", "4G"), finds the default (a fraction of the smaller of
// physical RAM and the cgroup limit) and counts reservations so high-water marks can be reported.
// Cost: O(1) per reservation (one atomic add).
#pragma once
#include <atomic>
#include <cstdint>
#include <string>

namespace surfstream {

/// Fixed start-up cost of the process (libraries, TBB, code), bytes: measured ~35 MB.
inline constexpr uint64_t kFixedOverheadBytes = 40ull << 20;
/// Default limit = this fraction of min(physical RAM, cgroup limit).
inline constexpr double kDefaultMemoryFraction = 0.5;

/// "512M", "4G", "1.5G", "100000000", "64k" (binary units). Throws Error(Stage::settings).
uint64_t parse_size(const std::string& text);
std::string format_size(uint64_t bytes);
/// min(physical RAM, cgroup v2 memory.max / v1 limit) in bytes.
uint64_t available_memory();
uint64_t default_memory_limit();

/// Counts bytes in use against a limit; reservations may exceed it (the planner keeps them
/// below); high_water() is what --stats-json reports.
class MemoryBudget {
 public:
  explicit MemoryBudget(uint64_t limit) : limit_(limit) {}
  uint64_t limit() const { return limit_; }
  void reserve(uint64_t bytes) {
    uint64_t now = used_.fetch_add(bytes) + bytes;
    uint64_t hw = high_.load();
    while (now > hw && !high_.compare_exchange_weak(hw, now)) {}
  }
  void release(uint64_t bytes) { used_.fetch_sub(bytes); }
  uint64_t used() const { return used_.load(); }
  uint64_t high_water() const { return high_.load(); }

 private:
  uint64_t limit_;
  std::atomic<uint64_t> used_{0}, high_{0};
};

}  // namespace surfstream
