// record_spill.h — where the engine's stores put the records they cannot keep resident: the
// mesh-smoothing pass's raw meshes (RawMeshStore, mesh_smoothing_pass.h) and the per-particle
// quantities (ParticleQuantityStore, particle_quantities.h). The io layer implements it with
// compressed, checksummed spill files (io/record_spill_file.h). Records are indexed 0..n−1.
#pragma once
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

namespace surfstream {

/// A spill of indexed records. Both calls may come from several threads at once, for distinct
/// i; read(i) only after write(i) returned.
class RecordSpill {
 public:
  virtual ~RecordSpill() = default;
  /// Stores record i (e.g. brick i's brick_mesh_codec.h bytes); returns the bytes it now takes on disk.
  virtual uint64_t write(size_t i, std::span<const uint8_t> record) = 0;
  /// Reads back exactly the bytes write(i) got.
  virtual void read(size_t i, std::vector<uint8_t>& record) const = 0;
};

}  // namespace surfstream
