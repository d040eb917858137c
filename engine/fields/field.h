// field.h — the small interface every reconstruction field implements.
// A field turns the particles near a node box into one value per node (x fastest), with the
// level-set convention φ < iso inside. Values must depend only on the particles within the
// method's reach, accumulated in the global particle order (particle_order.h), so every brick
// computes bit-identical node values. Implementations: zhu_bridson.h (more in fields/).
#pragma once
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "engine/brick_plan.h"
#include "engine/particle_quantities.h"
#include "engine/particles.h"

namespace surfstream {

/// Reusable scratch memory for one thread's field evaluation (kept across bricks).
struct FieldWorkspace {
  std::vector<float> acc;  ///< method-specific accumulators
  size_t bytes() const { return acc.capacity() * sizeof(float); }
};

class FieldMethod {
 public:
  virtual ~FieldMethod() = default;
  virtual std::string name() const = 0;
  /// Iso value of the produced field (inside is φ < iso).
  virtual float iso() const = 0;
  /// Halo the method needs; particle_reach in world units: the kernel support plus the reach
  /// of any per-particle quantities (densities, distances, anisotropy) the method computes.
  virtual HaloSpec halo() const = 0;
  /// The value of every node beyond the reach of all particles; it must be "outside" (≥ iso).
  virtual float outside_value() const = 0;
  /// Fills phi (box.count() values, x fastest) from `particles`, which hold every particle
  /// within halo().particle_reach of the box, sorted in the global particle order.
  /// Per-particle quantities are computed here from the gathered neighbours (the halo covers
  /// two supports), in the global order, so every brick computes identical values.
  virtual void evaluate(const Lattice& lattice, const NodeBox& box,
                        const LatticeParticles& particles, std::span<float> phi,
                        FieldWorkspace& workspace) const = 0;
  /// The per-particle quantities evaluate() reads from LatticeParticles::quantities
  /// (particle_quantities.h), computed once per particle by the pass run_bricks runs first;
  /// null (the default) when the method has none. halo() then covers only the node values'
  /// own reach: the quantities arrive with the gathered particles.
  virtual const ParticleQuantity* particle_quantity() const { return nullptr; }
  /// Bytes of accumulator memory evaluate() needs for a box (for the memory budget).
  virtual size_t workspace_bytes(const NodeBox& box) const = 0;
  /// Bytes evaluate() needs per gathered particle beyond the gather itself (per-particle
  /// quantities and their scratch), for the memory budget. Default: none.
  virtual size_t bytes_per_gathered_particle() const { return 0; }
  /// Optional analytic normals (--normals field): the unit gradient ∇φ/|∇φ| at each vertex
  /// (world_positions: 3 floats per vertex, world units; normals the same size), from the same
  /// gathered particles evaluate() saw, summed in the global order so seam vertices get
  /// bit-identical normals in every brick. Writes (0,0,0) where the gradient is degenerate.
  /// Returns false when the method has no analytic gradient (the default).
  virtual bool vertex_normals(const Lattice& /*lattice*/, const LatticeParticles& /*particles*/,
                              std::span<const float> /*world_positions*/,
                              std::span<float> /*normals*/) const {
    return false;
  }
};

}  // namespace surfstream
