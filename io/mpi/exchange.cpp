// The particle exchange of a frame split across MPI ranks. See exchange.h.
#include "io/mpi/exchange.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <initializer_list>
#include <limits>
#include <memory>

#include "engine/error.h"
#include "engine/fields/adams.h"
#include "engine/mesh/mesh_smoothing.h"
#include "engine/particle_bins.h"
#include "engine/pipeline/particle_pass.h"
#include "engine/spray_hysteresis.h"
#include "io/job/timing.h"
#include "io/mpi/mpi_session.h"
#include "io/spill_bins.h"

namespace surfstream {
namespace {

// A temporal record on the wire: id, x, xr (double), v, acc (float), age: 84 B; answered with
// a found flag before it (the largest message of the per-id state's exchanges).
constexpr size_t kRecordBytes = 84;
constexpr size_t kStateAnswerBytes = 4 + kRecordBytes;

/// One particle on the wire: x, y, z (float), then id (int64), velocity (3 float), density
/// (float) as carried.
struct Wire {
  bool ids = false, velocity = false, density = false;
  size_t bytes() const { return 12 + (ids ? 8 : 0) + (velocity ? 12 : 0) + (density ? 4 : 0); }
  void pack(const ParticleSpan& s, size_t i, uint8_t* out) const {
    auto put = [&](const void* v, size_t n) {
      std::memcpy(out, v, n);
      out += n;
    };
    put(&s.x[i], 4);
    put(&s.y[i], 4);
    put(&s.z[i], 4);
    if (ids) {
      const int64_t id = s.id ? s.id[i] : 0;
      put(&id, 8);
    }
    if (velocity) {
      const float v[3] = {s.vx ? s.vx[i] : 0.f, s.vy ? s.vy[i] : 0.f, s.vz ? s.vz[i] : 0.f};
      put(v, 12);
    }
    if (density) {
      const float d = s.density ? s.density[i] : 0.f;
      put(&d, 4);
    }
  }
  void unpack(const uint8_t* in, size_t n, LatticeParticles& out) const {
    out.clear();
    auto get = [&](void* v, size_t k) {
      std::memcpy(v, in, k);
      in += k;
    };
    auto floats = [&](std::initializer_list<std::vector<float>*> to) {
      for (std::vector<float>* v : to) {
        float f;
        get(&f, 4);
        v->push_back(f);
      }
    };
    for (size_t i = 0; i < n; ++i) {
      floats({&out.x, &out.y, &out.z});
      if (ids) {
        int64_t id;
        get(&id, 8);
        out.id.push_back(id);
      }
      if (velocity) floats({&out.vx, &out.vy, &out.vz});
      if (density) floats({&out.density});
    }
  }
};

size_t find_key(const std::vector<uint64_t>& keys, uint64_t key) {
  auto it = std::lower_bound(keys.begin(), keys.end(), key);
  return it == keys.end() || *it != key ? SIZE_MAX : size_t(it - keys.begin());
}

/// Calls f(key, chebyshev distance) for every brick within `reach` of b.
template <class F>
void around(const Index3& b, int64_t reach, F&& f) {
  for (int64_t dz = -reach; dz <= reach; ++dz)
    for (int64_t dy = -reach; dy <= reach; ++dy)
      for (int64_t dx = -reach; dx <= reach; ++dx)
        f(pack_index3({b[0] + dx, b[1] + dy, b[2] + dz}),
          std::max({std::abs(dx), std::abs(dy), std::abs(dz)}));
}

}  // namespace

nlohmann::json ExchangeStats::json() const {
  return {{"read_mode", read_mode},
          {"read_particles", read_particles},
          {"sent_particles", sent_particles},
          {"sent_bytes", sent_bytes},
          {"received_particles", received_particles},
          {"received_bytes", received_bytes},
          {"kept_particles", kept_particles},
          {"held_particles", held_particles},
          {"staging_flushes", staging_flushes},
          {"rounds", rounds},
          {"round_bytes", round_bytes},
          {"bins", bins},
          {"held_bins", held_bins},
          {"bricks", bricks},
          {"owned_bricks", owned_bricks},
          {"needed_bricks", needed_bricks},
          {"halo_bricks", halo_bricks},
          {"carry_bytes", carry_bytes},
          {"state_bytes", state_bytes},
          {"seconds", seconds}};
}

bool exchange_supported(const JobSettings& s) {
  const char* env = std::getenv("SURFSTREAM_MPI_EXCHANGE");
  if (env && std::string(env) == "0") return false;
  const bool neighbours = s.temporal && s.temporal->predict == TemporalSettings::Predict::neighbours;
  return !neighbours && !s.field_vdb;
}

uint64_t exchange_round_bytes(const JobSettings& s, size_t K, size_t message_bytes) {
  // The round shares the limit with the staging and the held bins' buffers (a sixteenth each):
  // nothing else is alive yet. SURFSTREAM_EXCHANGE_ROUND_BYTES overrides it (tests: many rounds).
  uint64_t b = std::max<uint64_t>(256ull << 10, s.usable_memory / 16);
  if (const char* env = std::getenv("SURFSTREAM_EXCHANGE_ROUND_BYTES"))
    b = std::strtoull(env, nullptr, 10);
  return std::max<uint64_t>(b, 2 * uint64_t(K) * message_bytes);
}

uint64_t state_round_bytes(const JobSettings& s, size_t K) {
  return exchange_round_bytes(s, K, kStateAnswerBytes);
}

double reduce_node_reach(double mine) {
  double v[2] = {mine < 0.0 ? 1.0 : 0.0, mine};
  mpi_max(v, 2);
  return v[0] > 0.0 ? -1.0 : v[1];
}

namespace {

/// Sends lists[d] (indices into the caller's records, `rec` bytes each, packed by pack(i, out))
/// to every rank d in MPI_Alltoallv rounds of at most per_pair records per pair; each round's
/// received bytes go to on_round(recv, recv_counts, sent_per_dest) before the next one.
template <class Pack, class OnRound>
uint64_t alltoall_rounds(const std::vector<std::vector<uint32_t>>& lists, size_t rec,
                         size_t per_pair, Pack&& pack, OnRound&& on_round) {
  const size_t K = lists.size();
  std::vector<size_t> at(K, 0);
  std::vector<uint8_t> send, recv;
  std::vector<uint64_t> send_counts(K), recv_counts;
  uint64_t sent = 0;
  for (;;) {
    send.clear();
    uint64_t more = 0;
    std::vector<std::pair<size_t, size_t>> sent_range(K);  // per dest: [from, to) of lists[d]
    for (size_t d = 0; d < K; ++d) {
      const size_t from = at[d], to = std::min(lists[d].size(), from + per_pair);
      send.resize(send.size() + (to - from) * rec);
      uint8_t* w = send.data() + send.size() - (to - from) * rec;
      for (size_t k = from; k < to; ++k) pack(lists[d][k], w + (k - from) * rec);
      send_counts[d] = (to - from) * rec;
      sent_range[d] = {from, to};
      at[d] = to;
      if (to < lists[d].size()) more = 1;
    }
    sent += send.size();
    mpi_alltoallv(send, send_counts, recv, recv_counts);
    on_round(recv, recv_counts, sent_range);
    mpi_sum(&more, 1);
    if (more == 0) break;
  }
  return sent;
}

// Per rank: the indices i < n whose id_of(i) it owns (state_owner), ascending.
template <class IdOf>
std::vector<std::vector<uint32_t>> by_owner(size_t n, size_t K, IdOf&& id_of) {
  std::vector<std::vector<uint32_t>> lists(K);
  for (size_t i = 0; i < n; ++i) lists[state_owner(id_of(i), K)].push_back(uint32_t(i));
  return lists;
}

// All n indices to rank 0.
std::vector<std::vector<uint32_t>> to_rank0(size_t n, size_t K) {
  std::vector<std::vector<uint32_t>> lists(K);
  lists[0].resize(n);
  for (size_t i = 0; i < n; ++i) lists[0][i] = uint32_t(i);
  return lists;
}

// Sends the records lists[d][k] (`rec` bytes each, packed by pack(i, out)) to every rank d in
// rounds of at most round_bytes; every received record goes to got(source rank, in), in rank
// order. Returns the bytes sent.
template <class Pack, class Got>
uint64_t send_records(const std::vector<std::vector<uint32_t>>& lists, size_t rec,
                      uint64_t round_bytes, Pack&& pack, Got&& got) {
  const size_t K = lists.size();
  const size_t per_pair = std::max<size_t>(1, size_t(round_bytes / (2 * K) / rec));
  return alltoall_rounds(lists, rec, per_pair, pack,
                         [&](const std::vector<uint8_t>& recv,
                             const std::vector<uint64_t>& recv_counts, const auto&) {
                           size_t at = 0;
                           for (size_t src = 0; src < K; ++src)
                             for (uint64_t k = 0; k < recv_counts[src] / rec; ++k, at += rec)
                               got(src, &recv[at]);
                         });
}

// Asks the owners (state_owner) of the ids `want` for `ans` bytes each: the owner writes
// answer(id, out) into a zeroed answer, and got(i, in) reads the one for want[i] (in rank
// order, each round before the next). Rounds of at most round_bytes (8 B a request, ans B an
// answer). Returns the bytes sent: {requests, answers}.
template <class Answer, class Got>
std::pair<uint64_t, uint64_t> ask_owners(const std::vector<int64_t>& want, size_t ans,
                                         uint64_t round_bytes, size_t K, Answer&& answer,
                                         Got&& got) {
  const auto lists = by_owner(want.size(), K, [&](size_t i) { return want[i]; });
  const size_t per_pair = std::max<size_t>(1, size_t(round_bytes / (2 * K) / std::max<size_t>(8, ans)));
  uint64_t answered = 0;
  const uint64_t asked = alltoall_rounds(
      lists, 8, per_pair, [&](uint32_t i, uint8_t* w) { std::memcpy(w, &want[i], 8); },
      [&](const std::vector<uint8_t>& recv, const std::vector<uint64_t>& recv_counts,
          const std::vector<std::pair<size_t, size_t>>& sent_range) {
        const size_t n = recv.size() / 8;
        std::vector<uint8_t> reply(n * ans, 0), back;
        for (size_t k = 0; k < n; ++k) {
          int64_t id;
          std::memcpy(&id, &recv[8 * k], 8);
          answer(id, &reply[k * ans]);
        }
        std::vector<uint64_t> reply_counts(K), back_counts;
        for (size_t d = 0; d < K; ++d) reply_counts[d] = recv_counts[d] / 8 * ans;
        answered += reply.size();
        mpi_alltoallv(reply, reply_counts, back, back_counts);
        size_t at = 0;
        for (size_t d = 0; d < K; ++d)
          for (size_t k = sent_range[d].first; k < sent_range[d].second; ++k, at += ans)
            got(lists[d][k], &back[at]);
      });
  return {asked, answered};
}


void pack_record(const TemporalRecord& r, uint8_t* w) {
  std::memcpy(w, &r.id, 8);
  std::memcpy(w + 8, r.x, 24);
  std::memcpy(w + 32, r.xr, 24);
  std::memcpy(w + 56, r.v, 12);
  std::memcpy(w + 68, r.acc, 12);
  std::memcpy(w + 80, &r.age, 4);
}
TemporalRecord unpack_record(const uint8_t* w) {
  TemporalRecord r;
  std::memcpy(&r.id, w, 8);
  std::memcpy(r.x, w + 8, 24);
  std::memcpy(r.xr, w + 32, 24);
  std::memcpy(r.v, w + 56, 12);
  std::memcpy(r.acc, w + 68, 12);
  std::memcpy(&r.age, w + 80, 4);
  return r;
}
bool by_id(const TemporalRecord& a, const TemporalRecord& b) { return a.id < b.id; }

// Before a distributed read: the filter's owned state answers every rank's requests for the
// ids it read (sorted, unique); the filter then holds the records of this rank's ids (those
// with a previous record), sorted by id. Returns the bytes this rank sent.
uint64_t fetch_temporal_state(TemporalFilter& t, std::vector<int64_t> want, uint64_t round_bytes,
                              size_t K) {
  const std::vector<TemporalRecord> owned = t.take_previous();
  std::sort(want.begin(), want.end());
  want.erase(std::unique(want.begin(), want.end()), want.end());
  std::vector<TemporalRecord> got(want.size());
  std::vector<uint8_t> found(want.size(), 0);
  const auto [asked, answered] = ask_owners(
      want, kStateAnswerBytes, round_bytes, K,
      [&](int64_t id, uint8_t* w) {  // found flag, record
        TemporalRecord key;
        key.id = id;
        auto it = std::lower_bound(owned.begin(), owned.end(), key, by_id);
        if (it == owned.end() || it->id != id) return;
        const uint32_t one = 1;
        std::memcpy(w, &one, 4);
        pack_record(*it, w + 4);
      },
      [&](size_t i, const uint8_t* r) {
        uint32_t flag;
        std::memcpy(&flag, r, 4);
        if (!flag) return;
        found[i] = 1;
        got[i] = unpack_record(r + 4);
      });
  const uint64_t sent = asked + answered;
  std::vector<TemporalRecord> mine;
  mine.reserve(size_t(std::count(found.begin(), found.end(), 1)));
  for (size_t i = 0; i < want.size(); ++i)
    if (found[i]) mine.push_back(got[i]);
  t.set_previous(std::move(mine));  // ascending by id, as `want`
  return sent;
}

// After a distributed read: the records this rank built (input order) go to their owners,
// which keep the first of a duplicated id in the frame's input order (the lowest rank's first:
// the ranks read consecutive ranges) as the filter's next state. Returns the bytes sent.
uint64_t route_temporal_state(TemporalFilter& t, uint64_t round_bytes, size_t K,
                              TemporalFrameStats& stats) {
  std::vector<TemporalRecord> next = t.take_next();
  std::stable_sort(next.begin(), next.end(), by_id);
  auto last = std::unique(next.begin(), next.end(),
                          [](const TemporalRecord& a, const TemporalRecord& b) { return a.id == b.id; });
  stats.duplicates += uint64_t(next.end() - last);
  next.erase(last, next.end());
  std::vector<std::pair<uint32_t, TemporalRecord>> got;  // (source rank, record)
  const uint64_t sent = send_records(
      by_owner(next.size(), K, [&](size_t i) { return next[i].id; }), kRecordBytes, round_bytes,
      [&](uint32_t i, uint8_t* w) { pack_record(next[i], w); },
      [&](size_t src, const uint8_t* r) { got.emplace_back(uint32_t(src), unpack_record(r)); });
  std::vector<TemporalRecord>().swap(next);
  std::sort(got.begin(), got.end(), [](const auto& a, const auto& b) {
    return a.second.id != b.second.id ? a.second.id < b.second.id : a.first < b.first;
  });
  std::vector<TemporalRecord> owned;
  owned.reserve(got.size());
  for (const auto& [src, r] : got) {
    if (!owned.empty() && owned.back().id == r.id) {
      ++stats.duplicates;
      continue;
    }
    owned.push_back(r);
  }
  t.set_next_sorted(std::move(owned));
  return sent;
}

}  // namespace

const std::vector<int64_t>& HeldIds::get() {
  if (!ids_) {
    std::vector<int64_t> want;
    for (size_t b = 0; b < held_->bin_keys().size(); ++b) {
      BinHold hold;
      const ParticleSpan p = held_->bin(b, hold);
      if (p.id) want.insert(want.end(), p.id, p.id + p.size);
    }
    std::sort(want.begin(), want.end());
    want.erase(std::unique(want.begin(), want.end()), want.end());
    ids_ = std::move(want);
  }
  return *ids_;
}

uint64_t exchange_carry(FieldMethod& field, HeldIds& held, bool ids, bool out_of_core,
                        uint64_t round_bytes, const ShardSpec& shard) {
  auto* a = dynamic_cast<AdamsField*>(&field);
  if (!a || !a->settings().carry || !ids || out_of_core) return 0;  // alike on every rank
  uint64_t missing = a->held() ? 0 : 1;
  mpi_sum(&missing, 1);
  if (missing > 0) {  // some rank's last frame left nothing to carry: one process has none
    a->set_held(nullptr);
    return 0;
  }
  const size_t K = size_t(shard.count);
  uint64_t sent = 0;
  // 1. The recorded d_i to their owners.
  std::vector<std::pair<int64_t, double>> mine;  // the ids this rank owns: (id, d), merged
  {
    std::shared_ptr<const DistanceCarry> rec = a->held();
    a->set_held(nullptr);
    sent += send_records(
        by_owner(rec->id.size(), K, [&](size_t i) { return rec->id[i]; }), 16, round_bytes,
        [&](uint32_t i, uint8_t* w) {
          std::memcpy(w, &rec->id[i], 8);
          std::memcpy(w + 8, &rec->d[i], 8);
        },
        [&](size_t, const uint8_t* r) {
          std::pair<int64_t, double> e;
          std::memcpy(&e.first, r, 8);
          std::memcpy(&e.second, r + 8, 8);
          mine.push_back(e);
        });
  }
  std::sort(mine.begin(), mine.end());  // the smallest d first on a duplicated id
  DistanceCarry table;  // the owned ids' d_i, unique
  for (const auto& [id, d] : mine)
    if (table.id.empty() || table.id.back() != id) {
      table.id.push_back(id);
      table.d.push_back(d);
    }
  std::vector<std::pair<int64_t, double>>().swap(mine);
  // 2. The d_i of the ids this rank holds, from their owners (a request round answered in it).
  const std::vector<int64_t>& want = held.get();
  std::vector<double> got(want.size(), std::numeric_limits<double>::quiet_NaN());
  sent += ask_owners(  // the requests' bytes (the answers', as many, are not counted)
              want, 8, round_bytes, K,
              [&](int64_t id, uint8_t* w) {
                const double d = table.find(id);
                std::memcpy(w, &d, 8);
              },
              [&](size_t i, const uint8_t* r) { std::memcpy(&got[i], r, 8); })
              .first;
  auto next = std::make_shared<DistanceCarry>();
  for (size_t i = 0; i < want.size(); ++i)
    if (!std::isnan(got[i])) {
      next->id.push_back(want[i]);
      next->d.push_back(got[i]);
    }
  a->set_held(std::move(next));
  return sent;
}

DistributedFrame read_and_exchange(const std::string& path, const ReconstructOptions& o,
                                   const JobSettings& s, const JobStages& stages,
                                   const ShardSpec& shard, TemporalFilter* temporal) {
  const auto t0 = JobClock::now();
  const BrickPlan& plan = stages.plan();
  const int K = shard.count, me = shard.index;
  DistributedFrame out;
  ExchangeStats& st = out.stats;

  // 1. This rank's share into staging bins (their own spill directory).
  JobSettings staging = s;
  staging.spill.work_dir /= "staging";
  const ReadShare share{me, K};
  // The ranks agree on whether the frame was read before any of them goes on: a share that
  // cannot be read (Stage::input: a bad file, NaNs in this rank's range, …) makes every rank
  // throw an input error, so a sequence skips the frame on all of them as one process does; any
  // other failure (spill disk, memory) stops every rank.
  // The agreement runs after each read of the share (two with a distributed --temporal).
  auto agreed_read = [&](ReadShare rs) {
    FrameInput got;
    uint64_t failed[2] = {0, 0};  // ranks whose read failed with an input error / otherwise
    std::exception_ptr mine_failed;
    try {
      got = read_and_bin(path, o, staging, plan, temporal, &rs);
    } catch (const Interrupted&) {
      throw;  // a signal stops the job (every rank gets it from the launcher)
    } catch (const Error& e) {
      failed[e.stage() == Stage::input ? 0 : 1] = 1;
      mine_failed = std::current_exception();
    } catch (...) {
      failed[1] = 1;
      mine_failed = std::current_exception();
    }
    mpi_sum(failed, 2);
    if (failed[0] + failed[1] > 0) {
      const bool skippable = failed[1] == 0;
      if (mine_failed && skippable) std::rethrow_exception(mine_failed);
      if (mine_failed) {
        try {
          std::rethrow_exception(mine_failed);
        } catch (const Error& e) {
          throw Error(Stage::output, e.what());  // not skippable: the job stops
        }
      }
      throw Error(skippable ? Stage::input : Stage::output,
                  path + ": " + std::to_string(failed[0] + failed[1]) + " of " +
                      std::to_string(K) + " ranks could not read their share of this frame");
    }
    return got;
  };
  // --temporal (by id alone): the ids of the share first, their records from their owners.
  const uint64_t state_round = state_round_bytes(s, size_t(K));
  if (temporal) {
    std::vector<int64_t> ids;
    agreed_read(ReadShare{me, K, &ids});
    st.state_bytes += fetch_temporal_state(*temporal, std::move(ids), state_round, size_t(K));
  }
  FrameInput in = agreed_read(share);
  if (temporal)  // the next state to the ids' owners
    st.state_bytes += route_temporal_state(*temporal, state_round, size_t(K), in.temporal);
  st.read_mode = in.read_mode;
  st.read_particles = in.read_particles;
  SpillBins& sb = *in.bins;
  sb.finish(UINT64_MAX);
  st.staging_flushes = sb.stats().flushes;

  // 2. The frame's counts, boxes and ranges.
  uint64_t counts[4] = {in.particles, in.dropped_clip, in.dropped_invalid, in.read_particles};
  mpi_sum(counts, 4);
  double lo[7], hi[7];
  for (int a = 0; a < 3; ++a) lo[a] = in.lo[a], hi[a] = in.hi[a];
  for (int c = 0; c < 4; ++c) lo[3 + c] = in.attr_lo[c], hi[3 + c] = in.attr_hi[c];
  mpi_min(lo, 7);
  mpi_max(hi, 7);
  in.particles = counts[0];
  in.dropped_clip = counts[1];
  in.dropped_invalid = counts[2];
  for (int a = 0; a < 3; ++a) in.lo[a] = lo[a], in.hi[a] = hi[a];
  for (int c = 0; c < 4; ++c) in.attr_lo[c] = float(lo[3 + c]), in.attr_hi[c] = float(hi[3 + c]);
  if (in.particles == 0)
    throw Error(Stage::input, path + ": no particles" +
                                  (in.dropped_clip ? " inside --clip-box" : std::string()));

  // 3. The frame's bins (keys and totals summed over the ranks), bricks and partition: what
  // one process binning the whole frame has.
  std::vector<uint8_t> mine(sb.bin_keys().size() * 12);
  for (size_t k = 0; k < sb.bin_keys().size(); ++k) {
    const uint32_t n = sb.bin_particles(k);
    std::memcpy(&mine[12 * k], &sb.bin_keys()[k], 8);
    std::memcpy(&mine[12 * k + 8], &n, 4);
  }
  std::vector<uint64_t> byte_counts;
  const std::vector<uint8_t> all = mpi_allgather(mine, byte_counts);
  std::vector<std::pair<uint64_t, uint64_t>> pairs(all.size() / 12);
  for (size_t k = 0; k < pairs.size(); ++k) {
    uint32_t n;
    std::memcpy(&pairs[k].first, &all[12 * k], 8);
    std::memcpy(&n, &all[12 * k + 8], 4);
    pairs[k].second = n;
  }
  std::sort(pairs.begin(), pairs.end());
  std::vector<uint64_t> gkeys;
  std::vector<uint32_t> gtotals;
  for (const auto& [key, n] : pairs) {
    if (!gkeys.empty() && gkeys.back() == key) {
      gtotals.back() += uint32_t(n);
    } else {
      gkeys.push_back(key);
      gtotals.push_back(uint32_t(n));
    }
  }
  const std::vector<Index3> gbricks = bricks_within_reach(gkeys, gtotals, plan.brick_reach());
  std::vector<uint64_t> gbrick_keys(gbricks.size());
  for (size_t i = 0; i < gbricks.size(); ++i) gbrick_keys[i] = pack_index3(gbricks[i]);
  const std::vector<int> shard_of = brick_shards(gbricks, gkeys, gtotals, K);
  st.bins = gkeys.size();
  st.bricks = gbricks.size();

  // 4. The halo, derived. Rank r meshes its bricks and, with mesh smoothing, every brick
  // within the mesh ring of one (pass 2 stitches their raw meshes). A brick gathers the bins
  // within brick_reach(); the per-particle pass's pass p computes a bin from the bins within
  // its own reach r_p, reading pass p − 1's values there: so pass p must be right on the bins
  // within brick_reach() + Σ_{q>p} r_q of a meshed brick, and the rank holds the bins within
  // brick_reach() + Σ_p r_p.
  const int64_t ring =
      needs_mesh_pass(s.mesh_smoothing) ? mesh_pass_reach_bricks(s.mesh_smoothing, plan.brick_cells) : 0;
  std::vector<int64_t> pass_reach;
  if (const ParticleQuantity* q = stages.field().particle_quantity()) pass_reach = pass_reach_bricks(plan, *q);
  int64_t depth_total = plan.brick_reach();
  for (int64_t r : pass_reach) depth_total += r;
  // Constrained smoothing's pass 2 reads the particles (positions only) in the occupancy cells
  // of edge R_c around every moving vertex (constrained_smoothing.cpp: a particle kept lies in
  // a vertex's cell or a neighbour, < 2·R_c per axis away); a vertex lies in its meshed brick's
  // box. So the rank also holds the bins within ⌈(2·R_c + Δx) / brick⌉ + 1 bricks of a meshed
  // brick (their particles need no per-particle values).
  if (constrained_smoothing(s.mesh_smoothing)) {
    const double brick = double(plan.brick_cells) * plan.lattice.dx;
    const double env = 2.0 * envelope_search_radius(s.mesh_smoothing, plan.lattice.dx) * (1.0 + 1e-6) +
                       plan.lattice.dx;
    depth_total = std::max<int64_t>(depth_total, int64_t(std::ceil(env / brick)) + 1);
  }
  // --spray: a particle's cluster is known exactly from the particles within N·L of it (a
  // cluster of fewer than N spans N − 2 links; a piece cut by the halo's edge and reaching it
  // has N − 1 links or more: at least N members), so the classification is exact on every bin
  // used above when the rank also holds the bins ⌈N·L / brick⌉ bricks further.
  if (s.spray.on) {
    const double brick = double(plan.brick_cells) * plan.lattice.dx;
    depth_total += int64_t(std::ceil(double(s.spray.min_cluster) * s.spray.link * (1.0 + 1e-9) / brick));
  }
  st.halo_bricks = depth_total;
  if (depth_total >= 255) throw Error(Stage::settings, "MPI exchange: a halo of 255 bricks or more");
  // dests[g]: the ranks holding global bin g.
  std::vector<std::vector<int>> dests(gkeys.size());
  std::vector<uint8_t> my_depth(gkeys.size(), 255), my_needed(gbricks.size(), 0);
  for (int r = 0; r < K; ++r) {
    std::vector<uint8_t> needed(gbricks.size(), 0);
    for (size_t i = 0; i < gbricks.size(); ++i)
      if (shard_of[i] == r)
        around(gbricks[i], ring, [&](uint64_t key, int64_t) {
          if (const size_t j = find_key(gbrick_keys, key); j != SIZE_MAX) needed[j] = 1;
        });
    std::vector<uint8_t> depth(gkeys.size(), 255);
    for (size_t i = 0; i < gbricks.size(); ++i)
      if (needed[i])
        around(gbricks[i], depth_total, [&](uint64_t key, int64_t d) {
          if (const size_t g = find_key(gkeys, key); g != SIZE_MAX)
            depth[g] = uint8_t(std::min<int64_t>(depth[g], d));
        });
    for (size_t g = 0; g < gkeys.size(); ++g)
      if (depth[g] != 255) dests[g].push_back(r);
    if (r == me) {
      my_depth = std::move(depth);
      my_needed = std::move(needed);
    }
  }

  // 5. The exchange, in rounds: each round a rank sends at most round_bytes / (2K) to each
  // rank, so it sends and receives at most round_bytes.
  // What the bins carry (the spray points' velocity too); alike on every rank (the input's).
  const Wire wire{in.ids, in.carried.velocity, in.carried.density};
  const size_t bpp = wire.bytes();
  st.round_bytes = exchange_round_bytes(s, size_t(K), bpp);
  const size_t per_pair = std::max<size_t>(1, size_t(st.round_bytes / (2 * uint64_t(K)) / bpp));
  std::vector<std::vector<size_t>> out_bins(static_cast<size_t>(K));  // per rank: local bins it gets
  for (size_t i = 0; i < sb.bin_keys().size(); ++i) {
    const size_t g = find_key(gkeys, sb.bin_keys()[i]);
    for (int r : dests[g]) out_bins[size_t(r)].push_back(i);
  }
  auto held = std::make_unique<SpillBins>(
      plan, s.spill, AttributeSet{in.ids, in.carried.velocity, in.carried.density});
  struct Cursor {
    size_t bin = 0, at = 0;
  };
  std::vector<Cursor> cur(static_cast<size_t>(K));
  std::vector<uint8_t> send, recv;
  std::vector<uint64_t> send_counts(static_cast<size_t>(K)), recv_counts;
  LatticeParticles block;
  for (;;) {
    send.clear();
    uint64_t more = 0;
    for (int r = 0; r < K; ++r) {
      Cursor& c = cur[size_t(r)];
      const std::vector<size_t>& list = out_bins[size_t(r)];
      size_t n = 0;
      const size_t start = send.size();
      while (n < per_pair && c.bin < list.size()) {
        BinHold hold;
        const ParticleSpan span = sb.bin(list[c.bin], hold);
        const size_t take = std::min(per_pair - n, span.size - c.at);
        send.resize(send.size() + take * bpp);
        uint8_t* w = send.data() + send.size() - take * bpp;
        for (size_t k = 0; k < take; ++k) wire.pack(span, c.at + k, w + k * bpp);
        n += take;
        c.at += take;
        if (c.at == span.size) {
          ++c.bin;
          c.at = 0;
        }
      }
      send_counts[size_t(r)] = send.size() - start;
      if (c.bin < list.size()) more = 1;
      if (r == me) {
        st.kept_particles += n;
      } else {
        st.sent_particles += n;
        st.sent_bytes += n * bpp;
      }
    }
    mpi_alltoallv(send, send_counts, recv, recv_counts);
    size_t at = 0;
    for (int r = 0; r < K; ++r) {
      const size_t n = size_t(recv_counts[size_t(r)] / bpp);
      if (r != me) {
        st.received_particles += n;
        st.received_bytes += recv_counts[size_t(r)];
      }
      if (n > 0) {
        wire.unpack(recv.data() + at, n, block);
        held->add(block);
      }
      at += size_t(recv_counts[size_t(r)]);
    }
    ++st.rounds;
    mpi_sum(&more, 1);
    if (more == 0) break;
  }
  std::vector<uint8_t>().swap(send);
  std::vector<uint8_t>().swap(recv);
  in.bins.reset();  // the staging bins and their spill files
  held->finish(UINT64_MAX);
  in.bins = std::move(held);

  // 6. Per brick and bin of the held bins: what this rank computes.
  const SpillBins& hb = *in.bins;
  out.owned.assign(hb.bricks().size(), false);
  out.needed.assign(hb.bricks().size(), false);
  for (size_t i = 0; i < hb.bricks().size(); ++i) {
    const size_t j = find_key(gbrick_keys, pack_index3(hb.bricks()[i]));
    if (j == SIZE_MAX) throw Error(Stage::output, "MPI exchange: a held brick is not the frame's");
    out.owned[i] = shard_of[j] == me;
    out.needed[i] = my_needed[j] != 0;
    st.owned_bricks += out.owned[i];
    st.needed_bricks += out.needed[i];
  }
  out.owned_bins.assign(hb.bin_keys().size(), false);
  for (size_t i = 0; i < hb.bin_keys().size(); ++i) {  // a bin's key is its brick's
    const size_t j = find_key(gbrick_keys, hb.bin_keys()[i]);
    if (j == SIZE_MAX) throw Error(Stage::output, "MPI exchange: a held bin has no brick");
    out.owned_bins[i] = shard_of[j] == me;
  }
  out.pass_bins.assign(pass_reach.size(), std::vector<bool>(hb.bin_keys().size(), false));
  for (size_t p = 0; p < pass_reach.size(); ++p) {
    int64_t limit = plan.brick_reach();
    for (size_t q = p + 1; q < pass_reach.size(); ++q) limit += pass_reach[q];
    for (size_t i = 0; i < hb.bin_keys().size(); ++i) {
      const size_t g = find_key(gkeys, hb.bin_keys()[i]);
      out.pass_bins[p][i] = g != SIZE_MAX && int64_t(my_depth[g]) <= limit;
    }
  }
  st.held_bins = hb.bin_keys().size();
  for (size_t i = 0; i < hb.bin_keys().size(); ++i) st.held_particles += hb.bin_particles(i);
  st.seconds = seconds_since(t0);
  out.input = std::move(in);
  return out;
}

uint64_t fetch_spray_history(const SprayHistory& owned, HeldIds& held,
                             uint64_t round_bytes, const ShardSpec& shard, SprayHistory& local) {
  const size_t K = size_t(shard.count);
  const std::vector<int64_t>& want = held.get();
  local = SprayHistory();
  local.valid = owned.valid;  // alike on every rank (fresh, carried, loaded or reset together)
  const auto [asked, answered] = ask_owners(
      want, 1, round_bytes, K,
      [&](int64_t id, uint8_t* w) {  // 0: settled fluid (no entry)
        if (auto it = owned.state.find(id); it != owned.state.end()) *w = it->second;
      },
      [&](size_t i, const uint8_t* r) {
        if (*r != 0) local.state[want[i]] = *r;
      });
  return asked + answered;
}

namespace {
// Sends the (id, entry) pairs v[lists[d][k]] to every rank d (9 B each, rounds of at most
// round_bytes); each received pair goes to got(id, entry). Returns the bytes sent.
template <class Got>
uint64_t send_spray_entries(const std::vector<std::pair<int64_t, uint8_t>>& v,
                            const std::vector<std::vector<uint32_t>>& lists, uint64_t round_bytes,
                            Got&& got) {
  return send_records(
      lists, 9, round_bytes,
      [&](uint32_t i, uint8_t* w) {
        std::memcpy(w, &v[i].first, 8);
        w[8] = v[i].second;
      },
      [&](size_t, const uint8_t* r) {
        int64_t id;
        std::memcpy(&id, r, 8);
        got(id, r[8]);
      });
}
}  // namespace

uint64_t route_spray_history(const SprayHistory& local_next, uint64_t round_bytes,
                             const ShardSpec& shard, SprayHistory& owned) {
  const size_t K = size_t(shard.count);
  std::vector<std::pair<int64_t, uint8_t>> v(local_next.state.begin(), local_next.state.end());
  std::sort(v.begin(), v.end());
  owned = SprayHistory();
  owned.valid = local_next.valid;
  const auto lists = by_owner(v.size(), K, [&](size_t i) { return v[i].first; });
  return send_spray_entries(v, lists, round_bytes, [&](int64_t id, uint8_t e) {
    uint8_t& o = owned.state[id];
    o = std::max(o, e);  // a duplicated id: as one process (the maximum)
  });
}

SprayHistory gather_spray_history(const SprayHistory& mine, uint64_t round_bytes,
                                  const ShardSpec& shard) {
  std::vector<std::pair<int64_t, uint8_t>> v(mine.state.begin(), mine.state.end());
  SprayHistory all;
  all.valid = mine.valid;
  send_spray_entries(v, to_rank0(v.size(), size_t(shard.count)), round_bytes,
                     [&](int64_t id, uint8_t e) { all.state[id] = e; });  // owners: disjoint ids
  return all;
}

std::vector<TemporalRecord> gather_temporal_state(const std::vector<TemporalRecord>& mine,
                                                  uint64_t round_bytes, const ShardSpec& shard) {
  std::vector<TemporalRecord> all;
  send_records(
      to_rank0(mine.size(), size_t(shard.count)), kRecordBytes, round_bytes,
      [&](uint32_t i, uint8_t* w) { pack_record(mine[i], w); },
      [&](size_t, const uint8_t* r) { all.push_back(unpack_record(r)); });
  std::sort(all.begin(), all.end(), by_id);  // the owners' ids are disjoint
  return all;
}

}  // namespace surfstream
