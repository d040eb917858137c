#!/usr/bin/env bash
# methods_table.sh — every field method (zb05, ssp07, sph, anisotropic; apkg07 when the CLI has
# it) on the same scenes (ball, torus, dam break), then every smoothing option per method on the
# ball, all through `surfstream reconstruct`; accuracy measured by bench/quality on the welded
# output. Prints markdown tables (time per stage, particles/s, triangles, distance to the
# analytic surface in r, volume error, normal deviation, peak RSS, ratios). See bench/README.md.
#
#   bash bench/methods_table.sh [--quick] [--runs N] [--count N] [--jitter J] [--threads N]
#        [--build DIR] [--tmp DIR] [--methods "zb05 sph"] [--scenes "ball torus dambreak"]
#        [--smoothing-scenes "ball dambreak"]
#        [--smoothing "mesh 25 weighted,pde 5"] [--no-smoothing] [--out FILE.md]
#        [--update-doc docs/methods.md]
#
#   --quick            100k-particle scenes, 1 run per configuration (a few minutes)
#   (default)          1M-particle scenes, 3 runs per configuration (medians)
#   --update-doc FILE  replace the <!-- methods_table:begin/end --> block of FILE with the tables
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in -h|--help) awk 'NR>1 && !/^#/{exit} NR>1{sub(/^# ?/,"");print}' "${BASH_SOURCE[0]}"; exit 0 ;; esac
command -v python3 >/dev/null || { echo "methods_table.sh: python3 is required" >&2; exit 2; }
exec python3 "$REPO/bench/methods_table.py" "$@"
