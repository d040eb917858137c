#!/usr/bin/env bash
# perf_targets.sh — issue #25's targets: surfstream sph and zb05 against openvdb_peer on the
# shared dam break 036 and drop 016, interleaved rounds, medians; prints wall and CPU ratios,
# bytes per triangle and PASS/FAIL (exit 1 when a target fails). See bench/README.md.
#
#   bash bench/perf_targets.sh [--runs 3] [--build DIR] [--threads N] [--tmp DIR]
#        [--data-dir DIR] [--frames dambreak/frame_036,drop/frame_016] [--json FILE]
#        [--baseline OTHER_BUILD_DIR]
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in -h|--help) awk 'NR>1 && !/^#/{exit} NR>1{sub(/^# ?/,"");print}' "${BASH_SOURCE[0]}"; exit 0 ;; esac
command -v python3 >/dev/null || { echo "perf_targets.sh: python3 is required" >&2; exit 2; }
exec python3 "$REPO/bench/perf_targets.py" "$@"
