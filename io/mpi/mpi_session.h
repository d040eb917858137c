// mpi_session.h — MPI for `mpirun -n K surfstream …`, started only when a launcher set the
// rank variables (OMPI_COMM_WORLD_SIZE, PMI_SIZE) to more than one rank, so a plain run pays
// no MPI start-up. Ranks run as shards (io/job/shard.h) that exchange particles (exchange.h,
// with the collectives below): after each frame they meet at a barrier and rank 0 composes
// manifest.json. Built without MPI (SURFSTREAM_WITH_MPI off or no
// MPI found) these are no-ops and mpirun ranks still shard through the same variables, the
// last rank to finish composing under the cache lock. A failing rank aborts the job.
#pragma once
#include <cstdint>
#include <optional>
#include <vector>

namespace surfstream {

struct MpiWorld {
  int rank = 0, size = 1;
};

/// MPI_Init when launched by mpirun with more than one rank (and built with MPI).
void mpi_start_if_launched(int* argc, char*** argv);
/// The running world (nullopt: MPI not started).
std::optional<MpiWorld> mpi_world();
/// MPI_Barrier on the world (no-op without MPI).
void mpi_barrier();
/// Exit path: MPI_Finalize after success, MPI_Abort(code) otherwise (no-op without MPI).
void mpi_finish(int code);
/// Whether this binary was built with MPI.
bool mpi_built();

/// Collectives on the world, for io/mpi/exchange.h (every rank calls them in the same order;
/// without a started world they act on this process alone). Element-wise, in place: sums,
/// minima, maxima (doubles hold floats exactly).
void mpi_sum(uint64_t* v, int n);
void mpi_min(double* v, int n);
void mpi_max(double* v, int n);
/// Every rank's bytes, concatenated in rank order; `counts` gets each rank's byte count.
std::vector<uint8_t> mpi_allgather(const std::vector<uint8_t>& mine, std::vector<uint64_t>& counts);
/// MPI_Alltoallv of bytes: send holds send_counts[d] bytes for rank d, in rank order; recv gets
/// recv_counts[s] bytes from rank s, in rank order. Every count and total below 2^31.
void mpi_alltoallv(const std::vector<uint8_t>& send, const std::vector<uint64_t>& send_counts,
                   std::vector<uint8_t>& recv, std::vector<uint64_t>& recv_counts);

}  // namespace surfstream
