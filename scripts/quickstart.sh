#!/usr/bin/env bash
# surfstream quick start: `scripts/quickstart.sh demo` installs the Debian packages, builds the
# Release tree and runs the demo; `scripts/quickstart.sh test` does the same and runs the whole
# test suite. Both work as root on a fresh Debian 12 machine (sudo is used when not root).
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(cmake ninja-build g++ pkg-config libopenvdb-dev libboost-iostreams-dev libdraco-dev
          libtbb-dev libzstd-dev catch2 nlohmann-json3-dev libcli11-dev zlib1g-dev
          libexpat1-dev libxxhash-dev
          libcpp-httplib-dev  # surfstream serve; the player's nodejs npm chromium: install_player
          libmeshoptimizer-dev  # reconstruct --lod: engine/mesh/mesh_lod.cpp (meshoptimizer 0.18)
          python3-numpy python3-scipy python3-matplotlib  # bench/quality.py and its ctest tests
          liblz4-dev liblzma-dev libhdf5-dev  # VTK XML lz4/lzma compressors, HDF5/H5Part input
          python3-vtk9 python3-h5py  # tests/formats/test_real_writers.cpp: files written by VTK and h5py
          libopenmpi-dev openmpi-bin  # MPI: mpirun -n K surfstream (docs/cluster.md; its tests)
          clang libclang-rt-14-dev)  # clang + libFuzzer runtime: fuzz/build.sh, fuzz/run_all.sh

install_packages() {
  local missing=()
  for p in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  echo "quickstart: installing ${missing[*]}"
  local SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}

# Test-only: the Khronos glTF-Validator (npm gltf-validator, pinned in tests/gltf/package-lock.json)
# that the [gltf] tests run on exported GLBs. Without node or the package they print a SKIP warning.
install_gltf_validator() {
  if ! command -v npm >/dev/null 2>&1; then
    echo "quickstart: installing nodejs npm (for the glTF validator test)"
    local SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq || true
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends nodejs npm >/dev/null ||
      { echo "quickstart: WARNING: nodejs/npm not installed; the glTF validator test will SKIP" >&2; return 0; }
  fi
  npm ci --prefix tests/gltf --no-audit --no-fund --loglevel=error >/dev/null ||
    echo "quickstart: WARNING: npm ci --prefix tests/gltf failed; the glTF validator test will SKIP" >&2
  # three.js (pinned in tests/usd/package-lock.json): the [usd] test loads exports with USDLoader.
  npm ci --prefix tests/usd --no-audit --no-fund --loglevel=error >/dev/null ||
    echo "quickstart: WARNING: npm ci --prefix tests/usd failed; the three.js USD check will SKIP" >&2
}

# The web player's three.js (viewer/package-lock.json; `--omit=dev`: no puppeteer) and, with
# `test`, puppeteer-core plus Debian's chromium for the headless player test (else it SKIPs).
install_player() {
  local dev="--omit=dev" SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  command -v npm >/dev/null 2>&1 ||  # only when missing: a NodeSource nodejs bundles npm
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends nodejs npm >/dev/null ||
    { echo "quickstart: WARNING: nodejs/npm not installed; serve has no player" >&2; return 0; }
  if [ "${1:-}" = test ]; then
    dev=""
    dpkg-query -W -f='${Status}' chromium 2>/dev/null | grep -q "install ok installed" ||
      DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends chromium >/dev/null ||
      echo "quickstart: WARNING: chromium not installed; the player browser test will SKIP" >&2
  fi
  npm ci --prefix viewer $dev --no-audit --no-fund --loglevel=error >/dev/null ||
    echo "quickstart: WARNING: npm ci --prefix viewer failed; serve has no player (test SKIPs)" >&2
}

build() {
  cmake -S . -B build/release -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
  ninja -C build/release
}

case "${1:-demo}" in
  demo)
    install_packages
    install_player
    build
    ./build/release/surfstream demo -o demo_out --merged demo_out/demo.ply --stats-json demo_out/stats.json
    ./build/release/surfstream info demo_out
    echo "quickstart: watch it: ./build/release/surfstream serve demo_out (animated: demo --frames 24)"
    ;;
  test)
    install_packages
    install_gltf_validator
    install_player test
    build
    fuzz/run_all.sh --quick  # every libFuzzer target, -seed=1 -runs=2000; fails on any crash
    (cd build/release && ctest --output-on-failure -j "$(nproc)" --timeout 1200)
    ;;
  build)
    install_packages
    build
    ;;
  *)
    echo "usage: scripts/quickstart.sh demo|test|build" >&2
    exit 2
    ;;
esac
