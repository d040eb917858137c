#!/usr/bin/env bash
# fuzz/build.sh — builds the libFuzzer targets into build/fuzz/ with clang++
# (-fsanitize=fuzzer,address,undefined; UB aborts). Needs the Debian packages clang and
# libclang-rt-14-dev plus the library's own build dependencies. The sources each target needs
# are compiled directly (no CMake); a generated build.ninja keeps rebuilds incremental. Only
# vdb_points uses OpenVDB: formats/vdb_points_reader.cpp is compiled with the sanitizers and linked
# with Debian's uninstrumented libopenvdb (the library's other dependencies, tbb, blosc, zlib,
# boost_iostreams, log4cplus, come with its shared object; our TU needs tbb and Imath directly).
# Usage: fuzz/build.sh [target ...]   (default: all targets; make_vdb_corpus = the seed generator)
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="$ROOT/build/fuzz"
CXX="${CXX_FUZZ:-clang++}"
mkdir -p "$OUT"
command -v "$CXX" >/dev/null || { echo "fuzz/build.sh: $CXX not found (apt-get install clang libclang-rt-14-dev)" >&2; exit 1; }

TARGETS=(ply xyz bgeo vtk_legacy vtk_xml vtk_collection numpy hdf5 csv manifest cache_state chunk_load chunk_decode draco_header vdb_points)
# Library sources the targets link (everything in formats/ but the OpenVDB reader and field writer, and the
# io/engine files behind the manifest, the chunk cache reader and the GLB export).
LIB_SOURCES=($(cd "$ROOT" && ls formats/*.cpp | grep -v vdb_)
             io/manifest.cpp io/atomic_file.cpp io/cache_lock.cpp io/chunk_cache.cpp io/gltf_export.cpp io/journal.cpp io/verify.cpp io/crash_point.cpp
             io/sequence.cpp engine/quantization.cpp engine/mesh/mesh_topology.cpp)
SAN="-fsanitize=address,undefined -fno-sanitize-recover=undefined"
CXXFLAGS="-std=c++20 -O1 -g -fno-omit-frame-pointer -ffp-contract=off $SAN -I$ROOT -I$ROOT/fuzz -I/usr/include/hdf5/serial"
LIBS="-ldraco -lz -llz4 -llzma -L/usr/lib/x86_64-linux-gnu/hdf5/serial -lhdf5 -lexpat -ltbb -lxxhash -lzstd -lpthread"
VDB_FLAGS="-DSURFSTREAM_HAVE_OPENVDB=1 -I/usr/include/Imath"
VDB_LIBS="-lopenvdb -ltbb -lImath-3_1"

{
  echo "cxx = $CXX"
  echo "cxxflags = $CXXFLAGS"
  echo "rule cc"
  echo "  command = \$cxx \$cxxflags \$extra -MMD -MF \$out.d -c \$in -o \$out"
  echo "  depfile = \$out.d"
  echo "  deps = gcc"
  echo "  description = CXX \$in"
  echo "rule ar"
  echo "  command = rm -f \$out && ar rcs \$out \$in"
  echo "rule link"
  echo "  command = \$cxx $SAN -fsanitize=fuzzer \$in -o \$out $LIBS \$extra_libs"
  echo "  description = LINK \$out"
  echo "rule plain"
  echo "  command = \$cxx -std=c++20 -O1 $VDB_FLAGS \$in -o \$out $VDB_LIBS"
  echo "  description = CXX+LINK \$out"
  objs=()
  for s in "${LIB_SOURCES[@]}"; do
    o="obj/${s//\//_}.o"
    echo "build $o: cc $ROOT/$s"
    echo "  extra = -fsanitize=fuzzer-no-link"
    objs+=("$o")
  done
  echo "build libfuzzlib.a: ar ${objs[*]}"
  echo "build obj/formats_vdb_points_reader.cpp.o: cc $ROOT/formats/vdb_points_reader.cpp"
  echo "  extra = -fsanitize=fuzzer-no-link $VDB_FLAGS"
  for t in "${TARGETS[@]}"; do
    echo "build obj/fuzz_$t.o: cc $ROOT/fuzz/fuzz_$t.cpp"
    echo "  extra = -fsanitize=fuzzer-no-link"
    if [ "$t" = vdb_points ]; then
      echo "build fuzz_$t: link obj/fuzz_$t.o obj/formats_vdb_points_reader.cpp.o libfuzzlib.a"
      echo "  extra_libs = $VDB_LIBS"
    else
      echo "build fuzz_$t: link obj/fuzz_$t.o libfuzzlib.a"
    fi
  done
  echo "build make_vdb_corpus: plain $ROOT/fuzz/make_vdb_corpus.cpp"
} > "$OUT/build.ninja.new"
cmp -s "$OUT/build.ninja.new" "$OUT/build.ninja" 2>/dev/null || mv "$OUT/build.ninja.new" "$OUT/build.ninja"
rm -f "$OUT/build.ninja.new"

want=()
for t in "${@:-${TARGETS[@]}}"; do
  if [ "$t" = make_vdb_corpus ]; then want+=("$t"); else want+=("fuzz_$t"); fi
done
ninja -C "$OUT" "${want[@]}"
