// vtk_collection.h — VTK XML collections: ParaView's .pvd time series (Collection of DataSet
// timestep/file entries) and the parallel .pvtu/.pvtp files (one Piece Source per rank).
// Spec: VTK User's Guide "VTK File Formats" (Parallel File Formats); ParaView's vtkPVDReader.
// Cost: one expat pass over the small index file; the pieces are opened one at a time.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "formats/particle_reader.h"

namespace surfstream {

struct PvdEntry {
  double time = 0;   ///< DataSet timestep
  std::string file;  ///< path of the frame's file, resolved against the .pvd's directory
};

/// Reads a .pvd: its DataSets in file order (one per timestep; a timestep with several `part`s is
/// rejected). Throws Error(Stage::input, "<path>: pvd: <what>") for malformed files.
std::vector<PvdEntry> read_pvd(const std::string& path);

/// Opens a .pvtu/.pvtp: its pieces (paths relative to the file's directory) are read in turn as one
/// frame, one piece file open at a time; attributes are those every piece has.
std::unique_ptr<ParticleReader> open_vtk_parallel_reader(const std::string& path);

}  // namespace surfstream
