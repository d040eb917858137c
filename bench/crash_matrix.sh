#!/usr/bin/env bash
# bench/crash_matrix.sh — the full crash/resume matrix (tests/cli/test_resume_matrix.cpp runs a
# pairwise subset in CI): every option set × every crash point that applies to it. Each cell
# runs the crashed job (SURFSTREAM_CRASH_AFTER=KIND:N[:SIG], io/crash_point.h), resumes it with
# --resume --stats-json, and compares with one uninterrupted run of the same options: chunk
# files, the manifest's chunk list and completeness, and the --field-vdb grid, byte for byte.
# Prints one line per cell (exit code of the crash, identical?, bricks_resumed of bricks) and a
# total; exits 1 when any cell differs or fails to resume.
# Usage: bench/crash_matrix.sh [BINARY]   (default build/release/surfstream)
#        SCENE="scene:dambreak:200000:jitter=0.3" bench/crash_matrix.sh
#        ONLY=regex bench/crash_matrix.sh   (option sets whose name matches)
set -uo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BIN="${1:-$ROOT/build/release/surfstream}"
SCENE="${SCENE:-scene:dambreak:100000:jitter=0.3}"
BASE="$SCENE -r 0.01 --quiet --brick-cells 16"
W="$(mktemp -d /tmp/surfstream_crash_matrix.XXXXXX)"
trap 'rm -rf "$W"' EXIT

OPTIONS=(
  "plain|"
  "mesh-smoothing|--mesh-smoothing 2"
  "constrained|--constrained-smoothing 2"
  "attributes|@BALL --attributes velocity,density"
  "normals-field|--normals field"
  "normals-area|--normals area --normal-smoothing 1"
  "field-vdb|--field-vdb VDB"
  "spilled|--memory-limit 64M"
  "spilled-smoothed|--memory-limit 64M --mesh-smoothing 2"
  "ssp07|--method ssp07"
  "apkg07|--method apkg07"
  "temporal|@SEQ --temporal"
  "spray-hysteresis|@SEQ --spray --spray-hysteresis 2"
  "temporal-spilled|@SEQ --temporal --spray --memory-limit 64M"
)
POINTS=(chunks:1 chunks:7 journal:12 chunks:5:TERM journal:9:INT pass1:1 manifest:2 vdb:1
        state:1 state:3 state:2:INT)

snap() {  # the cache's comparable state: chunk files' hashes, manifest chunk lists, the grid
  local dir="$1" vdb="$2"
  (cd "$dir" && find frames -type f -print0 | sort -z | xargs -0 -r sha1sum)
  python3 -c '
import json,sys
m=json.load(open(sys.argv[1]+"/manifest.json"))
for f in m["frames"]:
    print(f["index"], f["complete"], " ".join(c["file"]+":"+c["xxh64"] for c in f["chunks"]))
' "$dir"
  # OpenVDB writes a fresh random UUID (36 bytes at offset 21) per file: masked.
  [ -n "$vdb" ] && python3 -c '
import hashlib,sys
b=bytearray(open(sys.argv[1],"rb").read()); b[21:57]=b"0"*36
print(hashlib.sha1(b).hexdigest(), "grid (uuid masked)")' "$vdb"
}

# Built-in scenes carry no velocity or density: a jittered ball file that does.
python3 - "$W/ball.ply" <<'PY'
import random, sys
r = random.Random(3); pts = []
n = 20; s = 0.01
for k in range(-n, n + 1):
    for j in range(-n, n + 1):
        for i in range(-n, n + 1):
            x, y, z = (c * s + r.uniform(-0.3, 0.3) * s for c in (i, j, k))
            if x * x + y * y + z * z <= (n * s) ** 2: pts.append((x, y, z))
with open(sys.argv[1], "w") as f:
    f.write("ply\nformat ascii 1.0\nelement vertex %d\n" % len(pts))
    for p in ("x", "y", "z", "vx", "vy", "vz", "density"): f.write("property float %s\n" % p)
    f.write("end_header\n")
    for x, y, z in pts: f.write("%.7g %.7g %.7g %.7g %.7g %.7g %.7g\n" % (x, y, z, y, -x, 0.5 * z, 1000 + x))
PY
BALL="$W/ball.ply -r 0.01 --quiet --brick-cells 16"

