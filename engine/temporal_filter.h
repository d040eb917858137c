// temporal_filter.h — per-particle position filtering by id across frames (--temporal).
// predict = neighbours: each particle's prediction p = x̃' + a + B (x̃' − x') applies the affine
// motion (a, B) fitted by weighted least squares to its neighbours' displacements x − x' by id
// (or their input velocities), x̃ = p + α (x − p), |x̃ − x| ≤ bound: rigid and affine motion is
// followed exactly, jitter against the neighbourhood is damped. predict = particle: the older
// alpha-beta(-gamma) filter on the particle's own trend. Deterministic: a particle's output
// depends on the previous state (sorted by id) and its neighbours in the grid's fixed order —
// any brick size, thread count or memory limit. Cost: neighbours mode reads a frame twice (collect,
// then bin) and fits a 4×4 system per particle; 88 B per particle held, +104 B while solving
// (before the bins fill).
#pragma once
#include <cstdint>
#include <span>
#include <utility>
#include <vector>

namespace surfstream {

struct TemporalSettings {
  /// What predicts a particle's next position: its neighbours' affine motion (the default) or
  /// its own trend (the alpha-beta filter).
  enum class Predict { neighbours, particle };
  Predict predict = Predict::neighbours;
  double radius = 0;    ///< neighbours mode: the fit's support radius, world units (> 0)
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
  double xr[3] = {0, 0, 0}; ///< measured (raw) position, world units
  float v[3] = {0, 0, 0};   ///< filtered velocity, world units per frame
  float acc[3] = {0, 0, 0}; ///< filtered acceleration, world units per frame² (gamma > 0)
  uint32_t age = 0;         ///< frames seen before this one (saturating)
};

/// What filtering a frame did (for --stats-json).
struct TemporalFrameStats {
  uint64_t carried = 0, fresh = 0, clamped = 0, duplicates = 0;
  double sum_correction = 0;  ///< Σ |x̃ − x|, world units
  double solve_s = 0;         ///< neighbours mode: the solve's wall time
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

  /// Neighbours mode, between a frame's two reads: the appended records hold (id, measured
  /// position xr, input velocity per frame in v); sorts them (duplicates: the first wins) and
  /// computes every filtered position x against the previous state (parallel, deterministic).
  void solve(TemporalFrameStats& stats);
  /// Neighbours mode, after solve(): x (the measured position of a particle with this id) is
  /// replaced by its filtered position (shifted by the first one's correction for a duplicate
  /// id); unchanged for an unknown id.
  void filtered_position(int64_t id, double x[3]) const;
  bool neighbours() const { return s_.predict == TemporalSettings::Predict::neighbours; }
  /// Drops every carried particle (first frame, a gap in the frames).
  void reset();

  size_t previous_size() const { return prev_.size(); }
  /// Bytes held now (previous state + the one being built).
  uint64_t resident_bytes() const {
    return (prev_.capacity() + next_.capacity()) * sizeof(TemporalRecord);
  }
  /// The last solve()'s scratch (freed before the frame's bins fill), until finish_frame.
  uint64_t scratch_bytes() const { return scratch_bytes_; }
  /// Per particle of a frame: its record; solve()'s scratch (previous index, displacement,
  /// float position, neighbour grid), alive before the bins are.
  static constexpr uint64_t bytes_per_particle = sizeof(TemporalRecord);
  static constexpr uint64_t solve_scratch_bytes_per_particle = 104;
  static constexpr uint64_t state_file_bytes_per_particle = 84;  ///< save(), before zstd

  /// The previous state as bytes (SoA: ids, positions, velocities; deterministic) and back.
  std::vector<uint8_t> save() const { return save_records(prev_); }
  void load(std::span<const uint8_t> bytes);  ///< throws std::runtime_error when malformed
  /// save()'s bytes of records sorted by id (unique).
  static std::vector<uint8_t> save_records(std::span<const TemporalRecord> records);

  /// A distributed run (io/mpi/exchange.h) moves the state by id between processes: the
  /// previous state (sorted by id, unique) out and in; the next one as appended (input order)
  /// out, and back sorted by id and unique (finish_frame then keeps it as it is).
  const std::vector<TemporalRecord>& previous() const { return prev_; }
  std::vector<TemporalRecord> take_previous() { return std::exchange(prev_, {}); }
  void set_previous(std::vector<TemporalRecord> sorted) { prev_ = std::move(sorted); }
  std::vector<TemporalRecord> take_next() {
    next_sorted_ = false;
    return std::exchange(next_, {});
  }
  void set_next_sorted(std::vector<TemporalRecord> sorted) {
    next_ = std::move(sorted);
    next_sorted_ = true;
  }

 private:
  TemporalSettings s_;
  std::vector<TemporalRecord> prev_, next_;
  bool next_sorted_ = false;  ///< solve() sorted next_ already
  uint64_t scratch_bytes_ = 0;  ///< solve()'s scratch high water, until finish_frame
  void sort_next(TemporalFrameStats& stats);
};

}  // namespace surfstream
