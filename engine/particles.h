// particles.h — plain particle data as structures of arrays.
// `ParticleBlock` is what readers deliver (world positions in double, optional attributes);
// `LatticeParticles` is the engine's working form: float positions relative to the lattice
// anchor, computed once per particle so that every brick sees bit-identical coordinates.
// Cost: 12 bytes per particle for positions plus present attributes.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

namespace surfstream {

/// Which optional per-particle attributes a block carries.
struct AttributeSet {
  bool id = false;        ///< integer particle id (stable across frames)
  bool velocity = false;  ///< 3 floats, world units per second
  bool density = false;   ///< 1 float, as written by the simulator
  bool operator==(const AttributeSet&) const = default;
};

/// A bounded block of particles as delivered by a reader. Positions are world coordinates.
/// Attribute arrays are either empty (absent) or exactly size() long.
struct ParticleBlock {
  std::vector<double> x, y, z;
  std::vector<int64_t> id;
  std::vector<float> vx, vy, vz;
  std::vector<float> density;

  size_t size() const { return x.size(); }
  AttributeSet attributes() const {
    return {!id.empty(), !vx.empty(), !density.empty()};
  }
  void clear() {
    x.clear(); y.clear(); z.clear(); id.clear();
    vx.clear(); vy.clear(); vz.clear(); density.clear();
  }
  void reserve(size_t n, AttributeSet a) {
    x.reserve(n); y.reserve(n); z.reserve(n);
    if (a.id) id.reserve(n);
    if (a.velocity) { vx.reserve(n); vy.reserve(n); vz.reserve(n); }
    if (a.density) density.reserve(n);
  }
};

/// Particles in lattice-relative float coordinates: p = float(world - anchor).
/// This is the only position representation the field code sees. The attribute arrays are
/// carried only when a run asked for them (--attributes; memory): empty, or size() long.
struct LatticeParticles {
  std::vector<float> x, y, z;
  std::vector<int64_t> id;  ///< empty when the input has no ids
  std::vector<float> vx, vy, vz;  ///< velocity, world units per second; empty when not carried
  std::vector<float> density;     ///< empty when not carried
  /// Per-particle quantities of the field method (particle_quantities.h), computed once per
  /// particle by the per-particle pass: quantity_channels floats per particle (particle i's at
  /// [i·channels, (i+1)·channels)), or empty (channels 0) when the method has none.
  std::vector<float> quantities;
  uint32_t quantity_channels = 0;
  size_t size() const { return x.size(); }
  bool has_velocity() const { return !vx.empty(); }
  bool has_density() const { return !density.empty(); }
  void clear() {
    x.clear(); y.clear(); z.clear(); id.clear();
    vx.clear(); vy.clear(); vz.clear(); density.clear();
    quantities.clear();
    quantity_channels = 0;
  }
};

/// Bytes one particle takes in LatticeParticles with the attributes `a` carried.
inline size_t lattice_particle_bytes(AttributeSet a) {
  return 12 + (a.id ? 8 : 0) + (a.velocity ? 12 : 0) + (a.density ? 4 : 0);
}

}  // namespace surfstream
