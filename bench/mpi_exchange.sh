#!/usr/bin/env bash
# mpi_exchange.sh — issue 22's MPI bench: 2 ranks × 1 thread (mpirun, particles exchanged,
# io/mpi/exchange.h) against 1 process × 2 threads on the same 2 cores, on a generated scene.
# Prints per run: wall s, CPU s (user + sys of all ranks), exchange s, peak RSS per rank
# against its --memory-limit, bytes exchanged; then the wall and CPU ratios of each interleaved
# pair (the machine is shared: A B, then B A, ...) and their medians; checks the caches are
# byte-identical.
#
#   bash bench/mpi_exchange.sh [--size 30M] [--pairs 2] [--build build/release]
#                              [--data-dir /tmp/surfstream_mpi] [--tmp /tmp]
#                              [--memory-limit 1G] [--radius 0.01] [--cpus 0,1]
#
# Input: gen_xyz (bench/gen_xyz.cpp), scene dambreak, raw float32 xyz (ranks read disjoint
# ranges of it). Both runs are pinned to --cpus with taskset (the 2-core comparison); both get
# the same --memory-limit per process (per rank for mpirun). As root set
# OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 (done here).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SIZE="30M"
PAIRS=2
BUILD="build/release"
DATA="/tmp/surfstream_mpi"
TMPBASE="/tmp"
LIMIT="1G"
RADIUS="0.01"
CPUS="0,1"
while [[ $# -gt 0 ]]; do
  case "$1" in
    --size) SIZE="$2"; shift 2 ;;
    --pairs) PAIRS="$2"; shift 2 ;;
    --build) BUILD="$2"; shift 2 ;;
    --data-dir) DATA="$2"; shift 2 ;;
    --tmp) TMPBASE="$2"; shift 2 ;;
    --memory-limit) LIMIT="$2"; shift 2 ;;
    --radius) RADIUS="$2"; shift 2 ;;
    --cpus) CPUS="$2"; shift 2 ;;
    -h|--help) awk 'NR>1 && !/^#/{exit} NR>1{sub(/^# ?/,"");print}' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "mpi_exchange.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
cd "$REPO"
BIN="$REPO/$BUILD/surfstream"
GEN="$REPO/$BUILD/gen_xyz"
[[ -x "$BIN" && -x "$GEN" ]] || { echo "mpi_exchange.sh: build $BUILD (surfstream, gen_xyz) first" >&2; exit 2; }
command -v mpirun >/dev/null || { echo "mpi_exchange.sh: mpirun not found (openmpi-bin)" >&2; exit 2; }
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
mkdir -p "$DATA"
IN="$DATA/dambreak_$SIZE.xyz"
[[ -s "$IN" ]] || "$GEN" "$IN" "$SIZE" --radius "$RADIUS"
cat "$IN" > /dev/null  # warm page cache: the read stage measures parsing
WORK="$(mktemp -d "$TMPBASE/surfstream_mpi_bench.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
ARGS="reconstruct $IN -r $RADIUS --quiet --memory-limit $LIMIT"

run_one() {  # run_one NAME: one process, 2 threads
  rm -rf "$WORK/$1"
  local t0=$(date +%s.%N)
  /usr/bin/time -f "%e %U %S" -o "$WORK/$1.time" taskset -c "$CPUS" "$BIN" $ARGS --threads 2 -o "$WORK/$1" --work-dir "$WORK" \
    --stats-json "$WORK/$1.json"
  echo "$(date +%s.%N) - $t0" | bc > "$WORK/$1.wall"
}
run_mpi() {  # run_mpi NAME: 2 ranks, 1 thread each
  rm -rf "$WORK/$1"
  local t0=$(date +%s.%N)
  /usr/bin/time -f "%e %U %S" -o "$WORK/$1.time" taskset -c "$CPUS" mpirun -n 2 --oversubscribe --bind-to none "$BIN" $ARGS --threads 1 \
    -o "$WORK/$1" --work-dir "$WORK" --stats-json "$WORK/$1.{rank}.json"
  echo "$(date +%s.%N) - $t0" | bc > "$WORK/$1.wall"
}

