// vtk_xml_reader.h — reads particles from VTK XML UnstructuredGrid (.vtu) and PolyData (.vtp) files.
// Spec: VTK User's Guide "VTK File Formats" (XML section): DataArray format ascii | binary (base64) |
// appended (raw or base64 AppendedData), header_type UInt32 | UInt64, vtkZLibDataCompressor, byte_order.
// Limits/cost: one expat (SAX) pass collects array metadata and inline byte ranges (stopping at
// AppendedData); then one seekable cursor per used array decodes bounded chunks (zlib block by block).
#pragma once
#include <memory>
#include <string>

#include "formats/particle_reader.h"

namespace surfstream {

/// Opens a .vtu/.vtp file. Points (Float32/Float64, 3 components, or any numeric type) are the
/// particles; PointData arrays recognised by Name: id (integer types, 1 component) · velocity or v
/// (3 components) · density or rho (1 component). Several Pieces are delivered one after another.
/// Throws Error(Stage::input, "<path>: vtu: <what> at byte N" / "... line L") for malformed files.
std::unique_ptr<ParticleReader> open_vtk_xml_reader(const std::string& path);

}  // namespace surfstream
