// vtk_legacy_reader.h — reads particles from a legacy VTK file (".vtk", "# vtk DataFile Version 2.0–5.1").
// Spec: VTK User's Guide "VTK File Formats" (legacy section); ASCII and BINARY (big-endian) bodies,
// DATASET POLYDATA / UNSTRUCTURED_GRID, including the 5.x OFFSETS/CONNECTIVITY cell form and METADATA.
// Limits/cost: an open-time scan reads the header lines and seeks past binary arrays (ASCII: one token
// pass); then one cursor per used array (positions, id, velocity, density) streams bounded chunks.
#pragma once
#include <memory>
#include <string>

#include "formats/particle_reader.h"

namespace surfstream {

/// Opens a legacy VTK file. POINTS (float or double, any integer type too) are the particles;
/// point attributes recognised in POINT_DATA (SCALARS, VECTORS or FIELD arrays, first match wins):
///   id (integer, 1 component) · velocity or v (3 components) · density or rho (1 component).
/// Cells, cell data and every other array are skipped. Throws
/// Error(Stage::input, "<path>: vtk: <what> at byte N" / "... at line L") for malformed files.
std::unique_ptr<ParticleReader> open_vtk_legacy_reader(const std::string& path);

}  // namespace surfstream