# The cross-frame carriers (--temporal, spray hysteresis) need ids and a sequence: a jittered
# ball with ids that drifts and wobbles over 4 frames, with a few loose drops above it.
python3 - "$W" <<'PY'
import random, sys
r = random.Random(5); n = 16; s = 0.01; base = []
for k in range(-n, n + 1):
    for j in range(-n, n + 1):
        for i in range(-n, n + 1):
            if i * i + j * j + k * k <= n * n: base.append((i * s, j * s, k * s))
base += [(r.uniform(-0.1, 0.1), r.uniform(-0.1, 0.1), 0.2 + r.uniform(0, 0.1)) for _ in range(40)]
for f in range(4):
    with open("%s/seq_%d.ply" % (sys.argv[1], f), "w") as o:
        o.write("ply\nformat ascii 1.0\nelement vertex %d\n" % len(base))
        for p in ("x", "y", "z"): o.write("property float %s\n" % p)
        o.write("property int id\nend_header\n")
        for i, (x, y, z) in enumerate(base):
            d = [r.uniform(-0.2, 0.2) * s for _ in range(3)]
            o.write("%.7g %.7g %.7g %d\n" % (x + 0.3 * s * f + d[0], y + d[1], z + d[2], i))
PY
SEQ="$W/seq_{}.ply --frames 0:3 -r 0.01 --quiet --brick-cells 16"

cells=0 bad=0
printf '%-18s %-14s %5s %-10s %s\n' options crash exit identical bricks_resumed
for entry in "${OPTIONS[@]}"; do
  name="${entry%%|*}" opts="${entry#*|}"
  [ -n "${ONLY:-}" ] && [[ ! "$name" =~ $ONLY ]] && continue
  ref="$W/ref_$name" vref=""
  base="$BASE"
  if [[ "$opts" == @BALL* ]]; then base="$BALL" opts="${opts#@BALL }"; fi
  seq=""
  if [[ "$opts" == @SEQ* ]]; then base="$SEQ" opts="${opts#@SEQ }" seq=1; fi
  ropts="${opts//VDB/$ref.vdb}"
  [ "$opts" != "$ropts" ] && vref="$ref.vdb"
  if ! "$BIN" reconstruct $base $ropts -o "$ref" --stats-json "$ref.json" 2>"$W/err"; then
    echo "$name: reference run failed: $(cat "$W/err")"; bad=$((bad + 1)); continue
  fi
  total=$(python3 -c 'import json,sys; print(sum(f["bricks"] for f in json.load(open(sys.argv[1]))["frames"]))' "$ref.json")
  snap "$ref" "$vref" >"$ref.snap"
  for point in "${POINTS[@]}"; do
    case "$point" in
      pass1:*) [[ "$opts" == *smoothing* || "$opts" == *area* ]] || continue ;;
      vdb:*) [ -n "$vref" ] || continue ;;
      state:*) [ -n "$seq" ] || continue ;;
    esac
    out="$W/run_${name}_${point//:/_}" vout=""
    oopts="${opts//VDB/$out.vdb}"
    [ -n "$vref" ] && vout="$out.vdb"
    (SURFSTREAM_CRASH_AFTER="$point" exec "$BIN" reconstruct $base $oopts -o "$out" 2>"$W/err")
    code=$?
    cells=$((cells + 1))
    if ! "$BIN" reconstruct $base $oopts -o "$out" --resume --stats-json "$out.json" 2>"$W/err"; then
      printf '%-18s %-14s %5s %-10s %s\n' "$name" "$point" "$code" "NO-RESUME" "$(head -c 120 "$W/err")"
      bad=$((bad + 1)); rm -rf "$out"*; continue
    fi
    resumed=$(python3 -c 'import json,sys; print(sum(f.get("bricks_resumed", 0) for f in json.load(open(sys.argv[1]))["frames"]))' "$out.json")
    same=yes
    snap "$out" "$vout" | sed "s|$out|REF|g" >"$out.snap"
    sed "s|$ref|REF|g" "$ref.snap" | cmp -s - "$out.snap" || { same=NO; bad=$((bad + 1)); }
    printf '%-18s %-14s %5s %-10s %s of %s\n' "$name" "$point" "$code" "$same" "$resumed" "$total"
    rm -rf "$out" "$out".*
  done
  rm -rf "$ref" "$ref".*
done
echo "crash_matrix: $cells cells, $bad failures ($SCENE and a 4-frame sequence with ids, brick 16)"
[ "$bad" -eq 0 ]
