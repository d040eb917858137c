#!/usr/bin/env bash
# brick_size.sh — surfstream wall time and peak RSS as a function of --brick-cells, so the
# default (kDefaultBrickCells in io/reconstruct.h) can be chosen by measurement.
#
#   bash bench/brick_size.sh [--runs 3] [--build build/release] [--sizes "16 24 32 48 64 96"]
#                            [--threads N] [--input SPEC:RADIUS ...] [--tmp DIR]
#   --tmp DIR: where the caches go (default /tmp; /dev/shm takes the disk out)
#
# Inputs (default): scene:dambreak:1000000 (r = 0.01) and the real dam-break frame
# sph/dambreak/frame_036.bgeo (r = 0.009) from $SURFSTREAM_DATA_DIR or <repo>/../shared/data.
# Every size is run N times (sizes interleaved within a round); medians are printed.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
RUNS=3
BUILD="build/release"
SIZES="16 24 32 48 64 96"
THREADS=""
TMPBASE="/tmp"
INPUTS=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --runs) RUNS="$2"; shift 2 ;;
    --build) BUILD="$2"; shift 2 ;;
    --sizes) SIZES="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --tmp) TMPBASE="$2"; shift 2 ;;
    --input) INPUTS+=("$2"); shift 2 ;;
    -h|--help) awk 'NR>1 && !/^#/{exit} NR>1{sub(/^# ?/,"");print}' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "brick_size.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done

