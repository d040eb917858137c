cmake_minimum_required(VERSION 3.22)
project(surfstream VERSION 0.1.0 LANGUAGES CXX)

# ---------------------------------------------------------------------------
# Build policy
#  * C++20, no compiler extensions.
#  * Release: -O3 -march=x86-64-v2 (SSE4.2/POPCNT baseline; never -march=native).
#  * Floating point: IEEE semantics, no -ffast-math, and -ffp-contract=off so the
#    compiler never fuses a*b+c into an FMA. Together with a fixed summation order
#    this makes every node value bit-identical for any brick size / thread count.
# ---------------------------------------------------------------------------
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()
set(SURFSTREAM_FP_FLAGS -ffp-contract=off -fno-fast-math -fno-finite-math-only)
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
add_compile_options(-march=x86-64-v2 ${SURFSTREAM_FP_FLAGS} -Wall -Wextra -Wno-unused-parameter)

option(SURFSTREAM_BUILD_TESTS "Build the Catch2 test suite" ON)
option(SURFSTREAM_BUILD_BENCH "Build benchmarks (needs OpenVDB)" ON)

# ---------------------------------------------------------------------------
# Dependencies (Debian 12 packages)
# ---------------------------------------------------------------------------
find_package(TBB REQUIRED)
find_package(draco CONFIG REQUIRED)
find_package(ZLIB REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(XXHASH REQUIRED IMPORTED_TARGET libxxhash)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)  # `serve` (io/cache_server.cpp)
find_package(EXPAT REQUIRED)
pkg_check_modules(LZ4 REQUIRED IMPORTED_TARGET liblz4)    # VTK XML vtkLZ4DataCompressor
pkg_check_modules(LZMA REQUIRED IMPORTED_TARGET liblzma)  # VTK XML vtkLZMADataCompressor
pkg_check_modules(HDF5 REQUIRED IMPORTED_TARGET hdf5-serial)  # formats/hdf5_reader.cpp (H5Part)
find_package(meshoptimizer CONFIG REQUIRED)  # engine/mesh/mesh_lod.cpp (Debian libmeshoptimizer-dev)
# OpenVDB: formats/vdb_points_reader.cpp (the one OpenVDB TU of the library) and the benchmarks.
list(APPEND CMAKE_MODULE_PATH "/usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/cmake/OpenVDB")
if(SURFSTREAM_BUILD_BENCH)
  find_package(OpenVDB REQUIRED)
else()
  find_package(OpenVDB)
endif()

