// MPI session. See mpi_session.h.
#include "io/mpi/mpi_session.h"

#include <cstdlib>
#include <cstring>
#include <climits>
#include <numeric>

#include "engine/error.h"

#ifdef SURFSTREAM_HAVE_MPI
#include <mpi.h>
#endif

namespace surfstream {
namespace {

std::optional<MpiWorld> g_world;

bool launched_with_ranks() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE"})
    if (const char* s = std::getenv(v); s && std::atoi(s) > 1) return true;
  return false;
}

}  // namespace

bool mpi_built() {
#ifdef SURFSTREAM_HAVE_MPI
  return true;
#else
  return false;
#endif
}

void mpi_start_if_launched(int* argc, char*** argv) {
#ifdef SURFSTREAM_HAVE_MPI
  if (g_world || !launched_with_ranks()) return;
  MPI_Init(argc, argv);
  MpiWorld w;
  MPI_Comm_rank(MPI_COMM_WORLD, &w.rank);
  MPI_Comm_size(MPI_COMM_WORLD, &w.size);
  g_world = w;
#else
  (void)argc;
  (void)argv;
  (void)launched_with_ranks;
#endif
}

std::optional<MpiWorld> mpi_world() { return g_world; }

void mpi_barrier() {
#ifdef SURFSTREAM_HAVE_MPI
  if (g_world) MPI_Barrier(MPI_COMM_WORLD);
#endif
}

void mpi_finish(int code) {
#ifdef SURFSTREAM_HAVE_MPI
  if (!g_world) return;
  if (code != 0) MPI_Abort(MPI_COMM_WORLD, code);  // the other ranks may wait at a barrier
  MPI_Finalize();
  g_world.reset();
#else
  (void)code;
#endif
}

namespace {

std::vector<int> int_counts(const std::vector<uint64_t>& c, std::vector<int>& displ) {
  std::vector<int> out(c.size());
  displ.assign(c.size(), 0);
  uint64_t at = 0;
  for (size_t i = 0; i < c.size(); ++i) {
    if (c[i] > uint64_t(INT_MAX) || at > uint64_t(INT_MAX))
      throw Error(Stage::output, "MPI exchange: a message of 2 GiB or more");
    out[i] = int(c[i]);
    displ[i] = int(at);
    at += c[i];
  }
  if (at > uint64_t(INT_MAX)) throw Error(Stage::output, "MPI exchange: a round of 2 GiB or more");
  return out;
}

}  // namespace

namespace {
/// In-place MPI_Allreduce; `op` 0 sum (uint64), 1 min, 2 max (double).
void allreduce(void* v, int n, int op) {
#ifdef SURFSTREAM_HAVE_MPI
  if (g_world)
    MPI_Allreduce(MPI_IN_PLACE, v, n, op == 0 ? MPI_UINT64_T : MPI_DOUBLE,
                  op == 0 ? MPI_SUM : op == 1 ? MPI_MIN : MPI_MAX, MPI_COMM_WORLD);
#else
  (void)v, (void)n, (void)op;
#endif
}
}  // namespace

void mpi_sum(uint64_t* v, int n) { allreduce(v, n, 0); }
void mpi_min(double* v, int n) { allreduce(v, n, 1); }
void mpi_max(double* v, int n) { allreduce(v, n, 2); }

std::vector<uint8_t> mpi_allgather(const std::vector<uint8_t>& mine, std::vector<uint64_t>& counts) {
  const int size = g_world ? g_world->size : 1;
  counts.assign(size_t(size), 0);
#ifdef SURFSTREAM_HAVE_MPI
  if (g_world) {
    uint64_t n = mine.size();
    MPI_Allgather(&n, 1, MPI_UINT64_T, counts.data(), 1, MPI_UINT64_T, MPI_COMM_WORLD);
    std::vector<int> displ;
    const std::vector<int> c = int_counts(counts, displ);
    std::vector<uint8_t> all(size_t(std::accumulate(counts.begin(), counts.end(), uint64_t(0))));
    if (mine.size() > uint64_t(INT_MAX)) throw Error(Stage::output, "MPI allgather: 2 GiB or more");
    MPI_Allgatherv(mine.data(), int(mine.size()), MPI_BYTE, all.data(), c.data(), displ.data(),
                   MPI_BYTE, MPI_COMM_WORLD);
    return all;
  }
#endif
  counts[0] = mine.size();
  return mine;
}

void mpi_alltoallv(const std::vector<uint8_t>& send, const std::vector<uint64_t>& send_counts,
                   std::vector<uint8_t>& recv, std::vector<uint64_t>& recv_counts) {
  recv_counts.assign(send_counts.size(), 0);
#ifdef SURFSTREAM_HAVE_MPI
  if (g_world) {
    MPI_Alltoall(send_counts.data(), 1, MPI_UINT64_T, recv_counts.data(), 1, MPI_UINT64_T,
                 MPI_COMM_WORLD);
    std::vector<int> sd, rd;
    const std::vector<int> sc = int_counts(send_counts, sd), rc = int_counts(recv_counts, rd);
    recv.resize(size_t(std::accumulate(recv_counts.begin(), recv_counts.end(), uint64_t(0))));
    MPI_Alltoallv(send.data(), sc.data(), sd.data(), MPI_BYTE, recv.data(), rc.data(), rd.data(),
                  MPI_BYTE, MPI_COMM_WORLD);
    return;
  }
#endif
  recv = send;
  recv_counts = send_counts;
}

}  // namespace surfstream
