#!/usr/bin/env bash
# bench_core.sh — surfstream vs the OpenVDB peer (bench/openvdb_peer) on the same particles and
# settings (cell 0.5 r, kernel support 4 r, iso 0). Every input is run N times by both tools,
# interleaved in the same invocation; the table reports medians. See bench/README.md.
#
#   bash bench/bench_core.sh [--runs 3] [--build build/release] [--quick] [--threads N]
#                            [--input SPEC:RADIUS ...] [--keep]
#
#   --runs N        repetitions per input and tool (median is reported; default 3)
#   --build DIR     build dir holding `surfstream` and `openvdb_peer` (default build/release;
#                   relative to the repo root; falls back to build/bench if binaries are missing)
#   --quick         skip the 10M-particle generated scene
#   --threads N     pass --threads N to both tools (default: all cores)
#   --tmp DIR       where outputs (cache, PLY) go (default /tmp; /dev/shm takes the disk out)
#   --input S:R     benchmark only these inputs (repeatable); S is a file or scene:NAME:COUNT,
#                   R the particle radius, e.g. --input scene:dambreak:10000000:0.01
#   --keep          keep the raw per-run files (printed path) instead of deleting them
#
# Data: real frames come from $SURFSTREAM_DATA_DIR, else <repo>/../shared/data.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
RUNS=3
BUILD="build/release"
QUICK=0
THREADS=""
TMPBASE="/tmp"
KEEP=0
INPUTS=()

while [[ $# -gt 0 ]]; do
  case "$1" in
    --runs) RUNS="$2"; shift 2 ;;
    --build) BUILD="$2"; shift 2 ;;
    --quick) QUICK=1; shift ;;
    --threads) THREADS="$2"; shift 2 ;;
    --tmp) TMPBASE="$2"; shift 2 ;;
    --input) INPUTS+=("$2"); shift 2 ;;
    --keep) KEEP=1; shift ;;
    -h|--help) awk 'NR>1 && !/^#/{exit} NR>1{sub(/^# ?/,"");print}' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "bench_core.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done

