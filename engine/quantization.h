// quantization.h — the explicit Draco position quantization grid shared by every chunk of a frame.
// Reference: Draco AttributeQuantizationTransform (value = origin + q·(range / (2^bits − 1))).
// Limits: one cube range for all axes; refuses grids needing ≥ 2^23 float steps. Cost: O(1).
#pragma once
#include <array>
#include <string>

#include "engine/lattice.h"

namespace surfstream {

/// Positions (world units, same frame as BrickMesh::positions) are stored as
/// origin + q·step, q ∈ [0, 2^bits − 1] per axis. step = Δx/N exactly and origin lies on the
/// lattice's step grid (anchor + m·step), so every lattice plane anchor + i·Δx is a grid value
/// (q = i·N − m): the two coordinates of a marching-cubes vertex that lie on lattice planes are
/// quantized without error. Decoding is Draco's float arithmetic on (q, origin, range) alone, so
/// two chunks with the same Quantization decode an identical input float to an identical float.
struct Quantization {
  std::array<float, 3> origin{0.f, 0.f, 0.f};
  float range = 0.f;  ///< step · (2^bits − 1); the same for all three axes
  int bits = 0;       ///< 1..23 in practice (Draco allows up to 30)
  float step = 0.f;   ///< Δx/kQuantizationCellDivisor (rounded to float; informational)
};

/// N: positions' step is Δx/N, so a vertex is off by at most Δx/160 along its lattice edge and
/// not at all across it (the grid was the largest power of two ≤ Δx/256 until 2026-12-25:
/// docs/performance.md has bytes and the rigid-motion residual against the step).
inline constexpr double kQuantizationCellDivisor = 80.0;

/// The step make_quantization uses for cell size dx: dx/N.
double quantization_step(double dx);
/// The marching-cubes clamp ε (MeshingSettings::min_edge_fraction) a job uses: 1/64 (the
/// engine default), at least 0.75 steps for every Δx. Raw vertices on distinct edges that share
/// a node then differ by ≥ ε > half a step in a coordinate the other holds on a lattice plane, so
/// they never quantize together (welding by exact position and the smoothing collapse rule rely
/// on it).
inline constexpr double kMinEdgeFraction = 1.0 / 64.0;
static_assert(kMinEdgeFraction >= 0.75 / kQuantizationCellDivisor);

/// Grid covering the world box [domain_lo, domain_hi] (inclusive) for a lattice.
/// step = lattice.dx/kQuantizationCellDivisor; origin[a] = anchor[a] + step·floor((domain_lo[a] −
/// anchor[a])/step) (as float); bits is the smallest count with origin + step·(2^bits − 2) ≥
/// domain_hi on every axis (one step of margin for the float origin and range).
/// Throws Error(Stage::lattice) for a bad box/Δx, when (|origin| + range)/step ≥ 2^23 on any axis
/// (float32 could no longer hold every step) or when bits would exceed 30.
Quantization make_quantization(const Lattice& lattice, std::array<double, 3> domain_lo,
                               std::array<double, 3> domain_hi);

/// The explicit Draco quantization of one generic vertex attribute of a frame (vertex
/// attributes: vertex_attributes.h), shared by every chunk of the frame so that a value that is
/// bit-identical in two chunks decodes identically in both: value = origin[c] + q·(range/maxq),
/// q ∈ [0, 2^bits − 1], one range for all components (Draco's rule).
struct AttributeQuantization {
  std::string name;        ///< "velocity", "density"
  int components = 1;      ///< 1..3
  std::array<float, 3> origin{0.f, 0.f, 0.f};  ///< per component (unused ones 0)
  float range = 1.f;       ///< > 0
  int bits = 16;           ///< 1..30
  bool operator==(const AttributeQuantization&) const = default;
  /// The largest decoding error of a value inside [origin, origin + range]: half a step.
  float step() const { return range / float(uint32_t((uint64_t(1) << bits) - 1)); }
};

/// Bits of every attribute quantization (a run-wide constant, recorded in the manifest).
inline constexpr int kAttributeQuantizationBits = 16;

/// The quantization covering per-component values [lo[c], hi[c]] (c < components, finite):
/// origin = lo, range = the largest hi − lo (float, rounded up one ulp so every value
/// quantizes to ≤ 2^bits − 1), 1 when every component is constant. Error(Stage::encode) for
/// non-finite bounds or bad bits/components.
AttributeQuantization make_attribute_quantization(const std::string& name, int components,
                                                  const std::array<float, 3>& lo,
                                                  const std::array<float, 3>& hi,
                                                  int bits = kAttributeQuantizationBits);

/// Bitwise-equal grids (origin, range, bits, step).
bool same(const Quantization& a, const Quantization& b);

/// True when the box [lo, hi] lies inside [origin, origin + range] on every axis.
bool contains(const Quantization& q, const std::array<double, 3>& lo,
              const std::array<double, 3>& hi);

}  // namespace surfstream
