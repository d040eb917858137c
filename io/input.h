// input.h — opens a particle file with the right reader: by magic bytes first, file extension second, override first of all.
// Formats: ply (ascii/binary), xyz (raw float32 triples), xyz64 (raw float64 triples), bgeo (classic v5, gzip or plain),
// vtk (legacy), vtu/vtp (VTK XML), pvtu/pvtp/pvd (VTK collections), csv (delimited text, also .txt),
// vdb (OpenVDB PointDataGrid), npy/npz (NumPy).
// Limits/cost: reads at most the first few (decompressed) bytes to detect; all errors are Error(Stage::input, "<path>: ...").
#pragma once
#include <memory>
#include <string>

#include "formats/particle_reader.h"

namespace surfstream {

/// The format names accepted by `format_override` (and detection results):
/// "ply", "xyz", "xyz64", "bgeo", "vtk", "vtu", "vtp", "pvtu", "pvtp", "pvd", "csv", "vdb", "npy", "npz",
/// "hdf5" (also .h5part).
const char* supported_particle_formats();

/// Detects the format of `path` without opening a reader (magic bytes first: "ply", "Bgeo", "# vtk DataFile",
/// "<?xml"/"<VTKFile" with type UnstructuredGrid/PolyData, the OpenVDB magic; then the extension
/// .ply .xyz .bgeo .vtk .vtu .vtp .csv .txt .vdb): returns one of the format names, or throws
/// Error(Stage::input) for missing/unreadable/empty files, unsupported variants and unknown formats.
std::string detect_particle_format(const std::string& path);

/// Opens `path` with the reader for its format. `format_override` (one of the supported names)
/// skips detection; an unknown override throws Error(Stage::settings). Missing file, directory,
/// unreadable or empty file, unsupported variant or unknown format throw Error(Stage::input).
struct ParticleInputOptions {
  std::string npz_key;  ///< --npz-key: the .npz member holding the positions ("" = by name)
  std::string h5_path;  ///< --h5-path: the HDF5 group or N×3 dataset ("" = the only Step#N)
};
/// HDF5 paths may name an object inside the file as "FILE::OBJECT" (e.g. "sim.h5part::Step#3"):
/// open_particle_file splits it off when FILE exists and OBJECT is not empty.
std::unique_ptr<ParticleReader> open_particle_file(const std::string& path,
                                                   const std::string& format_override = "",
                                                   const ParticleInputOptions& options = {});

}  // namespace surfstream
