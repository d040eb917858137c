// temporal_filter.h — per-particle position filtering by id across frames (--temporal): an
// alpha-beta (Holt) filter, p = x̃' + ṽ', x̃ = p + a (x − p), ṽ = ṽ' + b (x − p) per frame, the
// correction clamped to |x̃ − x| ≤ bound (splashes stay sharp, lag is bounded). New particles
// start at x; at their second frame ṽ = x − x' unfiltered, so constant velocity has zero lag
// (gamma > 0: an acceleration term from the third frame; input velocities replace the trend).
// Deterministic: the output depends only on the particle's id and the previous frame's state
// (sorted by id, binary search), the same for any brick size, thread count or memory limit.
// Cost: O(log N) per particle; 64 bytes per particle in memory (two frames' worth while a frame
// is read), 60 on disk before zstd.
#pragma once
#include <cstdint>
#include <span>
#include <vector>

namespace surfstream {

struct TemporalSettings {
  double alpha = 0.35;  ///< weight of the measured position, (0, 1]; 1 = no filtering
  double beta = 0.05;   ///< weight of the velocity correction, [0, 1); 0 = no trend (plain EMA)
  /// weight of the acceleration correction, [0, 1); 0 = alpha-beta. > 0: alpha-beta-gamma
  /// (constant acceleration: rotation and gravity without lag, from a particle's third frame)
  double gamma = 0;
  double bound = 0;     ///< max |x̃ − x|, world units (0.5 r by default, settings.cpp)
  /// Input velocities (world units per second) with Δt per frame > 0: the prediction uses them
  /// instead of the estimated trend; 0 = estimate from filtered positions.
  double input_dt = 0;
  bool require_input = false;  ///< input_dt > 0 and the input must have velocities (else: if any)
};

/// One particle's carried state.
struct TemporalRecord {
  int64_t id = 0;
  double x[3] = {0, 0, 0};  ///< filtered position, world units
  float v[3] = {0, 0, 0};   ///< filtered velocity, world units per frame
  float acc[3] = {0, 0, 0}; ///< filtered acceleration, world units per frame² (gamma > 0)
  uint32_t age = 0;         ///< frames seen before this one (saturating)
};

/// What filtering a frame did (for --stats-json).
struct TemporalFrameStats {
  uint64_t carried = 0, fresh = 0, clamped = 0, duplicates = 0;
  double sum_correction = 0;  ///< Σ |x̃ − x|, world units
};

class TemporalFilter {
 public:
  explicit TemporalFilter(const TemporalSettings& s) : s_(s) {}

  /// Filters one particle against the previous frame's state (thread-safe: reads only).
  /// `x` is replaced by x̃; `vin` is the input velocity (nullptr when absent); `out` receives the
  /// record to carry. Returns whether the particle was carried (else it starts fresh) and
  /// whether the correction was clamped.
  struct Result {
    bool carried = false, clamped = false;
    double correction = 0;
  };
  Result filter(int64_t id, double x[3], const float* vin, TemporalRecord& out) const;

  /// The next frame's state, appended serially in input order; finish_frame sorts it by id
  /// (the first of duplicate ids wins), counts duplicates and makes it the previous state.
  void append(std::span<const TemporalRecord> records);
  void finish_frame(TemporalFrameStats& stats);
  /// Drops every carried particle (first frame, a gap in the frames).
  void reset();

  size_t previous_size() const { return prev_.size(); }
  /// Bytes held now (previous state + the one being built).
  uint64_t resident_bytes() const {
    return (prev_.capacity() + next_.capacity()) * sizeof(TemporalRecord);
  }
  static constexpr uint64_t bytes_per_particle = sizeof(TemporalRecord);
  static constexpr uint64_t state_file_bytes_per_particle = 60;  ///< save(), before zstd

  /// The previous state as bytes (SoA: ids, positions, velocities; deterministic) and back.
  std::vector<uint8_t> save() const;
  void load(std::span<const uint8_t> bytes);  ///< throws std::runtime_error when malformed

 private:
  TemporalSettings s_;
  std::vector<TemporalRecord> prev_, next_;
};

}  // namespace surfstream
