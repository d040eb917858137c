// field.h — the small interface every reconstruction field implements.
// A field turns the particles near a node box into one value per node (x fastest), with the
// level-set convention φ < iso inside. Values must depend only on the particles within the
// method's reach, accumulated in the global particle order (particle_bins.h), so
// every brick computes bit-identical node values. The method also says what the job
// needs to know about it (distance field or colour field, analytic normals, its manifest
// parameters, its halo) and keeps any state carried between frames behind begin/end_frame.
// Implementations and their registration: field_factory.cpp.
#pragma once
#include <memory>
#include <span>
#include <string>
#include <variant>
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

/// One output-affecting method parameter as the manifest records (and hashes) it: a number or
/// a list of numbers, in the units the user gave them (multiples of r where the CLI takes those).
struct MethodParameter {
  using Value = std::variant<bool, int64_t, double>;
  std::string name;
  std::vector<Value> values;  ///< one value, or the list
  bool list = false;          ///< recorded as a list even with one value
};

/// What the job tells a method before a frame's bricks run (FieldMethod::begin_frame).
struct FrameStart {
  bool has_ids = false;      ///< the frame's particles carry ids
  bool out_of_core = false;  ///< the frame spilled, or the method's frame state did not fit
};

/// What a method reports about its cross-frame state for one frame (begin_frame).
struct FrameState {
  std::string stat_key;      ///< the frame stats' key for `label` ("" = none)
  std::string label;         ///< e.g. "on", "on: first frame", "off: out of core"
  std::string note;          ///< a line for the user when the state is degraded ("" = none)
  bool carried = false;      ///< bricks read state from the previous frame
  /// When `carried` is set and a frame other than the run's first is half done: why that
  /// frame cannot be resumed mid-frame (appended to "cannot resume frame N ").
  std::string no_mid_frame_resume;
};

class FieldMethod {
 public:
  virtual ~FieldMethod() = default;
  virtual std::string name() const = 0;
  /// Whether φ is distance-like (|∇φ| ≈ 1 near the surface: zb05, ssp07) rather than a colour
  /// field, so an exported level set stores φ as it is (formats/vdb_field_writer.h).
  virtual bool distance_field() const { return false; }
  /// Whether vertex_normals() gives analytic normals (--normals field).
  virtual bool analytic_normals() const { return false; }
  /// The method's own output-affecting parameters (the manifest's and its hash's), set by the
  /// method's factory function from its options.
  const std::vector<MethodParameter>& parameters() const { return parameters_; }
  void set_parameters(std::vector<MethodParameter> p) { parameters_ = std::move(p); }
  /// Bytes the method's cross-frame state may need for a frame of `particles` (0 = none), for
  /// the memory plan; the job reports whether they fit through FrameStart::out_of_core.
  virtual uint64_t frame_state_bytes(uint64_t /*particles*/, bool /*has_ids*/) const { return 0; }
  /// Called once per computed frame before its bricks run (not while bricks run).
  virtual FrameState begin_frame(const FrameStart&) { return {}; }
  /// Called after the frame's bricks: `partial` when some bricks were resumed, not computed.
  virtual void end_frame(bool /*partial*/) {}
  /// Called for a frame not computed in this run (already complete when resuming).
  virtual void skip_frame() {}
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

 private:
  std::vector<MethodParameter> parameters_;
};

}  // namespace surfstream
