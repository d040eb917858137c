// read_and_bin.h — stage "read + bin": one streaming pass over a frame's input that validates,
// clips and converts each particle, routes it to its home brick's bin (spilled when the buffers
// exceed their budget) and records the bounding box and the carried attributes' ranges. Three
// pipeline stages: read a block (serial), validate + convert + home-brick keys (parallel),
// route into the bins (serial, in input order — so bins and spill files are the same for any
// thread count). At most 2·threads + 1 blocks are alive (each ~2 MB at 64K particles).
// Also the frame's quantization grids, which follow from what the pass saw.
#pragma once
#include <array>
#include <memory>
#include <string>
#include <vector>

#include "engine/brick_plan.h"
#include "engine/quantization.h"
#include "engine/temporal_filter.h"
#include "io/job/settings.h"
#include "io/manifest.h"
#include "io/spill_bins.h"

namespace surfstream {

struct FrameInput {
  std::string source;
  std::unique_ptr<SpillBins> bins;
  uint64_t particles = 0, dropped_clip = 0, dropped_invalid = 0;
  std::array<double, 3> lo{}, hi{};  ///< world bbox of kept particles
  /// Value range of the carried attributes over the kept particles: vx, vy, vz, density.
  std::array<float, 4> attr_lo{}, attr_hi{};
  double read_s = 0, bin_s = 0;
  bool ids = false;  ///< the input carries particle ids
  AttributeSet carried;  ///< what the bins carry besides positions (spray: the velocity)
  TemporalFrameStats temporal;  ///< what --temporal's filter did to this frame
  /// A distributed read (ReadShare): "ranges" (each process read its own particle range) or
  /// "rank 0" (the format has no fixed-size records: rank 0 read everything); empty otherwise.
  std::string read_mode;
  uint64_t read_particles = 0;  ///< particles this process read (kept or not)
};

/// This process's share of a frame's input in a distributed run (io/mpi/exchange.h): process
/// `rank` of `ranks` reads particles [N·rank/ranks, N·(rank+1)/ranks) where the reader can
/// select a range (ParticleReader::select_range), else rank 0 reads all and the others none.
struct ReadShare {
  int rank = 0, ranks = 1;
  /// Set: only the kept particles' ids are collected here, in input order (no bins): the
  /// pass before a distributed --temporal read fetches the ids' state (exchange.h).
  std::vector<int64_t>* ids_only = nullptr;
};

/// Reads and bins frame `path` (a file or "scene:…"). Throws Error(Stage::input) for unreadable
/// input, invalid particles (unless --drop-invalid), missing attributes or no particles;
/// Error(Stage::lattice) when the particles leave the lattice's key range; interrupted() on a
/// signal. With `temporal` (--temporal) every kept particle's position is filtered by id
/// against the filter's previous state before binning, and the filter's next state is built
/// (finish_frame is the caller's); the input must carry ids. Neighbours mode reads the input
/// twice: collect (id, position, velocity), solve, then bin the filtered positions. With
/// `share`, only this process's share is read, and a share without particles is no error (the
/// counts are the caller's to combine).
FrameInput read_and_bin(const std::string& path, const ReconstructOptions& o, const JobSettings& s,
                        const BrickPlan& plan, TemporalFilter* temporal = nullptr,
                        const ReadShare* share = nullptr);

/// The frame's quantization of each carried attribute (canonical order: velocity, density):
/// the binning pass saw every particle, and interpolated values stay inside their range.
std::vector<AttributeQuantization> attribute_quantizations(AttributeSet a, const FrameInput& f);

/// Quantization box of a frame: its particle box grown by R + 2Δx (vertices lie within
/// r + Δx of a particle) plus a sequence margin of 25% of the largest extent.
Quantization frame_quantization(const FrameInput& f, const BrickPlan& plan);

/// Whether the frame's vertices fit the sequence's grid q.
bool frame_fits(const FrameInput& f, const BrickPlan& plan, const Quantization& q);

}  // namespace surfstream
