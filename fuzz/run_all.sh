#!/usr/bin/env bash
# fuzz/run_all.sh — runs every libFuzzer target (built by fuzz/build.sh, which this calls).
#   fuzz/run_all.sh [SECONDS]   fuzz each target for SECONDS (default 60); new inputs go to
#                               build/fuzz/work/<target>/ (fuzz/corpus/<target>/ is only read)
#   fuzz/run_all.sh --minutes M  the same, M minutes per target
#   FUZZ_TARGETS="ply csv" fuzz/run_all.sh 600   only those targets
#   fuzz/run_all.sh --quick     the test-suite mode: -seed=1 -runs=2000 per target
# Prints one line per target (executions, crashes, time) and exits 1 when any target crashed
# (sanitizer report, abort, timeout or out-of-memory); the reproducer lands in
# build/fuzz/artifacts/<target>/ and its log in build/fuzz/logs/<target>.log.
# vdb_points and hdf5 parse each input in a forked child (fuzz/forked_parse.h): their lines also
# give the crashes inside the uninstrumented library (OpenVDB, libhdf5), which are reported and
# saved as build/fuzz/artifacts/<target>/<lib>-crash-<xxh64> (+ .log) but do not fail the run;
# crashes in our code do. --quick also checks that harness: a forced crash inside the library must
# be counted and not fail, a forced crash in our code must fail.
set -uo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="$ROOT/build/fuzz"
TARGETS=(ply xyz bgeo vtk_legacy vtk_xml vtk_collection numpy hdf5 csv manifest cache_state chunk_load chunk_decode draco_header vdb_points)
# FUZZ_TARGETS="ply csv" limits a run to some targets (long runs can be split across sessions).
[ -n "${FUZZ_TARGETS:-}" ] && read -r -a TARGETS <<<"$FUZZ_TARGETS"

mode_args=()
if [ "${1:-}" = "--quick" ]; then
  mode_args=(-seed=1 -runs=2000)
  label="2000 runs"
else
  if [ "${1:-}" = "--minutes" ]; then
    [[ "${2:-}" =~ ^[0-9]+$ ]] || { echo "usage: fuzz/run_all.sh --minutes M" >&2; exit 2; }
    secs=$(( $2 * 60 ))
  else
    secs="${1:-60}"
  fi
  mode_args=(-max_total_time="$secs")
  label="${secs}s"
fi

"$ROOT/fuzz/build.sh" >"$OUT.build.log" 2>&1 || { cat "$OUT.build.log" >&2; echo "fuzz: build failed" >&2; exit 1; }
export ASAN_OPTIONS="${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"

# The targets parsing in a forked child: the library's name in their summary line, and the prefix
# of the inputs they save.
forked_lib() { case "$1" in vdb_points) echo OpenVDB ;; hdf5) echo libhdf5 ;; esac; }
forked_prefix() { case "$1" in vdb_points) echo openvdb-crash- ;; hdf5) echo hdf5-crash- ;; esac; }

failed=0
for t in "${TARGETS[@]}"; do
  work="$OUT/work/$t" art="$OUT/artifacts/$t" log="$OUT/logs/$t.log"
  mkdir -p "$art" "$(dirname "$log")"
  if [ "${1:-}" = "--quick" ]; then
    rm -rf "$work.quick" && mkdir -p "$work.quick" && work="$work.quick"  # fresh: reproducible
  else
    mkdir -p "$work"
  fi
  start=$(date +%s)
  timeout=10
  [ "$t" = vdb_points ] && timeout=30  # it waits up to 8 s for its child, then re-runs the input
  extra=()
  # vdb_points forks a child for every input that passes our container checks (a few per second on
  # 2 loaded cores): its quick run caps inputs at 2 KB, so the 2000 runs explore our checks, and the
  # seeds are parsed in full (child + in process) by the harness checks below.
  [ "$t" = vdb_points ] && [ "${1:-}" = "--quick" ] && extra=(-max_len=2048)
  "$OUT/fuzz_$t" "${mode_args[@]}" "${extra[@]}" -timeout=$timeout -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$art/" "$work" "$ROOT/fuzz/corpus/$t" >"$log" 2>&1
  rc=$?
  secs_used=$(( $(date +%s) - start ))
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  [ -n "$runs" ] || runs=$(grep -o 'Done [0-9]* runs' "$log" | grep -o '[0-9]*' | tail -1)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*')
  vdb=""
  lib=$(forked_lib "$t")
  if [ -n "$lib" ]; then
    line=$(grep -o "$lib crashes: [0-9]* inputs, [0-9]* distinct" "$log" | tail -1)
    vdb=", ${line:-$lib crashes: ?} (inside $lib; see build/fuzz/artifacts/$t/$(forked_prefix "$t")*)"
  fi
  if [ $rc -eq 0 ]; then
    echo "fuzz_$t: ${runs:-?} executions, 0 crashes${vdb:+ in our code}${vdb}, cov ${cov:-?}, ${secs_used}s ($label)"
  else
    failed=1
    what=$(grep -v "^fuzz_$t: ${lib:-none} crash" "$log" |
           grep -m1 -oE 'ERROR: (AddressSanitizer|LeakSanitizer|libFuzzer): [a-zA-Z -]+|runtime error: .*|deadly signal|out-of-memory|timeout' | head -1)
    file=$(grep -oE "Test unit written to [^ ]+" "$log" | tail -1 | sed 's/Test unit written to //')
    echo "fuzz_$t: CRASH after ${runs:-?} executions (${what:-exit $rc}) input ${file:-?} log $log"
  fi
