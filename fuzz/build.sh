#!/usr/bin/env bash
# fuzz/build.sh — builds the libFuzzer targets into build/fuzz/ with clang++
# (-fsanitize=fuzzer,address,undefined; UB aborts). Needs the Debian packages clang and
# libclang-rt-14-dev plus the library's own build dependencies. The sources each target needs
# are compiled directly (no OpenVDB, no CMake); a generated build.ninja keeps rebuilds
# incremental. Usage: fuzz/build.sh [target ...]   (default: all targets)
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="$ROOT/build/fuzz"
CXX="${CXX_FUZZ:-clang++}"
mkdir -p "$OUT"
command -v "$CXX" >/dev/null || { echo "fuzz/build.sh: $CXX not found (apt-get install clang libclang-rt-14-dev)" >&2; exit 1; }

TARGETS=(ply xyz bgeo vtk_legacy vtk_xml csv manifest chunk_load draco_header)
# Library sources the targets link (everything in formats/ but the OpenVDB reader and field writer, and the
# io/engine files behind the manifest, the chunk cache reader and the GLB export).
LIB_SOURCES=($(cd "$ROOT" && ls formats/*.cpp | grep -v vdb_)
             io/manifest.cpp io/atomic_file.cpp io/chunk_cache.cpp io/gltf_export.cpp
             io/sequence.cpp engine/quantization.cpp engine/mesh/mesh_topology.cpp)
SAN="-fsanitize=address,undefined -fno-sanitize-recover=undefined"
CXXFLAGS="-std=c++20 -O1 -g -fno-omit-frame-pointer -ffp-contract=off $SAN -I$ROOT -I$ROOT/fuzz"
LIBS="-ldraco -lz -lexpat -ltbb -lxxhash -lzstd -lpthread"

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
  echo "  command = \$cxx $SAN -fsanitize=fuzzer \$in -o \$out $LIBS"
  echo "  description = LINK \$out"
  objs=()
  for s in "${LIB_SOURCES[@]}"; do
    o="obj/${s//\//_}.o"
    echo "build $o: cc $ROOT/$s"
    echo "  extra = -fsanitize=fuzzer-no-link"
    objs+=("$o")
  done
  echo "build libfuzzlib.a: ar ${objs[*]}"
  for t in "${TARGETS[@]}"; do
    echo "build obj/fuzz_$t.o: cc $ROOT/fuzz/fuzz_$t.cpp"
    echo "  extra = -fsanitize=fuzzer-no-link"
    echo "build fuzz_$t: link obj/fuzz_$t.o libfuzzlib.a"
  done
} > "$OUT/build.ninja.new"
cmp -s "$OUT/build.ninja.new" "$OUT/build.ninja" 2>/dev/null || mv "$OUT/build.ninja.new" "$OUT/build.ninja"
rm -f "$OUT/build.ninja.new"

want=()
for t in "${@:-${TARGETS[@]}}"; do want+=("fuzz_$t"); done
ninja -C "$OUT" "${want[@]}"
