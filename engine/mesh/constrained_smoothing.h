// constrained_smoothing.h — the envelope projection of constrained mesh smoothing: after every
// smoothing step each moving vertex is clamped to its displacement box and projected back into
// the band r_in ≤ (distance to the nearest particle centre) ≤ r_out. Williams 2008, "Fluid
// surface reconstruction from particles" (mesh-space form; Bhattacharya, Gao & Nielsen 2011).
// Cost: one neighbour-grid query per moving vertex (its candidates: the particles within
// R_c = r_out + √3·max_displacement of its raw position), then O(candidates) per vertex and step.
// Invariants: a vertex's candidates depend only on its raw position and the particle set, kept
// in position order, so its result is the same in every group that holds its cone (bricked ==
// monolithic); the particles come from the group's box widened by envelope_particle_reach.
// A step that would raise a vertex's band violation is not taken (the vertex keeps its place).
#pragma once
#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "engine/brick_plan.h"
#include "engine/lattice.h"

namespace surfstream {

struct MeshSmoothingSettings;
class BrickSource;

/// The displacement box (MeshSmoothingSettings::max_displacement_cells) of constrained
/// smoothing by default (a wider box changed nothing measurable; docs/methods.md).
constexpr double kEnvelopeDisplacementCells = 1.0;

/// λ of constrained smoothing's Laplacian steps by default: the envelope keeps the surface from
/// shrinking, so the step can be near full (0.9 diffuses 1.8× as far per step as 0.5).
constexpr double kEnvelopeLambda = 0.9;

/// Whether the settings constrain the smoothing (envelope_outer > 0).
bool constrained_smoothing(const MeshSmoothingSettings& s);
/// R_c (world units): every particle a vertex's projection can read lies within it of the
/// vertex's raw position: r_out plus the displacement box's half-diagonal √3·max_disp·Δx.
double envelope_search_radius(const MeshSmoothingSettings& s, double dx);

/// The particles near a group's moving vertices: lattice-relative positions binned into a dense
/// grid of R_c cells (CSR; within a cell in gather order).
struct EnvelopeParticles {
  std::array<double, 3> anchor{0, 0, 0};  ///< the lattice anchor (world = anchor + relative)
  double inner = 0, outer = 0, search = 0, limit = 0;  ///< r_in, r_out, R_c, box half-width
  std::vector<float> xyz;                 ///< 3 per particle, cell-major
  std::array<double, 3> lo{0, 0, 0};      ///< grid origin (lattice-relative)
  double cell = 1;                        ///< grid cell (a hair over R_c)
  std::array<int64_t, 3> dim{0, 0, 0};
  std::vector<uint32_t> begin;            ///< cells + 1 offsets into the particles
  uint64_t bytes() const { return xyz.size() * 4 + begin.size() * 4; }
};

/// Fills `out` with every particle of `source` within R_c of the raw positions (world units,
/// 3 per vertex) of the vertices flagged in `wanted` (one byte per vertex; a superset of the
/// vertices that will move), reading the bins of the bricks that box reaches. The kept set is a
/// superset of every flagged vertex's candidates; which superset does not change any result.
void gather_envelope_particles(const BrickSource& source, const BrickPlan& plan,
                               const MeshSmoothingSettings& s, std::span<const float> positions,
                               std::span<const uint8_t> wanted, EnvelopeParticles& out);
/// The same from an explicit particle list (lattice-relative, 3 floats each; tests).
void envelope_particles_from(const Lattice& lattice, const MeshSmoothingSettings& s,
                             std::span<const float> positions, std::span<const uint8_t> wanted,
                             std::span<const float> particles, EnvelopeParticles& out);

/// Per-vertex candidates (CSR over the compact vertices [0, count)) and band violations, and
/// where each vertex was last found inside the band (world, 3 per vertex) with its distance
/// there (< 0: not known to be inside): a step that stays within the margin of that point
/// (|y − a| ≤ min(d − r_in, r_out − d)) is inside too and needs no search (the nearest distance
/// is 1-Lipschitz).
struct EnvelopeState {
  std::vector<uint32_t> first, items;
  std::vector<double> violation, inside_at, inside_d;
};
/// Candidates of compact vertex i = the particles within R_c of raw[3i..3i+2] (world), in
/// position order, and the violation of the raw position.
void build_envelope_state(const EnvelopeParticles& p, std::span<const double> raw, size_t count,
                          EnvelopeState& st);
/// After a smoothing step: for compact vertices [0, count), nxt (world, 3 doubles per vertex
/// with stride 3) is clamped to raw ± limit, projected into the band (up to 4 rounds against
/// the nearest candidate), clamped again; kept when its violation is no larger than that of
/// cur, else replaced by cur.
void project_into_envelope(const EnvelopeParticles& p, EnvelopeState& st,
                           std::span<const double> raw, size_t count, const double* cur,
                           double* nxt);

}  // namespace surfstream
