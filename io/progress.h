// progress.h — one self-overwriting progress line on a terminal (bricks, particles/s, ETA).
// Silent when stderr is not a TTY or when quiet; redraws at most 10 times a second.
#pragma once
#include <chrono>
#include <cstdint>
#include <string>

namespace surfstream {

class ProgressLine {
 public:
  explicit ProgressLine(bool quiet);
  ~ProgressLine();
  /// Shows `label`: done/total bricks, particle throughput and an ETA.
  void update(const std::string& label, size_t done, size_t total, uint64_t particles);
  /// Clears the line (before other output).
  void clear();
  bool active() const { return enabled_; }

 private:
  bool enabled_ = false;
  bool drawn_ = false;
  std::chrono::steady_clock::time_point start_, last_;
};

}  // namespace surfstream
