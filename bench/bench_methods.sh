#!/usr/bin/env bash
# bench_methods.sh — throughput of every field method relative to Zhu–Bridson (zb05) on the same
# input, cell size and kernel radius (issue #4: each method should reach ≥ 0.5× zb05). The
# methods are run interleaved, N rounds, in one invocation; the table gives medians of
# field+MC (bin + the bricks' wall time × the gather/field/MC share of the brick work, as
# bench_core.sh) and of end to end, and each method's zb05/method time ratio (= throughput ratio).
#
#   bash bench/bench_methods.sh [--runs 3] [--build build/release] [--threads N]
#                               [--methods "zb05 ssp07 sph anisotropic"] [--input SPEC:RADIUS ...]
#
# Default inputs: scene:ball:1000000:0.01 and the SPlisHSPlasH dam-break frame 36 (r 0.009)
# from $SURFSTREAM_DATA_DIR (else <repo>/../shared/data), skipped when absent. The machine load
# (uptime) is printed before and after: on a shared machine the ratios are rough.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
RUNS=3; BUILD="build/release"; THREADS=""; METHODS="zb05 ssp07 sph anisotropic"; INPUTS=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --runs) RUNS="$2"; shift 2 ;;
    --build) BUILD="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --methods) METHODS="$2"; shift 2 ;;
    --input) INPUTS+=("$2"); shift 2 ;;
    -h|--help) awk 'NR>1 && !/^#/{exit} NR>1{sub(/^# ?/,"");print}' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "bench_methods.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
[[ "$BUILD" = /* ]] || BUILD="$REPO/$BUILD"
SS="$BUILD/surfstream"
[[ -x "$SS" ]] || { echo "bench_methods.sh: need $SS (ninja -C $BUILD surfstream)" >&2; exit 2; }
DATA="${SURFSTREAM_DATA_DIR:-$REPO/../shared/data}"
if [[ ${#INPUTS[@]} -eq 0 ]]; then
  INPUTS=("scene:ball:1000000:0.01")
  DB="$DATA/sph/dambreak/frame_036.bgeo"
  if [[ -f "$DB" ]]; then INPUTS+=("$DB:0.009"); else echo "SKIP dam break: $DB absent" >&2; fi
fi
TMP="$(mktemp -d /tmp/bench_methods.XXXXXX)"
trap 'rm -rf "$TMP"' EXIT
echo "load before: $(uptime)"
n=0
for inp in "${INPUTS[@]}"; do
  spec="${inp%:*}"; r="${inp##*:}"
  for ((run = 0; run < RUNS; ++run)); do
    for m in $METHODS; do
      n=$((n + 1))
      "$SS" reconstruct "$spec" -r "$r" --method "$m" -o "$TMP/out" --overwrite --quiet \
        ${THREADS:+--threads "$THREADS"} --stats-json "$TMP/s_${n}.json"
      printf '%s\t%s\t%s\n' "$spec" "$m" "$TMP/s_${n}.json" >> "$TMP/index.tsv"
    done
  done
done
echo "load after:  $(uptime)"
python3 - "$TMP/index.tsv" <<'PY'
import json, statistics, sys, os
rows = {}
order = []
for line in open(sys.argv[1]):
    spec, m, path = line.rstrip("\n").split("\t")
    d = json.load(open(path))
    s = d["frames"][0]["seconds"]
    work = s["gather_cpu"] + s["field_cpu"] + s["mesh_cpu"]
    other = s.get("encode_write_cpu", 0.0) + s.get("write", 0.0)
    share = work / (work + other) if work + other > 0 else 1.0
    key = (spec, m)
    if key not in rows:
        rows[key] = []
        order.append(key)
    rows[key].append((s["bin"] + s["bricks_wall"] * share, d["seconds_total"], d["peak_rss_bytes"]))
med = statistics.median
print(f"{'input':<28} {'method':<12} {'field+MC s':>10} {'total s':>8} {'RSS MB':>7} "
      f"{'fmc zb05/m':>10} {'total zb05/m':>12}")
for spec, m in order:
    v = rows[(spec, m)]
    f, t, rss = med([x[0] for x in v]), med([x[1] for x in v]), med([x[2] for x in v])
    z = rows.get((spec, "zb05"))
    fz = med([x[0] for x in z]) if z else float("nan")
    tz = med([x[1] for x in z]) if z else float("nan")
    name = spec if spec.startswith("scene:") else os.path.basename(spec)
    print(f"{name:<28} {m:<12} {f:>10.3f} {t:>8.3f} {rss / 2**20:>7.0f} {fz / f:>10.2f}x {tz / t:>11.2f}x")
PY
