// coarse_fit.h — the coarse stage of the two-level mesh smoother (issue #17): per coarse cell of
// C lattice cells, fixed-point moments of the raw mesh's triangles (area, area·centroid, area
// vector, …); per cell an algebraic sphere (Guennebaud & Gross 2007, APSS) fitted to the cells'
// or blocks' moments within a radius that follows the facet width √(2h/κ); every vertex gets the
// trilinear blend of the cells' normal offsets to their spheres; where the fit's residual says
// a sphere does not fit (edges, rims) a weight holds offset and fine steps back (docs/methods.md).
// Invariants: the per-brick sums are int64 (exact, order-free), blocks and fits read canonical
// data in a fixed order, so a cell's offset depends only on the frame (not the bricking).
// Cost: O(triangles) sums; per fit ~9³ block reads (the level keeps ρ/block in [4, 8)).
#pragma once
#include <cstdint>
#include <span>
#include <array>
#include <cmath>
#include <mutex>
#include <unordered_map>
#include <vector>

#include "engine/lattice.h"
#include "engine/mesh/brick_mesh.h"

namespace surfstream {

/// The job's choices, in multiples of r: coarse cell C, smallest and first fit radius, h.
constexpr double kCoarseFitCell = 2.0;
constexpr double kCoarseFitRhoMin = 4.0;
constexpr double kCoarseFitRho0 = 8.0;
constexpr double kCoarseFitLayer = 2.0;
/// The fit residual where the weight starts to fall, and where it reaches 0 (jittered spheres
/// of 25 and 50 r: ≤ 0.04; box edges, sheet rims, a torus: 0.1–0.3).
constexpr double kCoarseFitMisfitLo = 0.03;
constexpr double kCoarseFitMisfitHi = 0.06;

/// The coarse stage's parameters, lattice units (cells of Δx) except where said.
struct CoarseFitSettings {
  int cell = 0;            ///< C: coarse cell side in lattice cells; 0 = off
  double rho_max = 0.0;    ///< largest fit radius
  double rho_min = 0.0;    ///< smallest fit radius
  double rho0 = 0.0;       ///< the curvature (first) fit's radius
  double layer = 0.0;      ///< h: the particle layer spacing (facet width √(2h/κ))
  double alpha = 2.5;      ///< ρ ≤ α·√(2h/κ)
  double beta = 0.8;       ///< ρ ≤ β/κ
  int power = 4;           ///< normal gate (ñ_c·ñ_b)₊^power
  /// Where a sphere does not fit (an edge, a sheet's rim: the fit's residual, the weighted mean
  /// |∇s − ñ_b|² over the blocks, above misfit_lo) the cell's weight falls linearly to 0 at
  /// misfit_hi; its offset and the fine steps' displacement are scaled by the blended weight.
  /// misfit_hi = 0: off (weight 1).
  double misfit_lo = 0.0, misfit_hi = 0.0;
  /// The curvature fit: at rho0 (then always a second fit), or at rho_max (a second fit only
  /// where the curvature asks for a smaller radius, or at rho0 when it fails).
  enum class First { rho0, largest } first = First::rho0;
  bool on() const { return cell > 0 && rho_max > 0.0; }
};

/// Fixed-point moments (units 2^-coarse_fixed_bits(C) of Δx-based quantities) of the triangles
/// whose centroid lies in one coarse cell, positions relative to the cell's lowest corner: a,
/// a·x (3), A (3, the area vector), x·A, a·|x|². int32: the bits are chosen so that no cell of
/// a marching-cubes mesh (≤ 4 triangles of area ≤ √3/2 per lattice cell) can overflow.
struct CoarseCell {
  uint64_t key = 0;  ///< pack_index3 of the coarse cell index
  int32_t m[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
};
/// The fraction bits of CoarseCell's moments for coarse cells of C lattice cells.
int coarse_fixed_bits(int cell);

/// The coarse cells of one brick's owned raw mesh (each triangle belongs to exactly one brick),
/// ascending by key. positions: world units.
void coarse_cell_sums(const Lattice& lattice, const BrickMesh& mesh, int cell,
                      std::vector<CoarseCell>& out);

/// Lattice cells a vertex's offset reads around it: the interpolation (one coarse cell), the
/// largest fit radius and the largest block (whose cells must all be gathered).
int64_t coarse_fit_reach_cells(const CoarseFitSettings& s);

/// A cell's normal offset (lattice units) and its weight (CoarseFitSettings::misfit_hi).
using CoarseOffset = std::array<float, 4>;

/// The cells' offsets (float), shared by the groups of a frame: a cell's offset is a function of
/// the frame's sums only, so whichever group fits it first stores the value every other would.
/// Thread-safe (sharded locks).
class CoarseOffsetMemo {
 public:
  bool find(uint64_t key, CoarseOffset& out) const;
  void put(uint64_t key, const CoarseOffset& d);
  /// Drops the offsets of these cells (a brick's, once no group left reads its sums: every
  /// group that needs a cell's offset reads the sums of each brick holding part of it).
  void erase(std::span<const CoarseCell> cells);
  size_t size() const;

