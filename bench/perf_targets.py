#!/usr/bin/env python3
"""perf_targets.py — issue #25's speed targets in one interleaved run: `surfstream reconstruct
--method sph -l 2 -c 0.5 --iso 0.6` (splashsurf's settings), `surfstream reconstruct` with
zb05 (-c 0.5 --kernel-radius 4) and the OpenVDB pipeline (bench/openvdb_peer, the same zb05
surface) on the shared dam break 036 and drop 016; per round the three tools run back to
back, medians over --runs rounds. Prints wall-time ratios to OpenVDB (the targets' measure),
the same ratios in process CPU time (user + sys of the child: robust on a loaded machine),
bytes per triangle and PASS/FAIL per target. With --baseline DIR, that build's sph and zb05
run in the same rounds too (before/after ratios from one interleaved run; targets are judged
on --build only). Driven by bench/perf_targets.sh."""
import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MB = 1024.0 * 1024.0

# Targets (issue #25): surfstream / openvdb_peer wall time, same run.
FRAMES = [
    {"name": "dambreak/frame_036", "path": "sph/dambreak/frame_036.bgeo", "r": 0.009,
     "sph": 0.42, "zb05": 0.33},
    {"name": "drop/frame_016", "path": "sph/drop/frame_016.bgeo", "r": 0.0052,
     "sph": 0.29, "zb05": 0.33},
]
MAX_BYTES_PER_TRIANGLE = 1.0