done

# The forked harness itself (quick mode): every seed parses in the child and in process, and forced
# crashes on the seed corpus's valid files are told apart (inside the library: counted; ours: fail).
selftest() {  # target, seed glob of valid files
  local t=$1 lib prefix st n rc
  lib=$(forked_lib "$t") prefix=$(forked_prefix "$t")
  st="$OUT/artifacts/$t.selftest" && rm -rf "$st" && mkdir -p "$st"
  local seeds=($2)
  "$OUT/fuzz_$t" -artifact_prefix="$st/" "$ROOT"/fuzz/corpus/"$t"/* >"$OUT/logs/$t.seeds.log" 2>&1
  rc=$?
  if [ $rc -ne 0 ] || ! grep -q "$lib crashes: 0 inputs" "$OUT/logs/$t.seeds.log"; then
    failed=1
    echo "fuzz_$t seeds: FAILED (exit $rc; log $OUT/logs/$t.seeds.log)"
  else
    echo "fuzz_$t seeds: every seed parsed (child and in process), no crash"
  fi
  SURFSTREAM_FUZZ_SELFTEST=library "$OUT/fuzz_$t" -artifact_prefix="$st/" "${seeds[@]}" \
    >"$OUT/logs/$t.selftest_library.log" 2>&1
  rc=$?
  n=$(grep -o "$lib crashes: [0-9]*" "$OUT/logs/$t.selftest_library.log" | grep -o '[0-9]*$' | tail -1)
  if [ $rc -ne 0 ] || [ "${n:-0}" -lt "${#seeds[@]}" ] || ! ls "$st"/"$prefix"* >/dev/null 2>&1; then
    failed=1
    echo "fuzz_$t selftest: a forced crash inside $lib was not reported as one (exit $rc, ${n:-?} of ${#seeds[@]} counted; log $OUT/logs/$t.selftest_library.log)"
  else
    echo "fuzz_$t selftest: forced $lib crashes counted (${n} of ${#seeds[@]}), run not failed"
  fi
  SURFSTREAM_FUZZ_SELFTEST=ours "$OUT/fuzz_$t" -artifact_prefix="$st/" "${seeds[0]}" \
    >"$OUT/logs/$t.selftest_ours.log" 2>&1
  rc=$?
  if [ $rc -eq 0 ] || ! grep -q 'deadly signal' "$OUT/logs/$t.selftest_ours.log"; then
    failed=1
    echo "fuzz_$t selftest: a forced crash in our code did not fail the target (exit $rc; log $OUT/logs/$t.selftest_ours.log)"
  else
    echo "fuzz_$t selftest: a forced crash in our code fails the target (exit $rc)"
  fi
}
if [ "${1:-}" = "--quick" ]; then
  [[ " ${TARGETS[*]} " == *" vdb_points "* ]] && selftest vdb_points "$ROOT/fuzz/corpus/vdb_points/points_*.vdb"
  [[ " ${TARGETS[*]} " == *" hdf5 "* ]] && selftest hdf5 "$ROOT/fuzz/corpus/hdf5/*"
fi
exit $failed