 private:
  static constexpr size_t kShards = 64;
  struct Shard {
    mutable std::mutex m;
    std::unordered_map<uint64_t, CoarseOffset> map;
  };
  Shard shards_[kShards];
};

/// The coarse cells (their sums merged over bricks) in a box, with the offsets of the cells,
/// fitted on demand and kept. Only the cells within coarse_fit_reach_cells of the positions it
/// is asked about must have been added (from every brick holding part of them).
class CoarseFit {
 public:
  /// memo: the frame's shared offsets (may be null).
  explicit CoarseFit(const CoarseFitSettings& s, CoarseOffsetMemo* memo = nullptr)
      : s_(s), shared_(memo), unfix_(std::ldexp(1.0, -coarse_fixed_bits(s.cell))) {}
  /// Adds the sums of one brick's cells within the coarse-cell box [lo, hi] (the same box for
  /// every add; any order of bricks: integer sums). `cells` must stay alive until the first
  /// offset(), and all adds come before it.
  void add(std::span<const CoarseCell> cells, const Index3& lo, const Index3& hi);
  /// The offset (lattice units) of a vertex at lattice-relative position x (raw position − anchor,
  /// in Δx), the trilinear blend of its eight cells' offsets, and (4th) the least weight of
  /// the 4³ cells around them (1 where none is present; only when `weight`, else undefined).
  std::array<double, 4> offset(const std::array<double, 3>& x, bool weight = false);

 private:
  struct Block {
    int64_t m[9];
  };
  struct Level {  // blocks in order of first sight, a dense index over the box
    std::vector<Index3> at;
    std::vector<Block> blocks;
    Index3 lo{0, 0, 0}, size{0, 0, 0};
    std::vector<int32_t> index;  // -1: none
    void reset(const Index3& lo, const Index3& hi);
    int32_t* slot(const Index3& k);
  };
  void build();
  const Block* find(int level, const Index3& k) const;
  /// The normal offset of cell k's mean to its fitted sphere (0 when it has none).
  CoarseOffset cell_offset(const Index3& k);
  bool fit(const Index3& k, const double* mc, const double* nc, double rho, double* d,
           double* kappa, double* misfit);

  CoarseFitSettings s_;
  Level levels_[3];
  bool built_ = false;
  Index3 box_lo_{0, 0, 0}, box_hi_{-1, -1, -1};
  std::vector<std::span<const CoarseCell>> pending_;  // the bricks' cells, summed by build()
  CoarseOffsetMemo* shared_ = nullptr;
  double unfix_ = 0.0;  // 2^-coarse_fixed_bits
  std::vector<CoarseOffset> memo_;  // per level-0 block
  // offset(): the last base cell's eight cells (consecutive vertices mostly share one).
  Index3 last_{INT64_MIN, 0, 0};
  CoarseOffset near_[8];
  bool near_in_[8];
  double weight_ = 1.0;
  bool weight_known_ = false;
  std::vector<uint8_t> known_;
};

}  // namespace surfstream