BUILD_DIR="$BUILD"; [[ "$BUILD_DIR" = /* ]] || BUILD_DIR="$REPO/$BUILD_DIR"
if [[ ! -x "$BUILD_DIR/surfstream" && -x "$REPO/build/bench/surfstream" ]]; then
  echo "note: $BUILD_DIR/surfstream missing; using $REPO/build/bench" >&2
  BUILD_DIR="$REPO/build/bench"
fi
SURFSTREAM="$BUILD_DIR/surfstream"
[[ -x "$SURFSTREAM" ]] || { echo "brick_size.sh: $SURFSTREAM not built (ninja -C $BUILD_DIR surfstream)" >&2; exit 2; }
if [[ ! -x /usr/bin/time ]]; then
  echo "installing GNU time (/usr/bin/time missing)" >&2
  if [[ $(id -u) -eq 0 ]]; then apt-get install -y -qq time >&2; else sudo apt-get install -y -qq time >&2; fi
fi

DATA_DIR="${SURFSTREAM_DATA_DIR:-$REPO/../shared/data}"
if [[ ${#INPUTS[@]} -eq 0 ]]; then
  INPUTS+=("scene:dambreak:1000000:0.01")
  f="$DATA_DIR/sph/dambreak/frame_036.bgeo"
  if [[ -f "$f" ]]; then INPUTS+=("$f:0.009"); else echo "SKIP $f (not found)"; fi
fi
thread_args=()
[[ -n "$THREADS" ]] && thread_args=(--threads "$THREADS")

WORK="$(mktemp -d "$TMPBASE/surfstream_bricks.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
RESULTS="$WORK/results.jsonl"
: > "$RESULTS"
echo "surfstream: $SURFSTREAM; sizes: $SIZES; runs: $RUNS; threads: ${THREADS:-all ($(nproc) cores)}"

for item in "${INPUTS[@]}"; do
  input="${item%:*}"
  radius="${item##*:}"
  for ((run = 1; run <= RUNS; ++run)); do
    for b in $SIZES; do
      rm -rf "$WORK/out" "$WORK/stats.json"
      export LOADAVG="$(cut -d' ' -f1 /proc/loadavg)"
      if /usr/bin/time -v -o "$WORK/time.txt" "$SURFSTREAM" reconstruct "$input" -o "$WORK/out" \
           --particle-radius "$radius" --cell-size 0.5 --kernel-radius 4 --brick-cells "$b" \
           --overwrite --quiet --stats-json "$WORK/stats.json" "${thread_args[@]}" \
           > /dev/null 2> "$WORK/stderr.txt"; then
        ok=1
      else
        ok=0
        echo "FAIL brick $b on $input (run $run): $(tail -1 "$WORK/stderr.txt")" >&2
      fi
      python3 - "$RESULTS" "$input" "$b" "$run" "$ok" "$WORK/stats.json" "$WORK/time.txt" <<'PY'
import json, re, sys
res, inp, b, run, ok, stats, timef = sys.argv[1:]
import os
rec = {"input": inp, "brick": int(b), "run": int(run), "ok": ok == "1",
       "loadavg": float(os.environ.get("LOADAVG", "nan"))}
if rec["ok"]:
    s = json.load(open(stats))
    t = open(timef).read()
    rec["rss_time"] = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", t).group(1)) * 1024
    sec = {}
    for fr in s["frames"]:
        for k, v in fr["seconds"].items():
            sec[k] = sec.get(k, 0.0) + v
    # Stats key: "encode_write_cpu" (Draco encode + chunk file write, parallel, CPU summed
    # over threads); older builds wrote "encode_cpu". Normalized to "encode_cpu" here.
    if "encode_cpu" not in sec:
        sec["encode_cpu"] = sec.get("encode_write_cpu", 0.0)
    rec.update(total=s["seconds_total"], rss_self=s["peak_rss_bytes"], triangles=s["triangles"],
               chunks=s["chunks"], bytes=s["bytes"], particles=s["particles"], seconds=sec,
               gathered=sum(fr["gathered_particles"] for fr in s["frames"]),
               bricks=sum(fr["bricks"] for fr in s["frames"]))
with open(res, "a") as f:
    f.write(json.dumps(rec) + "\n")
PY
      rm -rf "$WORK/out"
    done
    echo "  done: $(basename "$input") round $run/$RUNS" >&2
  done
done

python3 - "$RESULTS" <<'PY'
import json, os, statistics, sys
recs = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
med = statistics.median
inputs = []
for r in recs:
    if r["input"] not in inputs:
        inputs.append(r["input"])
for inp in inputs:
    name = inp if inp.startswith("scene:") else os.path.basename(os.path.dirname(inp)) + "/" + os.path.basename(inp)
    rs = [r for r in recs if r["input"] == inp]
    parts = next((r["particles"] for r in rs if r["ok"]), None)
    print(f"\n{name}  (particles {parts:,})" if parts else f"\n{name}")
    hdr = ["brick", "total s", "min s", "max s", "bricks_wall s", "field+MC cpu s", "enc+write cpu s",
           "write s", "peak RSS MB", "bricks", "chunks", "gather/particle", "triangles", "bytes/tri", "fails"]
    rows = []
    for b in sorted({r["brick"] for r in rs}):
        ok = [r for r in rs if r["brick"] == b and r["ok"]]
        nf = sum(1 for r in rs if r["brick"] == b and not r["ok"])
        if not ok:
            rows.append([str(b)] + ["-"] * 13 + [str(nf)])
            continue
        tris = sorted({r["triangles"] for r in ok})
        rows.append([str(b), f"{med([r['total'] for r in ok]):.3f}", f"{min(r['total'] for r in ok):.3f}",
                     f"{max(r['total'] for r in ok):.3f}",
                     f"{med([r['seconds']['bricks_wall'] for r in ok]):.3f}",
                     f"{med([r['seconds']['gather_cpu'] + r['seconds']['field_cpu'] + r['seconds']['mesh_cpu'] for r in ok]):.3f}",
                     f"{med([r['seconds']['encode_cpu'] for r in ok]):.3f}",
                     f"{med([r['seconds']['write'] for r in ok]):.3f}",
                     f"{med([r['rss_time'] for r in ok]) / 2**20:.0f}",
                     str(ok[0]["bricks"]), str(ok[0]["chunks"]),
                     f"{ok[0]['gathered'] / max(ok[0]['particles'], 1):.2f}",
                     ",".join(f"{t:,}" for t in tris),
                     f"{med([r['bytes'] / max(r['triangles'], 1) for r in ok]):.2f}", str(nf)])
    w = [max(len(h), *(len(x[i]) for x in rows)) for i, h in enumerate(hdr)]
    print("  ".join(h.rjust(w[i]) for i, h in enumerate(hdr)))
    for x in rows:
        print("  ".join(v.rjust(w[i]) for i, v in enumerate(x)))
    best = min((r for r in rows if r[1] != "-"), key=lambda x: float(x[1]), default=None)
    if best:
        print(f"fastest median: --brick-cells {best[0]} ({best[1]} s)")
loads = [r["loadavg"] for r in recs]
print(f"\n1-min load average before each run: min {min(loads):.2f}, median {med(loads):.2f}, max {max(loads):.2f}"
      f" on {os.cpu_count()} cores")
print("columns: total s = seconds_total (median; min/max over runs); bricks_wall = brick pipeline wall;")
print("  field+MC cpu = gather+field+mesh CPU summed over threads; enc+write cpu = Draco encode + chunk file")
print("  write (encode_write_cpu, summed over threads); write = serial emit stage (journal/manifest);")
print("  peak RSS from /usr/bin/time -v;")
print("  gather/particle = particles gathered over all bricks (own + halo) / particles (halo overhead);")
print("  triangles listed per distinct value (should be one value per size and nearly equal across sizes).")
PY
