#include "io/input.h"

#include <zlib.h>

#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <system_error>

#include "formats/bgeo_reader.h"
#include "formats/csv_reader.h"
#include "formats/hdf5_reader.h"
#include "formats/numpy_reader.h"
#include "formats/ply_reader.h"
#include "formats/vdb_points_reader.h"
#include "formats/vtk_collection.h"
#include "formats/vtk_legacy_reader.h"
#include "formats/vtk_xml_reader.h"
#include "formats/xyz_reader.h"

namespace surfstream {
namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw Error(Stage::input, path + ": " + what);
}

// Checks that `path` is a readable, non-empty regular file (or a readable non-directory).
void check_file(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::file_status st = fs::status(path, ec);
  if (ec || !fs::exists(st)) {
    if (ec && ec != std::errc::no_such_file_or_directory) fail(path, "cannot access: " + ec.message());
    fail(path, "no such file");
  }
  if (fs::is_directory(st)) fail(path, "is a directory, expected a particle file");
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) fail(path, std::string("cannot open: ") + std::strerror(errno));
  std::fclose(f);
  if (fs::is_regular_file(st)) {
    uint64_t size = fs::file_size(path, ec);
    if (!ec && size == 0) fail(path, "empty file (0 bytes)");
  }
}

bool ends_with(const std::string& s, const char* suffix) {
  size_t n = std::strlen(suffix);
  if (s.size() < n) return false;
  for (size_t i = 0; i < n; ++i)
    if (std::tolower(static_cast<unsigned char>(s[s.size() - n + i])) != suffix[i]) return false;
  return true;
}

bool is_nsj(const unsigned char* m, size_t n) {
  return n >= 4 && m[0] == 0x7f && m[1] == 'N' && m[2] == 'S' && m[3] == 'J';
}

const char* kUnsupportedBgeo = "bgeo: unsupported BGEO variant (binary JSON / .bgeo.sc)";

bool starts_with_ci(const unsigned char* m, size_t n, const char* prefix) {
  size_t k = std::strlen(prefix);
  if (n < k) return false;
  for (size_t i = 0; i < k; ++i)
    if (std::tolower(m[i]) != std::tolower(static_cast<unsigned char>(prefix[i]))) return false;
  return true;
}

// VTK XML: "<?xml" or "<VTKFile" (after an optional UTF-8 BOM and whitespace); the dataset type
// comes from the VTKFile element's type attribute in the first 4 KiB. Returns "" when not VTK XML.
std::string detect_vtk_xml(const std::string& path, const unsigned char* m, size_t n) {
  size_t i = 0;
  if (n >= 3 && m[0] == 0xEF && m[1] == 0xBB && m[2] == 0xBF) i = 3;
  while (i < n && std::isspace(m[i])) ++i;
  if (!starts_with_ci(m + i, n - i, "<?xml") && !starts_with_ci(m + i, n - i, "<VTKFile")) return "";
  std::string head(4096, '\0');
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) fail(path, std::string("cannot open: ") + std::strerror(errno));
  head.resize(std::fread(head.data(), 1, head.size(), f));
  std::fclose(f);
  size_t at = head.find("<VTKFile");
  if (at == std::string::npos) fail(path, "XML file without a <VTKFile> element in its first 4 KiB; not a VTK XML file");
  std::string tag = head.substr(at, head.find('>', at) - at);
  if (tag.find("type=\"UnstructuredGrid\"") != std::string::npos || tag.find("type='UnstructuredGrid'") != std::string::npos)
    return "vtu";
  if (tag.find("type=\"PolyData\"") != std::string::npos || tag.find("type='PolyData'") != std::string::npos)
    return "vtp";
  for (auto [type, fmt] : {std::pair{"PUnstructuredGrid", "pvtu"}, {"PPolyData", "pvtp"}, {"Collection", "pvd"}})
    if (tag.find(std::string("type=\"") + type + "\"") != std::string::npos ||
        tag.find(std::string("type='") + type + "'") != std::string::npos)
      return fmt;
  fail(path, "vtu: unsupported VTK XML dataset type in <VTKFile> (supported: UnstructuredGrid, PolyData, "
             "PUnstructuredGrid, PPolyData, Collection)");
}

}  // namespace

const char* supported_particle_formats() {
  return "ply, xyz, xyz64, bgeo, vtk, vtu, vtp, pvtu, pvtp, pvd, csv, vdb, npy, npz, hdf5";
}