summary() {  # summary PAIRS: the figures of the pairs done so far
/usr/bin/python3 - "$WORK" "$1" "$LIMIT" <<'EOF'
import json, sys, statistics
work, pairs, limit = sys.argv[1], int(sys.argv[2]), sys.argv[3]
unit = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30}
lim = float(limit[:-1]) * unit[limit[-1]] if limit[-1] in unit else float(limit)
def load(p):
    return json.load(open(p))
def frame(s):
    return s["frames"][0]
def rss(s):
    for k in ("peak_rss_bytes", "max_rss_bytes"):
        if k in s: return s[k]
    return s.get("memory", {}).get("peak_rss_bytes", 0)
ratios, cpu_ratios = [], []
for p in range(1, pairs + 1):
    one = load(f"{work}/one_{p}.json")
    ranks = [load(f"{work}/mpi_{p}.{r}.json") for r in range(2)]
    w1 = float(open(f"{work}/one_{p}.wall").read())
    w2 = float(open(f"{work}/mpi_{p}.wall").read())
    f1 = frame(one)
    n = f1["particles"]
    print(f"pair {p}: {n} particles")
    print(f"  1 process x 2 threads: wall {w1:.1f} s, peak RSS {rss(one)/2**20:.0f} MiB (limit {lim/2**20:.0f})")
    sent = 0
    for r, s in enumerate(ranks):
        f = frame(s); x = f.get("exchange", {})
        sent += x.get("sent_bytes", 0)
        print(f"  rank {r} x 1 thread: exchange {x.get('seconds', 0):.1f} s ({x.get('rounds')} rounds), "
              f"read {x.get('read_particles')} held {x.get('held_particles')} particles, "
              f"sent {x.get('sent_bytes', 0)/2**20:.1f} MiB, owned {x.get('owned_bricks')}/{x.get('bricks')} bricks, "
              f"peak RSS {rss(s)/2**20:.0f} MiB (limit {lim/2**20:.0f})"
              + ("" if rss(s) <= lim else "  OVER LIMIT"))
    print(f"  2 ranks: wall {w2:.1f} s, bytes exchanged {sent/2**20:.1f} MiB ({sent/n:.2f} B/particle)")
    print(f"  ratio 2 ranks / 1 process: {w2 / w1:.3f}")
    try:
        c1, c2 = (sum(map(float, open(f"{work}/{k}_{p}.time").read().split()[1:3])) for k in ("one", "mpi"))
        print(f"  CPU s: 1 process {c1:.1f}, 2 ranks {c2:.1f}, ratio {c2 / c1:.3f}")
        cpu_ratios.append(c2 / c1)
    except (OSError, ValueError):
        pass
    print(f"  1 process: {2 * w1 / n * 1e6:.2f} core-us/particle")
    ratios.append(w2 / w1)
print(f"median ratio over {pairs} interleaved pairs: {statistics.median(ratios):.3f} (target <= 1.25)")
if cpu_ratios:
    print(f"median CPU ratio: {statistics.median(cpu_ratios):.3f}")
EOF
}

for p in $(seq 1 "$PAIRS"); do
  if (( p % 2 == 1 )); then run_one "one_$p"; run_mpi "mpi_$p"; else run_mpi "mpi_$p"; run_one "one_$p"; fi
  if [[ $p == 1 ]]; then
    if diff -rq "$WORK/one_1/frames" "$WORK/mpi_1/frames" >/dev/null &&
       cmp -s "$WORK/one_1/manifest.json" "$WORK/mpi_1/manifest.json"; then
      echo "identical: chunks and manifest.json of 2 ranks == 1 process"
    else
      echo "DIFFERENT: 2 ranks != 1 process"
    fi
  fi
  rm -rf "$WORK/one_$p" "$WORK/mpi_$p"
  summary "$p"
done

