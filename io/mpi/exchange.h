// exchange.h — one frame split across MPI ranks with the particles exchanged: each rank reads
// its share of the input (read_and_bin's ReadShare: a disjoint particle range where the format
// allows it, else rank 0 everything) into staging bins; the ranks sum their per-bin counts
// (one allgather), derive the same brick partition as --shard (shard.h), and send every bin to
// the ranks whose bricks need it — in MPI_Alltoallv rounds of at most round_bytes per rank.
// A rank needs its owned bricks, their mesh ring (mesh smoothing), and the bins within the
// bricks' gather reach plus every per-particle pass's reach (halo derived, never guessed), so
// each particle's quantities and each brick are computed from exactly the particles one
// process would use: output byte-identical to one process (docs/cluster.md).
#pragma once
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "engine/spray_hysteresis.h"
#include "io/job/read_and_bin.h"
#include "io/job/shard.h"
#include "io/job/stages.h"

namespace surfstream {

struct ExchangeStats {
  std::string read_mode;  ///< "ranges" or "rank 0" (FrameInput::read_mode)
  uint64_t read_particles = 0;         ///< particles this rank read
  uint64_t sent_particles = 0, sent_bytes = 0;  ///< to other ranks (copies to itself excluded)
  uint64_t received_particles = 0, received_bytes = 0;
  uint64_t kept_particles = 0;         ///< this rank's own particles it keeps
  uint64_t held_particles = 0;         ///< particles in the bins it holds afterwards
  size_t staging_flushes = 0;          ///< the staging bins spilled this often under the limit
  size_t rounds = 0;
  uint64_t round_bytes = 0;            ///< bound on one round's send + receive buffers
  size_t bins = 0, held_bins = 0, bricks = 0, owned_bricks = 0, needed_bricks = 0;
  int64_t halo_bricks = 0;             ///< bins held within this many bricks of a needed one
  uint64_t carry_bytes = 0;            ///< apkg07's carry sent to other ranks (exchange_carry)
  uint64_t state_bytes = 0;            ///< --temporal's per-id state sent (fetch + route)
  double seconds = 0;
  nlohmann::json json() const;
};

/// A rank's part of a frame after the exchange.
struct DistributedFrame {
  FrameInput input;  ///< bins: the particles this rank holds; counts, boxes, ranges: the frame's
  std::vector<bool> owned;   ///< per brick of input.bins->bricks(): this rank writes its chunk
  std::vector<bool> needed;  ///< per brick: meshed here (owned, or in an owned brick's ring)
  std::vector<bool> owned_bins;  ///< per bin of input.bins: its brick is owned
  /// Per pass of the field's per-particle quantity, per bin of input.bins: computed here.
  std::vector<std::vector<bool>> pass_bins;
  ExchangeStats stats;
};

/// Whether this run's options can be exchanged (else every rank reads the whole frame):
/// no --temporal in neighbours mode (its fit reads every neighbour's displacement;
/// --temporal-predict particle and --spray are exchanged), no --field-vdb, and not disabled by
/// SURFSTREAM_MPI_EXCHANGE=0.
bool exchange_supported(const JobSettings& s);

/// Bound on one round's send + receive buffers per rank: max(256 KiB, usable memory / 16),
/// or SURFSTREAM_EXCHANGE_ROUND_BYTES (tests), at least one `message_bytes` message per pair
/// of the K ranks each way (2·K·message_bytes).
uint64_t exchange_round_bytes(const JobSettings& s, size_t K, size_t message_bytes);
/// The round bound of the carried per-id state's exchanges (--temporal, spray history): its
/// largest message is a temporal answer (88 B).
uint64_t state_round_bytes(const JobSettings& s, size_t K);

/// The rank that keeps the carried per-id state of `id` between frames: id mod K.
inline size_t state_owner(int64_t id, size_t K) { return size_t(uint64_t(id) % K); }

/// Reads this rank's share of `path`, exchanges and returns the rank's part. Collective: every
/// rank calls it for the same frame. Throws what read_and_bin throws (for the whole frame's
/// counts: "no particles" on every rank alike). With `temporal` (--temporal-predict particle:
/// a filter by id alone) the filter holds the state of the ids this rank owns (state_owner);
/// the share is read twice: its ids first, whose records are fetched from their owners, then
/// filtered and binned as one process does; the next state goes back to the owners (the first
/// in input order of a duplicated id wins, as in one process). MPI_Alltoallv rounds of at
/// most round_bytes; 8 B a request, 88 B an answer, 84 B a routed record (state_bytes).
DistributedFrame read_and_exchange(const std::string& path, const ReconstructOptions& o,
                                   const JobSettings& s, const JobStages& stages,
                                   const ShardSpec& shard, TemporalFilter* temporal = nullptr);

/// The ids in a rank's held bins, ascending and unique: computed on first use, for one request
/// round to their owners (exchange_carry or fetch_spray_history; each holds its own, briefly).
class HeldIds {
 public:
  explicit HeldIds(const SpillBins& held) : held_(&held) {}
  const std::vector<int64_t>& get();

 private:
  const SpillBins* held_;
  std::optional<std::vector<int64_t>> ids_;
};

/// --spray hysteresis under the exchange (collective, every frame, before the spray stage):
/// `local` gets `owned`'s validity and the entries of the ids in the held bins, from their
/// owners (one request round answered inside it: 8 B a request, 1 B an answer). Returns the
/// bytes this rank sent.
uint64_t fetch_spray_history(const SprayHistory& owned, HeldIds& held,
                             uint64_t round_bytes, const ShardSpec& shard, SprayHistory& local);
/// After the stage: the entries the rank's own bins advanced (`local_next`) go to their
/// owners, which keep the largest of a duplicated id (as one process) in `owned` (9 B each).
uint64_t route_spray_history(const SprayHistory& local_next, uint64_t round_bytes,
                             const ShardSpec& shard, SprayHistory& owned);
/// Every rank's owned history, on rank 0 (empty elsewhere), for OUTDIR/state.
SprayHistory gather_spray_history(const SprayHistory& mine, uint64_t round_bytes,
                                  const ShardSpec& shard);

/// The owned temporal states of every rank, merged by id on rank 0 (empty elsewhere), for
/// OUTDIR/state: the records one process keeps. Collective; rounds of at most round_bytes.
std::vector<TemporalRecord> gather_temporal_state(const std::vector<TemporalRecord>& mine,
                                                  uint64_t round_bytes, const ShardSpec& shard);

/// apkg07's distance carry under the exchange (collective, every frame, before begin_frame):
/// the d_i each rank recorded for the bricks it computed last frame go to their ids' owner
/// ranks (id mod K; the smallest d on a duplicated id, as one process keeps), then every rank
/// fetches the d_i of the ids in its held bins: the carry its per-particle pass reads is the
/// one a single process holds, restricted to those ids. In MPI_Alltoallv rounds of at most
/// round_bytes (ExchangeStats). Off (nothing sent) unless the field is apkg07 with its carry
/// on, the frame has ids and no rank is out of core (`out_of_core`: agreed by the caller);
/// when a rank has no table (its previous frame was partial, or not computed) every rank drops
/// its table. Returns the bytes this rank sent.
uint64_t exchange_carry(FieldMethod& field, HeldIds& held, bool ids, bool out_of_core,
                        uint64_t round_bytes, const ShardSpec& shard);

/// The combined node reach of the ranks' per-particle passes (PipelineHooks::reduce_node_reach).
double reduce_node_reach(double mine);

}  // namespace surfstream
