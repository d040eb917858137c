#!/usr/bin/env bash
# bench_ooc.sh — out-of-core scaling of `surfstream reconstruct` under a fixed --memory-limit:
# peak RSS must stay under the limit and flat with the particle count, and time must stay linear.
# Also checks that the out-of-core result is bit-identical to the in-core one.
#
#   bash bench/bench_ooc.sh [--sizes "10M 30M 100M"] [--runs 1] [--build build/release]
#                           [--data-dir /tmp/surfstream_ooc] [--tmp /tmp] [--memory-limit 1G]
#                           [--radius 0.01] [--threads N] [--equality-size 10M] [--no-equality]
#
#   --sizes "A B .."   particle counts (K/M/G = powers of 1000) of the generated inputs
#   --runs N           runs per size (medians are reported; default 1)
#   --build DIR        build dir holding `surfstream` and `gen_xyz` (default build/release,
#                      falling back to build/bench)
#   --data-dir DIR     where the generated .xyz inputs are cached (default /tmp/surfstream_ooc;
#                      100M particles = 1.2 GB). Inputs already there are reused.
#   --tmp DIR          where caches and spill files go (default /tmp; deleted at the end)
#   --memory-limit S   the limit under test (default 1G)
#   --radius R         particle radius (default 0.01)
#   --threads N        pass --threads N (default: all cores)
#   --equality-size S  input of the in-core vs out-of-core equality check (default 10M)
#   --no-equality      skip the equality check
#
# Inputs: `gen_xyz` (bench/gen_xyz.cpp) streams scene "dambreak" (jitter 0.3 r) as raw float32
# xyz. Each input is read once with `cat` before its runs so the page cache is warm (the read
# stage then measures parsing, not the disk).
#
# Per size: particles, peak RSS (getrusage from --stats-json and /usr/bin/time -v), the memory
# planner's budget high water, binning rate = particles / (read + bin s), reconstruction rate =
# particles / bricks_wall s, total s, spill bytes/particle, flushes, max bricks in flight vs
# allowed. Checks: RSS <= limit at every size; RSS growth smallest -> largest size <= 10%;
# time/particle at the largest size within 15% of the smallest.
# Equality: the equality-size input is reconstructed in-core (no --memory-limit: the default is
# half of RAM) and with --memory-limit; the manifests' per-chunk (brick, xxh64) lists must match.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SIZES="10M 30M 100M"
RUNS=1
BUILD="build/release"
DATA="/tmp/surfstream_ooc"
TMPBASE="/tmp"
LIMIT="1G"
RADIUS="0.01"
THREADS=""
EQ_SIZE="10M"
EQUALITY=1
while [[ $# -gt 0 ]]; do
  case "$1" in
    --sizes) SIZES="$2"; shift 2 ;;
    --runs) RUNS="$2"; shift 2 ;;
    --build) BUILD="$2"; shift 2 ;;
    --data-dir) DATA="$2"; shift 2 ;;
    --tmp) TMPBASE="$2"; shift 2 ;;
    --memory-limit) LIMIT="$2"; shift 2 ;;
    --radius) RADIUS="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --equality-size) EQ_SIZE="$2"; shift 2 ;;
    --no-equality) EQUALITY=0; shift ;;
    -h|--help) awk 'NR>1 && !/^#/{exit} NR>1{sub(/^# ?/,"");print}' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "bench_ooc.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done