abspath() { [[ "$1" = /* ]] && echo "$1" || echo "$REPO/$1"; }
BUILD_DIR="$(abspath "$BUILD")"
find_peer() {  # openvdb_peer sits next to surfstream; older builds put it in bench/
  if [[ -x "$1/openvdb_peer" ]]; then echo "$1/openvdb_peer";
  elif [[ -x "$1/bench/openvdb_peer" ]]; then echo "$1/bench/openvdb_peer"; fi
}
if [[ ! -x "$BUILD_DIR/surfstream" || -z "$(find_peer "$BUILD_DIR")" ]]; then
  if [[ -x "$REPO/build/bench/surfstream" && -n "$(find_peer "$REPO/build/bench")" ]]; then
    echo "note: $BUILD_DIR lacks surfstream/openvdb_peer; using $REPO/build/bench" >&2
    BUILD_DIR="$REPO/build/bench"
  else
    echo "bench_core.sh: need $BUILD_DIR/surfstream and $BUILD_DIR/openvdb_peer" >&2
    echo "  build: cmake -S $REPO -B $BUILD_DIR -G Ninja -DCMAKE_BUILD_TYPE=Release &&" \
         "ninja -C $BUILD_DIR surfstream openvdb_peer" >&2
    exit 2
  fi
fi
SURFSTREAM="$BUILD_DIR/surfstream"
PEER="$(find_peer "$BUILD_DIR")"

if [[ ! -x /usr/bin/time ]]; then
  echo "installing GNU time (/usr/bin/time missing)" >&2
  if [[ $(id -u) -eq 0 ]]; then apt-get install -y -qq time >&2; else sudo apt-get install -y -qq time >&2; fi
fi
command -v python3 >/dev/null || { echo "bench_core.sh: python3 is required" >&2; exit 2; }

DATA_DIR="${SURFSTREAM_DATA_DIR:-$REPO/../shared/data}"
if [[ ${#INPUTS[@]} -eq 0 ]]; then
  INPUTS+=("scene:dambreak:1000000:0.01")
  if [[ $QUICK -eq 0 ]]; then INPUTS+=("scene:dambreak:10000000:0.01"); fi
  for spec in "sph/dambreak/frame_036.bgeo:0.009" "sph/drop/frame_016.bgeo:0.0052"; do
    f="$DATA_DIR/${spec%:*}"
    if [[ -f "$f" ]]; then INPUTS+=("$f:${spec##*:}"); else echo "SKIP $f (not found)"; fi
  done
fi

WORK="$(mktemp -d "$TMPBASE/surfstream_bench.XXXXXX")"
cleanup() { if [[ $KEEP -eq 0 ]]; then rm -rf "$WORK"; else echo "raw results kept in $WORK" >&2; fi; }
trap cleanup EXIT
RESULTS="$WORK/results.jsonl"
: > "$RESULTS"

thread_args=()
[[ -n "$THREADS" ]] && thread_args=(--threads "$THREADS")

echo "surfstream: $SURFSTREAM"
echo "peer:       $PEER"
echo "runs: $RUNS per tool and input (interleaved), threads: ${THREADS:-all ($(nproc) cores)}," \
     "cell 0.5 r, kernel 4 r"

for item in "${INPUTS[@]}"; do
  input="${item%:*}"
  radius="${item##*:}"
  for ((run = 1; run <= RUNS; ++run)); do
    # (a) surfstream
    out="$WORK/ss_out"
    stats="$WORK/ss_stats.json"
    timef="$WORK/ss_time.txt"
    rm -rf "$out" "$stats"
    export LOADAVG="$(cut -d' ' -f1 /proc/loadavg)"
    if ! /usr/bin/time -v -o "$timef" "$SURFSTREAM" reconstruct "$input" -o "$out" \
         --particle-radius "$radius" --cell-size 0.5 --kernel-radius 4 --overwrite --quiet \
         --stats-json "$stats" "${thread_args[@]}" > "$WORK/ss_stdout.txt" 2> "$WORK/ss_stderr.txt"; then
      echo "FAIL surfstream on $input (run $run):" >&2
      tail -5 "$WORK/ss_stderr.txt" >&2
      python3 - "$RESULTS" "$input" "$radius" "$run" <<'PY'
import json, sys
with open(sys.argv[1], "a") as f:
    f.write(json.dumps({"tool": "surfstream", "input": sys.argv[2], "radius": float(sys.argv[3]),
                        "run": int(sys.argv[4]), "failed": True}) + "\n")
PY
    else
      python3 - "$RESULTS" "$input" "$radius" "$run" "$stats" "$timef" <<'PY'
import json, os, re, sys
res, inp, radius, run, stats_path, time_path = sys.argv[1:]
s = json.load(open(stats_path))
t = open(time_path).read()
rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", t).group(1))
wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", t).group(1)
secs = 0.0
for part in wall.split(":"):
    secs = secs * 60 + float(part)
sec = {}
for fr in s["frames"]:
    for k, v in fr["seconds"].items():
        sec[k] = sec.get(k, 0.0) + v
# Stats key: "encode_write_cpu" (Draco encode + chunk file write, parallel, CPU summed over
# threads); older builds wrote "encode_cpu". Normalized to "encode_cpu" here.
if "encode_cpu" not in sec:
    sec["encode_cpu"] = sec.get("encode_write_cpu", 0.0)
rec = {"tool": "surfstream", "input": inp, "radius": float(radius), "run": int(run),
       "particles": s["particles"], "triangles": s["triangles"], "vertices": s["vertices"],
       "bytes": s["bytes"], "bytes_per_triangle": s["bytes_per_triangle"],
       "chunks": s["chunks"], "threads": s["threads"], "brick_cells": s["brick_cells"],
       "seconds_total": s["seconds_total"], "peak_rss_self": s["peak_rss_bytes"],
       "peak_rss_time": rss_kb * 1024, "wall_time": secs, "seconds": sec,
       "loadavg": float(os.environ.get("LOADAVG", "nan"))}
with open(res, "a") as f:
    f.write(json.dumps(rec) + "\n")
PY
    fi
    rm -rf "$out"

    # (b) the OpenVDB peer
    ply="$WORK/peer.ply"
    timef="$WORK/peer_time.txt"
    export LOADAVG="$(cut -d' ' -f1 /proc/loadavg)"
    if ! /usr/bin/time -v -o "$timef" "$PEER" "$input" --particle-radius "$radius" \
         --cell-size 0.5 --kernel-radius 4 "${thread_args[@]}" -o "$ply" \
         > "$WORK/peer_stdout.txt" 2> "$WORK/peer_stderr.txt"; then
      echo "FAIL openvdb_peer on $input (run $run):" >&2
      tail -5 "$WORK/peer_stderr.txt" >&2
      python3 - "$RESULTS" "$input" "$radius" "$run" <<'PY'
import json, sys
with open(sys.argv[1], "a") as f:
    f.write(json.dumps({"tool": "openvdb", "input": sys.argv[2], "radius": float(sys.argv[3]),
                        "run": int(sys.argv[4]), "failed": True}) + "\n")
PY
    else
      python3 - "$RESULTS" "$input" "$radius" "$run" "$WORK/peer_stdout.txt" "$timef" "$ply" <<'PY'
import json, os, re, sys
res, inp, radius, run, out_path, time_path, ply = sys.argv[1:]
p = json.loads(open(out_path).read().strip().splitlines()[-1])
t = open(time_path).read()
rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", t).group(1))
wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", t).group(1)
secs = 0.0
for part in wall.split(":"):
    secs = secs * 60 + float(part)
rec = {"tool": "openvdb", "input": inp, "radius": float(radius), "run": int(run),
       "particles": p["particles"], "triangles": p["triangles"], "vertices": p["vertices"],
       "bytes": os.path.getsize(ply), "seconds_total": p["seconds"]["total"],
       "peak_rss_self": p["peak_rss_bytes"], "peak_rss_time": rss_kb * 1024,
       "wall_time": secs, "seconds": p["seconds"],
       "loadavg": float(os.environ.get("LOADAVG", "nan"))}
with open(res, "a") as f:
    f.write(json.dumps(rec) + "\n")
PY
    fi
    rm -f "$ply"
    echo "  done: $(basename "$input") run $run/$RUNS" >&2
  done
done

python3 - "$RESULTS" <<'PY'
import json, statistics, sys, os
recs = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
inputs = []
for r in recs:
    if r["input"] not in inputs:
        inputs.append(r["input"])
med = statistics.median
MB = 1024.0 * 1024.0

def name(i):
    return i if i.startswith("scene:") else os.path.basename(os.path.dirname(i)) + "/" + os.path.basename(i)

def fieldmc(r):
    s = r["seconds"]
    work = s["gather_cpu"] + s["field_cpu"] + s["mesh_cpu"]
    other = s["encode_cpu"] + s["write"]
    share = work / (work + other) if work + other > 0 else 1.0
    return s["bin"] + s["bricks_wall"] * share

rows = []
for inp in inputs:
    ss = [r for r in recs if r["input"] == inp and r["tool"] == "surfstream" and not r.get("failed")]
    vd = [r for r in recs if r["input"] == inp and r["tool"] == "openvdb" and not r.get("failed")]
    nfail = sum(1 for r in recs if r["input"] == inp and r.get("failed"))
    row = {"input": name(inp), "n_ss": len(ss), "n_vdb": len(vd), "fail": nfail}
    if ss:
        row.update(
            particles=ss[0]["particles"],
            ss_total=med([r["seconds_total"] for r in ss]),
            ss_wall=med([r["wall_time"] for r in ss]),
            ss_read=med([r["seconds"]["read"] for r in ss]),
            ss_fmc=med([fieldmc(r) for r in ss]),
            ss_enc=med([r["seconds"]["encode_cpu"] for r in ss]),
            ss_fmc_cpu=med([r["seconds"]["bin"] + (r["seconds"]["gather_cpu"] + r["seconds"]["field_cpu"]
                            + r["seconds"]["mesh_cpu"]) / r["threads"] for r in ss]),
            ss_write=med([r["seconds"]["write"] for r in ss]),
            ss_tris=med([r["triangles"] for r in ss]),
            ss_bpt=med([r["bytes_per_triangle"] for r in ss]),
            ss_rss=med([r["peak_rss_time"] for r in ss]) / MB,
            ss_rss_self=med([r["peak_rss_self"] for r in ss]) / MB,
            threads=ss[0]["threads"], brick=ss[0]["brick_cells"],
            ss_tris_vary=len(set(r["triangles"] for r in ss)) > 1)
        row["ss_pps"] = row["particles"] / row["ss_total"]
        row["ss_tps"] = row["ss_tris"] / row["ss_total"]
    if vd:
        row.update(
            vdb_particles=vd[0]["particles"],
            vdb_total=med([r["seconds_total"] for r in vd]),
            vdb_wall=med([r["wall_time"] for r in vd]),
            vdb_read=med([r["seconds"]["read"] for r in vd]),
            vdb_rm=med([r["seconds"]["raster"] + r["seconds"]["mesh"] for r in vd]),
            vdb_raster=med([r["seconds"]["raster"] for r in vd]),
            vdb_mesh=med([r["seconds"]["mesh"] for r in vd]),
            vdb_tris=med([r["triangles"] for r in vd]),
            vdb_bpt=med([r["bytes"] / max(r["triangles"], 1) for r in vd]),
            vdb_rss=med([r["peak_rss_time"] for r in vd]) / MB)
    rows.append(row)

def table(title, cols, rows):
    print("\n" + title)
    head = [c[0] for c in cols]
    body = []
    for r in rows:
        line = []
        for _, key, fmt in cols:
            v = key(r) if callable(key) else r.get(key)
            line.append("-" if v is None else (fmt.format(v) if fmt else str(v)))
        body.append(line)
    w = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    print("  ".join(h.rjust(w[i]) if i else h.ljust(w[i]) for i, h in enumerate(head)))
    for b in body:
        print("  ".join(x.rjust(w[i]) if i else x.ljust(w[i]) for i, x in enumerate(b)))

g = lambda k: (lambda r: r.get(k))
table("surfstream (medians; seconds from --stats-json, RSS from /usr/bin/time -v)", [
    ("input", "input", None),
    ("particles", "particles", "{:,}"),
    ("total s", "ss_total", "{:.3f}"),
    ("read s", "ss_read", "{:.3f}"),
    ("field+MC s", "ss_fmc", "{:.3f}"),
    ("fMC cpu/thr s", "ss_fmc_cpu", "{:.3f}"),
    ("enc+write CPU s", "ss_enc", "{:.3f}"),
    ("write s", "ss_write", "{:.3f}"),
    ("triangles", lambda r: None if r.get("ss_tris") is None else int(r["ss_tris"]), "{:,}"),
    ("Mparticles/s", lambda r: r.get("ss_pps") and r["ss_pps"] / 1e6, "{:.3f}"),
    ("Mtriangles/s", lambda r: r.get("ss_tps") and r["ss_tps"] / 1e6, "{:.3f}"),
    ("bytes/tri", "ss_bpt", "{:.2f}"),
    ("peak RSS MB", "ss_rss", "{:.0f}"),
], rows)
table("OpenVDB peer (medians; points->PointDataGrid->rasterizeSmoothSpheres->volumeToMesh->PLY)", [
    ("input", "input", None),
    ("particles", "vdb_particles", "{:,}"),
    ("total s", "vdb_total", "{:.3f}"),
    ("read s", "vdb_read", "{:.3f}"),
    ("raster+mesh s", "vdb_rm", "{:.3f}"),
    ("(raster s", "vdb_raster", "{:.3f}"),
    ("mesh s)", "vdb_mesh", "{:.3f}"),
    ("triangles", lambda r: None if r.get("vdb_tris") is None else int(r["vdb_tris"]), "{:,}"),
    ("PLY bytes/tri", "vdb_bpt", "{:.2f}"),
    ("peak RSS MB", "vdb_rss", "{:.0f}"),
], rows)

def ratio(a, b):
    return lambda r: (r[b] / r[a]) if r.get(a) and r.get(b) else None
table("ratios (>1 = surfstream faster / smaller)", [
    ("input", "input", None),
    ("field+MC speedup vs OpenVDB raster+mesh", ratio("ss_fmc", "vdb_rm"), "{:.2f}x"),
    ("end-to-end speedup vs OpenVDB pipeline", ratio("ss_total", "vdb_total"), "{:.2f}x"),
    ("RSS ratio VDB/ss", ratio("ss_rss", "vdb_rss"), "{:.2f}x"),
    ("triangles ss/VDB", lambda r: (r["ss_tris"] / r["vdb_tris"]) if r.get("ss_tris") and r.get("vdb_tris") else None, "{:.4f}"),
], rows)

print("\nencode+chunk-write CPU (Draco encode and chunk file write, summed over threads; not part of field+MC):")
for r in rows:
    if r.get("ss_enc") is not None:
        print(f"  {r['input']}: encode_write_cpu {r['ss_enc']:.3f} s, serial emit (journal/manifest) {r['ss_write']:.3f} s")
print("\nnotes:")
print("  field+MC s = bin + bricks_wall * (gather+field+mesh)/(gather+field+mesh+encode+write),")
print("               i.e. binning plus the share of the brick pipeline's wall time spent on")
print("               gather/field/marching cubes (excludes read, Draco encode, chunk write).")
print("  fMC cpu/thr s = bin + (gather+field+mesh CPU)/threads: the same work if perfectly parallel (a lower bound).")
print("  write s = serial emit stage (journal + manifest records); enc+write CPU s = Draco encode + chunk file write, summed over threads.")
print("  OpenVDB raster+mesh s = createPointDataGrid + rasterizeSmoothSpheres + volumeToMesh (excludes read, PLY write).")
print("  total s = whole job inside the process (surfstream seconds_total; peer seconds.total).")
loads = [r["loadavg"] for r in recs if "loadavg" in r]
if loads:
    print(f"  1-min load average before each timed run: min {min(loads):.2f}, median {med(loads):.2f},"
          f" max {max(loads):.2f} on {os.cpu_count()} cores"
          + (" (above the core count: contended, noisy timings)" if med(loads) > os.cpu_count() else ""))
for r in rows:
    print(f"  {r['input']}: surfstream runs ok {r['n_ss']}, openvdb runs ok {r['n_vdb']}, failures {r['fail']}"
          + (f", threads {r['threads']}, brick {r['brick']}" if 'threads' in r else "")
          + (", WARNING: surfstream triangle count varies between runs" if r.get('ss_tris_vary') else "")
          + (f", WARNING: particle counts differ (ss {r['particles']} vs vdb {r['vdb_particles']})"
             if r.get('particles') is not None and r.get('vdb_particles') is not None and r['particles'] != r['vdb_particles'] else ""))
PY
