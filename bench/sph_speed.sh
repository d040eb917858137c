#!/usr/bin/env bash
# sph_speed.sh — `surfstream reconstruct --method sph -l 2 -c 0.5 --iso 0.6` vs the OpenVDB
# pipeline (openvdb_peer) on the SPlisHSPlasH dam-break frame 36 and drop frame 16, interleaved,
# medians of 3; prints "up to encoder" and "end to end" ratios to OpenVDB next to the issue #4
# targets and the splashsurf-derived ratios. See bench/README.md.
#
#   bash bench/sph_speed.sh [--runs 3] [--build DIR] [--threads N] [--tmp DIR]
#        [--data-dir DIR] [--peer PATH/openvdb_peer] [--out FILE.md] [--update-doc docs/methods.md]
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in -h|--help) awk 'NR>1 && !/^#/{exit} NR>1{sub(/^# ?/,"");print}' "${BASH_SOURCE[0]}"; exit 0 ;; esac
command -v python3 >/dev/null || { echo "sph_speed.sh: python3 is required" >&2; exit 2; }
exec python3 "$REPO/bench/sph_speed.py" "$@"
