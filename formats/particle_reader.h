// particle_reader.h — the one interface every particle file reader implements.
// A reader streams bounded blocks: it never holds a whole file, and never maps one.
// Malformed input throws surfstream::Error(Stage::input, "<file>: <format>: <what> at byte N").
#pragma once
#include <cstdint>
#include <memory>
#include <string>

#include "engine/error.h"
#include "engine/particles.h"

namespace surfstream {

struct ParticleFileInfo {
  std::string format;            ///< "ply", "xyz", "bgeo", ...
  int64_t declared_count = -1;   ///< particle count from the header; -1 when unknown
  AttributeSet attributes;       ///< attributes the reader will deliver
};

class ParticleReader {
 public:
  virtual ~ParticleReader() = default;
  virtual const ParticleFileInfo& info() const = 0;
  /// Clears `block` and fills it with up to `max_count` particles (max_count > 0).
  /// Returns the number read; 0 means end of data. A file that ends before its header's
  /// declared count, or holds garbage, throws surfstream::Error (Stage::input).
  virtual size_t read(ParticleBlock& block, size_t max_count) = 0;
  /// Before the first read: restricts the reader to particles [first, first + count) of the
  /// declared count, without reading the others, where the format stores fixed-size records at
  /// a known offset (raw xyz, binary PLY with fixed vertex records); false (nothing changed)
  /// otherwise. Distributed runs read disjoint ranges this way (io/mpi/exchange.h).
  virtual bool select_range(uint64_t /*first*/, uint64_t /*count*/) { return false; }
};

}  // namespace surfstream