std::string detect_particle_format(const std::string& path) {
  check_file(path);
  unsigned char m[8] = {};
  size_t n = 0;
  {
    std::FILE* f = std::fopen(path.c_str(), "rb");
    if (!f) fail(path, std::string("cannot open: ") + std::strerror(errno));
    n = std::fread(m, 1, sizeof m, f);
    bool err = std::ferror(f);
    std::fclose(f);
    if (err) fail(path, "read error while detecting the format");
    if (n == 0) fail(path, "empty file (0 bytes)");
  }
  if (n >= 4 && std::memcmp(m, "ply", 3) == 0 && (m[3] == '\n' || m[3] == '\r')) return "ply";
  if (n >= 4 && std::memcmp(m, "Bgeo", 4) == 0) return "bgeo";
  if (starts_with_ci(m, n, "# vtk Da")) return "vtk";  // "# vtk DataFile Version x.y"
  if (n >= 8 && std::memcmp(m, "\x20\x42\x44\x56\0\0\0\0", 8) == 0) return "vdb";  // int64 0x56444220 ("VDB ") LE
  if (std::string x = detect_vtk_xml(path, m, n); !x.empty()) return x;
  if (n >= 6 && std::memcmp(m, "\x93NUMPY", 6) == 0) return "npy";
  if (n >= 4 && std::memcmp(m, "PK\x03\x04", 4) == 0) return "npz";  // a zip: NumPy's savez
  if (has_hdf5_signature(path)) return "hdf5";
  if (is_nsj(m, n)) fail(path, std::string(kUnsupportedBgeo) + ": binary-JSON magic 7f 4e 53 4a");
  if (n >= 2 && m[0] == 0x1f && m[1] == 0x8b) {
    // Peek at the decompressed magic.
    gzFile gz = gzopen(path.c_str(), "rb");
    if (!gz) fail(path, "cannot open gzip stream");
    unsigned char d[4] = {};
    int got = gzread(gz, d, 4);
    gzclose_r(gz);
    if (got == 4 && std::memcmp(d, "Bgeo", 4) == 0) return "bgeo";
    if (got == 4 && is_nsj(d, 4))
      fail(path, std::string(kUnsupportedBgeo) + ": gzip-compressed binary-JSON BGEO");
    if (got == 4 && std::memcmp(d, "ply", 3) == 0)
      fail(path, "gzip-compressed PLY is not supported; decompress it first");
    fail(path, std::string("gzip-compressed file of unknown content (not classic BGEO); supported formats: ") +
                   supported_particle_formats());
  }
  if (ends_with(path, ".bgeo.sc") || ends_with(path, ".geo.sc"))
    fail(path, std::string(kUnsupportedBgeo) + ": .sc (blosc) compression");
  if (ends_with(path, ".xyz")) return "xyz";
  if (ends_with(path, ".ply")) return "ply";    // the PLY reader reports what is wrong
  if (ends_with(path, ".bgeo") || ends_with(path, ".geo")) return "bgeo";  // likewise
  if (ends_with(path, ".vtk")) return "vtk";  // the readers report what is wrong
  if (ends_with(path, ".vtu")) return "vtu";
  if (ends_with(path, ".vtp")) return "vtp";
  if (ends_with(path, ".csv") || ends_with(path, ".txt")) return "csv";
  if (ends_with(path, ".vdb")) return "vdb";
  for (const char* e : {"pvtu", "pvtp", "pvd", "npy", "npz"})
    if (ends_with(path, ("." + std::string(e)).c_str())) return e;
  if (ends_with(path, ".h5part") || ends_with(path, ".h5") || ends_with(path, ".hdf5")) return "hdf5";
  fail(path, std::string("unknown particle file format (no known magic bytes or extension); supported formats: ") +
                 supported_particle_formats());
}

std::unique_ptr<ParticleReader> open_particle_file(const std::string& path, const std::string& format_override,
                                                   const ParticleInputOptions& opt) {
  if (size_t at = path.rfind("::"); at != std::string::npos && at + 2 < path.size() && opt.h5_path.empty()) {
    std::error_code ec;
    if (!std::filesystem::exists(path, ec) && std::filesystem::is_regular_file(path.substr(0, at), ec)) {
      ParticleInputOptions o = opt;
      o.h5_path = path.substr(at + 2);
      return open_particle_file(path.substr(0, at), format_override.empty() ? "hdf5" : format_override, o);
    }
  }
  std::string fmt;
  if (!format_override.empty()) {
    const std::string known = std::string(", ") + supported_particle_formats() + ",";
    if (known.find(", " + format_override + ",") == std::string::npos)
      throw Error(Stage::settings, "unknown input format '" + format_override + "'; supported formats: " +
                                       supported_particle_formats());
    check_file(path);
    fmt = format_override;
  } else {
    fmt = detect_particle_format(path);
  }
  if (fmt == "ply") return open_ply_reader(path);
  if (fmt == "xyz") return open_xyz_reader(path, false);
  if (fmt == "xyz64") return open_xyz_reader(path, true);
  if (fmt == "vtk") return open_vtk_legacy_reader(path);
  if (fmt == "vtu" || fmt == "vtp") return open_vtk_xml_reader(path);
  if (fmt == "csv") return open_csv_reader(path);
  if (fmt == "vdb") return open_vdb_points_reader(path);
  if (fmt == "pvtu" || fmt == "pvtp") return open_vtk_parallel_reader(path);
  if (fmt == "npy") return open_npy_reader(path);
  if (fmt == "npz") return open_npz_reader(path, opt.npz_key);
  if (fmt == "hdf5") return open_hdf5_reader(path, opt.h5_path);
  if (fmt == "pvd") {
    std::vector<PvdEntry> e = read_pvd(path);
    if (e.size() != 1)
      fail(path, "pvd: a time series of " + std::to_string(e.size()) + " frames; reconstruct it as a sequence");
    return open_particle_file(e[0].file, "", opt);
  }
  return open_bgeo_reader(path);
}

}  // namespace surfstream