def run(cmd):
    """Runs cmd; returns (CompletedProcess, child CPU seconds user + sys, wall seconds)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return p, cpu, wall


def loadavg():
    with open("/proc/loadavg") as f:
        return float(f.read().split()[0])


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    data = os.environ.get("SURFSTREAM_DATA_DIR", os.path.join(REPO, "..", "shared", "data"))
    for flag, kw in (("--runs", {"type": int, "default": 3}), ("--build", {"default": "build/release"}),
                     ("--threads", {"type": int, "default": 0}), ("--tmp", {"default": "/tmp"}),
                     ("--data-dir", {"default": data}),
                     ("--frames", {"default": "", "help": "comma-separated subset of frame names"}),
                     ("--baseline", {"default": "", "help": "a second build dir run interleaved"}),
                     ("--json", {"help": "write the raw per-run records here"})):
        ap.add_argument(flag, **kw)
    a = ap.parse_args()
    build = a.build if os.path.isabs(a.build) else os.path.join(REPO, a.build)
    ss, peer = (os.path.join(build, b) for b in ("surfstream", "openvdb_peer"))
    base = ""
    if a.baseline:
        bdir = a.baseline if os.path.isabs(a.baseline) else os.path.join(REPO, a.baseline)
        base = os.path.join(bdir, "surfstream")
    for b in (ss, peer) + ((base,) if base else ()):
        if not os.access(b, os.X_OK):
            sys.exit(f"perf_targets: need {b} (ninja -C {build} surfstream openvdb_peer)")
    thr = ["--threads", str(a.threads)] if a.threads else []
    work = tempfile.mkdtemp(prefix="surfstream_perf.", dir=a.tmp)
    records, loads, lines, fails = [], [], [], 0
    t_start = time.time()
    try:
        for fr in FRAMES:
            if a.frames and fr["name"] not in a.frames.split(","):
                continue
            path = os.path.join(a.data_dir, fr["path"])
            if not os.path.isfile(path):
                print(f"SKIP {path} (not found)")
                continue
            r = str(fr["r"])
            out, stats, ply = (os.path.join(work, x) for x in ("out", "s.json", "peer.ply"))
            tools = {
                "sph": [ss, "reconstruct", path, "-o", out, "-r", r, "--method", "sph", "-l", "2",
                        "-c", "0.5", "--iso", "0.6", "--overwrite", "--quiet",
                        "--stats-json", stats] + thr,
                "zb05": [ss, "reconstruct", path, "-o", out, "-r", r, "--cell-size", "0.5",
                         "--kernel-radius", "4", "--overwrite", "--quiet",
                         "--stats-json", stats] + thr,
                "openvdb": [peer, path, "--particle-radius", r, "--cell-size", "0.5",
                            "--kernel-radius", "4", "-o", ply] + thr,
            }
            if base:
                tools["sph@base"] = [base] + tools["sph"][1:]
                tools["zb05@base"] = [base] + tools["zb05"][1:]
            for rnd in range(a.runs):
                for tool, cmd in tools.items():
                    shutil.rmtree(out, ignore_errors=True)
                    loads.append(loadavg())
                    p, cpu, wall = run(cmd)
                    if p.returncode != 0:
                        sys.exit(f"perf_targets: {tool} failed on {path}: {p.stderr.strip()[-400:]}")
                    rec = {"frame": fr["name"], "tool": tool, "round": rnd, "cpu": cpu, "wall": wall}
                    if tool == "openvdb":
                        pj = json.loads(p.stdout.strip().splitlines()[-1])
                        rec.update(total=pj["seconds"]["total"], triangles=pj["triangles"])
                    else:
                        s = json.load(open(stats))
                        rec.update(total=s["seconds_total"], triangles=s["triangles"],
                                   bytes_per_triangle=s["bytes_per_triangle"])
                    records.append(rec)
                    print(f"  {fr['name']} round {rnd + 1}/{a.runs} {tool}: {rec['total']:.2f} s "
                          f"(cpu {cpu:.2f} s)", file=sys.stderr)
                    if os.path.exists(ply):
                        os.remove(ply)
            med = statistics.median
            pick = lambda tool, k: med([x[k] for x in records if x["frame"] == fr["name"] and x["tool"] == tool])
            v_tot, v_cpu = pick("openvdb", "total"), pick("openvdb", "cpu")
            lines.append(f"{fr['name']}: openvdb_peer {v_tot:.2f} s (cpu {v_cpu:.2f} s), "
                         f"{int(pick('openvdb', 'triangles')):,} triangles")
            for tool in ("sph", "zb05") + (("sph@base", "zb05@base") if base else ()):
                tot, cpu, bpt = pick(tool, "total"), pick(tool, "cpu"), pick(tool, "bytes_per_triangle")
                ratio, target = tot / v_tot, fr[tool.split("@")[0]]
                ok = ratio <= target
                bok = bpt <= MAX_BYTES_PER_TRIANGLE
                if "@" not in tool:
                    fails += (not ok) + (tool == "sph" and not bok)
                lines.append(
                    f"  {tool:9s} {tot:6.2f} s (cpu {cpu:.2f} s)  wall ratio {ratio:.3f} "
                    f"{'PASS' if ok else 'FAIL'} (<= {target})  cpu ratio {cpu / v_cpu:.3f}  "
                    f"{bpt:.3f} bytes/tri"
                    + (f" {'PASS' if bok else 'FAIL'} (<= {MAX_BYTES_PER_TRIANGLE})" if tool == "sph" else "")
                    + f"  {int(pick(tool, 'triangles')):,} triangles")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    commit = subprocess.run(["git", "-C", REPO, "rev-parse", "--short", "HEAD"],
                            stdout=subprocess.PIPE, text=True).stdout.strip()
    L = loads or [float("nan")]
    print(f"perf_targets: commit {commit}, {os.cpu_count()} cores, threads {a.threads or 'all'}, "
          f"{a.runs} interleaved rounds (medians), 1-min load min {min(L):.2f} / median "
          f"{statistics.median(L):.2f} / max {max(L):.2f}, {(time.time() - t_start) / 60:.1f} min"
          + ("  [load above the core count: wall ratios are noisy; see the cpu ratios]"
             if statistics.median(L) > (os.cpu_count() or 1) else ""))
    for ln in lines:
        print(ln)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(records, f, indent=1)
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
