// MPI session. See mpi_session.h.
#include "io/mpi/mpi_session.h"

#include <cstdlib>
#include <cstring>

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

}  // namespace surfstream