# ---------------------------------------------------------------------------
# Layers: engine (pure computation) <- formats (codecs) <- io (files) <- cli
# Sources are globbed per layer so that adding a file needs no CMake edit.
# ---------------------------------------------------------------------------
file(GLOB_RECURSE ENGINE_SOURCES CONFIGURE_DEPENDS engine/*.cpp)
add_library(surfstream_engine STATIC ${ENGINE_SOURCES})
target_include_directories(surfstream_engine PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(surfstream_engine PUBLIC TBB::tbb)
target_link_libraries(surfstream_engine PRIVATE meshoptimizer::meshoptimizer)

file(GLOB_RECURSE FORMATS_SOURCES CONFIGURE_DEPENDS formats/*.cpp)
add_library(surfstream_formats STATIC ${FORMATS_SOURCES})
target_link_libraries(surfstream_formats PUBLIC surfstream_engine draco::draco ZLIB::ZLIB)
target_link_libraries(surfstream_formats PRIVATE EXPAT::EXPAT nlohmann_json::nlohmann_json)  # json: gltf_writer
target_link_libraries(surfstream_formats PRIVATE PkgConfig::LZ4 PkgConfig::LZMA PkgConfig::HDF5)
if(OpenVDB_FOUND)
  target_link_libraries(surfstream_formats PRIVATE OpenVDB::openvdb)
  target_compile_definitions(surfstream_formats PRIVATE SURFSTREAM_HAVE_OPENVDB=1)
endif()

file(GLOB_RECURSE IO_SOURCES CONFIGURE_DEPENDS io/*.cpp)
add_library(surfstream_io STATIC ${IO_SOURCES})
target_link_libraries(surfstream_io PUBLIC surfstream_formats nlohmann_json::nlohmann_json
  PkgConfig::ZSTD PkgConfig::XXHASH)
target_link_libraries(surfstream_io PRIVATE PkgConfig::HTTPLIB)

# MPI (io/mpi/): `mpirun -n K surfstream reconstruct …` ranks meet at a barrier per frame and
# rank 0 composes the manifest. Off or not found: ranks still shard via mpirun's environment.
option(SURFSTREAM_WITH_MPI "Link MPI where found (Debian: libopenmpi-dev)" ON)
if(SURFSTREAM_WITH_MPI)
  set(MPI_CXX_SKIP_MPICXX ON)  # the C API only (no deprecated C++ bindings)
  find_package(MPI COMPONENTS CXX QUIET)
  if(MPI_CXX_FOUND)
    message(STATUS "MPI: ${MPI_CXX_LIBRARIES}")
    target_link_libraries(surfstream_io PRIVATE MPI::MPI_CXX)
    target_compile_definitions(surfstream_io PRIVATE SURFSTREAM_HAVE_MPI=1)
  endif()
endif()

file(GLOB_RECURSE CLI_SOURCES CONFIGURE_DEPENDS cli/*.cpp)
add_executable(surfstream ${CLI_SOURCES})
target_link_libraries(surfstream PRIVATE surfstream_io CLI11::CLI11)
add_subdirectory(viewer)  # the web player: where `serve` finds it, install rules

if(SURFSTREAM_BUILD_BENCH)
  add_subdirectory(bench)
endif()

if(SURFSTREAM_BUILD_TESTS)
  find_package(Catch2 2 REQUIRED)
  enable_testing()
  file(GLOB_RECURSE TEST_SOURCES CONFIGURE_DEPENDS tests/*.cpp)
  add_executable(surfstream_tests ${TEST_SOURCES})
  target_link_libraries(surfstream_tests PRIVATE surfstream_io Catch2::Catch2 PkgConfig::HTTPLIB)
  if(OpenVDB_FOUND)  # tests/formats/test_vdb_points.cpp writes PointDataGrids
    target_link_libraries(surfstream_tests PRIVATE OpenVDB::openvdb)
    target_compile_definitions(surfstream_tests PRIVATE SURFSTREAM_HAVE_OPENVDB=1)
  endif()
  target_compile_definitions(surfstream_tests PRIVATE
    SURFSTREAM_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}"
    SURFSTREAM_CLI_PATH="$<TARGET_FILE:surfstream>")
  add_dependencies(surfstream_tests surfstream)
  include(Catch)
  # CTest splits test names at ';' and then runs no test case at all (and "passes"): refuse them.
  foreach(src IN LISTS TEST_SOURCES)
    file(STRINGS "${src}" bad_names REGEX "TEST_CASE\\(\"[^\"]*;")
    if(bad_names)
      message(FATAL_ERROR "${src}: a Catch2 test name contains ';' (CTest would skip it): ${bad_names}")
    endif()
  endforeach()
  # A test that WARNs "ctest-skip:" (a missing optional tool) is reported as skipped.
  catch_discover_tests(surfstream_tests PROPERTIES SKIP_REGULAR_EXPRESSION "ctest-skip:")
  # The web player: in headless chromium + puppeteer-core, and its level choice in node
  # (viewer/test/*.mjs, docs/player.md); SKIP (77) without chromium, node or `npm ci --prefix viewer`.
  add_test(NAME player_browser COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/viewer/test/node_test.sh
           player_test $<TARGET_FILE:surfstream>)
  add_test(NAME player_lod COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/viewer/test/node_test.sh lod_test)
  set_tests_properties(player_browser player_lod PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600 LABELS player)
endif()