BUILD_DIR="$BUILD"; [[ "$BUILD_DIR" = /* ]] || BUILD_DIR="$REPO/$BUILD_DIR"
if [[ ! -x "$BUILD_DIR/surfstream" || ! -x "$BUILD_DIR/gen_xyz" ]]; then
  if [[ -x "$REPO/build/bench/surfstream" && -x "$REPO/build/bench/gen_xyz" ]]; then
    echo "note: $BUILD_DIR lacks surfstream/gen_xyz; using $REPO/build/bench" >&2
    BUILD_DIR="$REPO/build/bench"
  else
    echo "bench_ooc.sh: need $BUILD_DIR/surfstream and $BUILD_DIR/gen_xyz" >&2
    echo "  build: ninja -C $BUILD_DIR surfstream gen_xyz" >&2
    exit 2
  fi
fi
SURFSTREAM="$BUILD_DIR/surfstream"
GEN="$BUILD_DIR/gen_xyz"
if [[ ! -x /usr/bin/time ]]; then
  echo "installing GNU time (/usr/bin/time missing)" >&2
  if [[ $(id -u) -eq 0 ]]; then apt-get install -y -qq time >&2; else sudo apt-get install -y -qq time >&2; fi
fi
command -v python3 >/dev/null || { echo "bench_ooc.sh: python3 is required" >&2; exit 2; }
[[ "$RUNS" =~ ^[1-9][0-9]*$ ]] || { echo "bench_ooc.sh: --runs must be a positive integer" >&2; exit 2; }

mkdir -p "$DATA"
WORK="$(mktemp -d "$TMPBASE/surfstream_ooc_run.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
RESULTS="$WORK/results.jsonl"
: > "$RESULTS"
thread_args=()
[[ -n "$THREADS" ]] && thread_args=(--threads "$THREADS")

# Input for a size label: generated once (gen_xyz writes NAME.tmp and renames when complete).
input_for() {
  local size="$1" f="$DATA/dambreak_r${RADIUS}_${1}.xyz"
  if [[ ! -s "$f" ]]; then
    echo "generating $f ($size particles requested) ..." >&2
    local t0=$SECONDS
    "$GEN" "$f" "$size" --radius "$RADIUS" >&2
    echo "  generated in $((SECONDS - t0)) s" >&2
  fi
  echo "$f"
}

# One timed reconstruction. Args: label size input mode(ooc|incore) run outdir
run_one() {
  local label="$1" size="$2" input="$3" mode="$4" run="$5" out="$6"
  local stats="$WORK/stats.json" timef="$WORK/time.txt" spill="$WORK/spill"
  rm -rf "$out" "$stats" "$spill"
  mkdir -p "$spill"
  local limit_args=()
  [[ "$mode" == ooc ]] && limit_args=(--memory-limit "$LIMIT")
  local load_before load_after ok=1
  load_before="$(cut -d' ' -f1-3 /proc/loadavg)"
  if ! /usr/bin/time -v -o "$timef" "$SURFSTREAM" reconstruct "$input" -o "$out" -r "$RADIUS" \
       "${limit_args[@]}" --quiet --overwrite --stats-json "$stats" --work-dir "$spill" \
       "${thread_args[@]}" > "$WORK/stdout.txt" 2> "$WORK/stderr.txt"; then
    ok=0
    echo "FAIL surfstream $mode on $input (run $run):" >&2
    tail -5 "$WORK/stderr.txt" >&2
  fi
  load_after="$(cut -d' ' -f1-3 /proc/loadavg)"
  python3 - "$RESULTS" "$label" "$size" "$mode" "$run" "$ok" "$stats" "$timef" \
            "$load_before" "$load_after" "$input" <<'PY'
import json, os, re, sys
res, label, size, mode, run, ok, stats, timef, lb, la, inp = sys.argv[1:]
rec = {"label": label, "size": size, "mode": mode, "run": int(run), "ok": ok == "1",
       "load_before": lb, "load_after": la, "input_bytes": os.path.getsize(inp)}
t = open(timef).read() if os.path.exists(timef) else ""
m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", t)
if m:
    rec["rss_time"] = int(m.group(1)) * 1024
m = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", t)
if m:
    secs = 0.0
    for part in m.group(1).split(":"):
        secs = secs * 60 + float(part)
    rec["wall"] = secs
for key, pat in (("user_s", r"User time \(seconds\): ([0-9.]+)"),
                 ("sys_s", r"System time \(seconds\): ([0-9.]+)")):
    m = re.search(pat, t)
    if m:
        rec[key] = float(m.group(1))
m = re.search(r"Exit status: (\d+)", t)
if m:
    rec["exit_status"] = int(m.group(1))
m = re.search(r"Command terminated by signal (\d+)", t)
if m:
    rec["signal"] = int(m.group(1))
if rec["ok"]:
    s = json.load(open(stats))
    sec, mem, spill = {}, {}, {}
    for fr in s["frames"]:
        for k, v in fr["seconds"].items():
            sec[k] = sec.get(k, 0.0) + v
        for k, v in fr["memory"].items():   # per-frame maxima (one frame here)
            mem[k] = max(mem.get(k, 0), v)
        for k in ("flushes", "raw_bytes", "spilled_bytes"):
            spill[k] = spill.get(k, 0) + fr["spill"][k]
    rec.update(particles=s["particles"], triangles=s["triangles"], chunks=s["chunks"],
               bytes=s["bytes"], threads=s["threads"], brick_cells=s["brick_cells"],
               total=s["seconds_total"], rss_self=s["peak_rss_bytes"], seconds=sec, memory=mem,
               spill=spill,
               max_in_flight=max(fr["max_bricks_in_flight"] for fr in s["frames"]))
with open(res, "a") as f:
    f.write(json.dumps(rec) + "\n")
PY
}

echo "surfstream: $SURFSTREAM"
echo "sizes: $SIZES; runs: $RUNS; --memory-limit $LIMIT; r = $RADIUS; threads: ${THREADS:-all ($(nproc) cores)}"
echo "data: $DATA; caches and spill files under $WORK"
echo "load average at start: $(cut -d' ' -f1-3 /proc/loadavg)"

EQ_KEPT=""
VERIFY_LINES=""
for size in $SIZES; do
  input="$(input_for "$size")"
  t0=$SECONDS
  cat "$input" > /dev/null   # warm the page cache
  echo "  $size: $(basename "$input") $(stat -c %s "$input") bytes, page cache warmed in $((SECONDS - t0)) s" >&2
  for ((run = 1; run <= RUNS; ++run)); do
    t0=$SECONDS
    run_one "$size" "$size" "$input" ooc "$run" "$WORK/out"
    echo "  done: $size run $run/$RUNS (${SECONDS}s elapsed in script, this run $((SECONDS - t0)) s," \
         "load $(cut -d' ' -f1-3 /proc/loadavg))" >&2
    # `surfstream verify` on the first run's cache of every size (checksums, decode, counts,
    # seams): the result is printed after the table.
    if [[ $run -eq 1 && -f "$WORK/out/manifest.json" ]]; then
      t0=$SECONDS
      if "$SURFSTREAM" verify "$WORK/out" > "$WORK/verify.txt" 2>&1; then v="passed"; else v="FAILED"; fi
      VERIFY_LINES+="verify $size: $v in $((SECONDS - t0)) s: $(tail -1 "$WORK/verify.txt")"$'\n'
    fi
    # Keep the first limited manifest of the equality input for the equality check.
    if [[ $EQUALITY -eq 1 && "$size" == "$EQ_SIZE" && -z "$EQ_KEPT" && -f "$WORK/out/manifest.json" ]]; then
      cp "$WORK/out/manifest.json" "$WORK/manifest_ooc.json"
      EQ_KEPT=1
    fi
    rm -rf "$WORK/out"
  done
done

python3 - "$RESULTS" "$LIMIT" <<'PY'
import json, os, re, statistics, sys
recs = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
recs = [r for r in recs if r["mode"] == "ooc"]
def parse_size(t):
    m = re.fullmatch(r"([0-9.]+)([kKmMgGtT]?)[bB]?", t.strip())
    mul = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}[m.group(2).lower()]
    return int(float(m.group(1)) * mul)
limit = parse_size(sys.argv[2])
med = statistics.median
labels = []
for r in recs:
    if r["label"] not in labels:
        labels.append(r["label"])
MB = 2.0 ** 20
rows, agg = [], {}
for lab in labels:
    ok = [r for r in recs if r["label"] == lab and r["ok"]]
    nf = sum(1 for r in recs if r["label"] == lab and not r["ok"])
    if not ok:
        rows.append([lab] + ["-"] * 16 + [str(nf)])
        continue
    p = ok[0]["particles"]
    a = {
        "particles": p,
        "rss_self": med([r["rss_self"] for r in ok]),
        "rss_time": med([r["rss_time"] for r in ok]),
        "rss_max": max(max(r["rss_self"], r["rss_time"]) for r in ok),
        "budget": med([r["memory"]["budget_high_water_bytes"] for r in ok]),
        "bin_pps": med([p / (r["seconds"]["read"] + r["seconds"]["bin"]) for r in ok]),
        "rec_pps": med([p / r["seconds"]["bricks_wall"] for r in ok]),
        "read": med([r["seconds"]["read"] for r in ok]),
        "bin": med([r["seconds"]["bin"] for r in ok]),
        "plan": med([r["seconds"]["plan"] for r in ok]),
        "bw": med([r["seconds"]["bricks_wall"] for r in ok]),
        "total": med([r["total"] for r in ok]),
        "wall": med([r["wall"] for r in ok]),
        "cpu": med([r.get("user_s", 0.0) + r.get("sys_s", 0.0) for r in ok]),
        "bpp": med([r["spill"]["spilled_bytes"] / p for r in ok]),
        "flushes": med([r["spill"]["flushes"] for r in ok]),
        "inflight": max(r["max_in_flight"] for r in ok),
        "allowed": ok[0]["memory"]["bricks_in_flight_allowed"],
        "tris": sorted({r["triangles"] for r in ok}),
        "loads": [r["load_before"] + " -> " + r["load_after"] for r in ok],
    }
    agg[lab] = a
    rows.append([lab, f"{p:,}", f"{a['rss_self'] / MB:.0f}", f"{a['rss_time'] / MB:.0f}",
                 f"{a['budget'] / MB:.0f}", f"{a['bin_pps'] / 1e6:.2f}", f"{a['rec_pps'] / 1e6:.3f}",
                 f"{a['read']:.2f}", f"{a['bin']:.2f}", f"{a['plan']:.2f}", f"{a['bw']:.2f}",
                 f"{a['total']:.2f}", f"{a['cpu']:.1f}", f"{a['bpp']:.2f}", f"{a['flushes']:.0f}",
                 f"{a['inflight']}/{a['allowed']}", ",".join(f"{t:,}" for t in a["tris"]), str(nf)])
hdr = ["size", "particles", "RSS MB (stats)", "RSS MB (time -v)", "budget hw MB", "bin Mp/s",
       "recon Mp/s", "read s", "bin s", "plan s", "bricks_wall s", "total s", "cpu s", "spill B/particle",
       "flushes", "in flight/allowed", "triangles", "fails"]
w = [max(len(h), *(len(x[i]) for x in rows)) for i, h in enumerate(hdr)]
print(f"\nout-of-core scaling, --memory-limit {sys.argv[2]} ({limit / MB:.0f} MB); medians over runs")
print("  ".join(h.rjust(w[i]) for i, h in enumerate(hdr)))
for x in rows:
    print("  ".join(v.rjust(w[i]) for i, v in enumerate(x)))
print("load average (1/5/15 min) before -> after each run:")
for lab, a in agg.items():
    print(f"  {lab}: " + "; ".join(a["loads"]))
print("columns: bin Mp/s = particles / (read + bin s); recon Mp/s = particles / bricks_wall s;")
print("  cpu s = user + sys CPU seconds of the process (/usr/bin/time -v): less sensitive to machine load;")
print("  budget hw = the planner's budget_high_water_bytes; spill B/particle = spilled_bytes / particles;")
print("  in flight/allowed = max_bricks_in_flight / bricks_in_flight_allowed.")

print("\nchecks:")
fails = 0
def check(ok, text):
    global fails
    fails += 0 if ok else 1
    print(("  PASS " if ok else "  FAIL ") + text)
for lab, a in agg.items():
    check(a["rss_max"] <= limit, f"{lab}: peak RSS {a['rss_max'] / MB:.0f} MB <= limit {limit / MB:.0f} MB"
          f" (max over runs of stats and time -v)")
    check(a["inflight"] <= a["allowed"], f"{lab}: bricks in flight {a['inflight']} <= allowed {a['allowed']}")
missing = [lab for lab in labels if lab not in agg]
for lab in missing:
    check(False, f"{lab}: no successful run")
if len(agg) >= 2:
    small, large = list(agg)[0], list(agg)[-1]
    s, l = agg[small], agg[large]
    growth = l["rss_time"] / s["rss_time"] - 1
    check(growth <= 0.10, f"RSS growth {small} -> {large}: {growth * 100:+.1f}% (<= 10%;"
          f" {s['rss_time'] / MB:.0f} -> {l['rss_time'] / MB:.0f} MB, time -v)")
    nospill = [lab for lab, x in agg.items() if x["flushes"] == 0]
    if nospill:
        print(f"    note: no spill at {', '.join(nospill)} (every bin resident, below the buffer budget);"
              " RSS growth from there to a spilling size is the budget filling up, not a leak")
    tpp_s = s["total"] / s["particles"]
    tpp_l = l["total"] / l["particles"]
    ratio = tpp_l / tpp_s
    check(abs(ratio - 1) <= 0.15, f"time/particle {large} vs {small}: {ratio:.3f}x (within 15%;"
          f" {tpp_s * 1e9:.1f} -> {tpp_l * 1e9:.1f} ns/particle, seconds_total)")
    if s["cpu"] > 0 and l["cpu"] > 0:
        cr = (l["cpu"] / l["particles"]) / (s["cpu"] / s["particles"])
        check(abs(cr - 1) <= 0.15, f"CPU time/particle {large} vs {small}: {cr:.3f}x (within 15%;"
              f" user+sys, less load-sensitive than seconds_total)")
    for lab, a in agg.items():
        print(f"    {lab}: {a['cpu'] / a['particles'] * 1e9:.1f} ns/particle cpu, "
              f"{a['total'] / a['particles'] * 1e9:.1f} ns/particle total, "
              f"{(a['read'] + a['bin']) / a['particles'] * 1e9:.1f} read+bin, "
              f"{a['plan'] / a['particles'] * 1e9:.1f} plan, {a['bw'] / a['particles'] * 1e9:.1f} bricks_wall")
else:
    print("  (RSS growth and linearity need at least two sizes)")
print(f"checks failed: {fails}")
PY

if [[ $EQUALITY -eq 1 ]]; then
  input="$(input_for "$EQ_SIZE")"
  cat "$input" > /dev/null
  echo ""
  echo "equality check on $EQ_SIZE ($(basename "$input")): in-core (default limit) vs --memory-limit $LIMIT"
  run_one "eq-incore" "$EQ_SIZE" "$input" incore 1 "$WORK/out_incore"
  if [[ -z "$EQ_KEPT" ]]; then
    run_one "eq-ooc" "$EQ_SIZE" "$input" ooc 1 "$WORK/out_ooc"
    [[ -f "$WORK/out_ooc/manifest.json" ]] && cp "$WORK/out_ooc/manifest.json" "$WORK/manifest_ooc.json"
    rm -rf "$WORK/out_ooc"
    echo "  (limited run made now)"
  else
    echo "  (limited run: the first $EQ_SIZE run of the table above)"
  fi
  python3 - "$WORK/out_incore/manifest.json" "$WORK/manifest_ooc.json" "$RESULTS" <<'PY'
import json, os, sys
a_path, b_path, res = sys.argv[1:]
recs = [json.loads(l) for l in open(res) if l.strip()]
inc = [r for r in recs if r["label"] == "eq-incore"]
if inc and inc[-1]["ok"]:
    r = inc[-1]
    print(f"  in-core run: limit {r['memory']['limit_bytes'] / 2**20:.0f} MB, flushes {r['spill']['flushes']},"
          f" spilled {r['spill']['spilled_bytes']:,} B, peak RSS {r['rss_time'] / 2**20:.0f} MB,"
          f" total {r['total']:.2f} s, load {r['load_before']} -> {r['load_after']}")
if not (os.path.exists(a_path) and os.path.exists(b_path)):
    print("  DIFFERENT (a manifest is missing: " +
          ", ".join(p for p in (a_path, b_path) if not os.path.exists(p)) + ")")
    sys.exit(0)
def chunks(path):
    m = json.load(open(path))
    out = {}
    for f in m["frames"]:
        out[f["index"]] = ([(tuple(c["brick"]), c["xxh64"]) for c in f["chunks"]],
                           sorted(tuple(b) for b in f["empty_bricks"]))
    return out
A, B = chunks(a_path), chunks(b_path)
diffs = []
if sorted(A) != sorted(B):
    diffs.append(f"frame sets differ: {sorted(A)} vs {sorted(B)}")
n = 0
for idx in sorted(set(A) & set(B)):
    (ca, ea), (cb, eb) = A[idx], B[idx]
    n += len(ca)
    if ca != cb:
        da, db = dict(ca), dict(cb)
        only_a = len(set(da) - set(db)); only_b = len(set(db) - set(da))
        hashdiff = sum(1 for k in set(da) & set(db) if da[k] != db[k])
        diffs.append(f"frame {idx}: chunks {len(ca)} vs {len(cb)}, only in-core {only_a}, "
                     f"only limited {only_b}, different xxh64 {hashdiff}")
    if ea != eb:
        diffs.append(f"frame {idx}: empty bricks {len(ea)} vs {len(eb)}")
print(f"  chunks compared: {n} (in-core) vs {sum(len(v[0]) for v in B.values())} (limited)")
if diffs:
    print("  DIFFERENT")
    for d in diffs:
        print("    " + d)
else:
    print("  IDENTICAL (every chunk's brick and xxh64, and the empty-brick lists, match)")
PY
  rm -rf "$WORK/out_incore"
fi
printf '%s' "$VERIFY_LINES"
echo "load average at end: $(cut -d' ' -f1-3 /proc/loadavg)"
