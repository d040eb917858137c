#!/usr/bin/env python3
"""smoothing_cost.py — what mesh smoothing adds to a run's wall time and peak RSS (issue #5's
cost targets: 25 iterations ≤ 1.30× the unsmoothed time, ≤ 1.25× its peak RSS), measured with
the configurations interleaved: after one discarded warm-up run, round i runs every
configuration of a scene once before round i + 1 starts, so a drift of the machine's speed (a shared VM's clock varies by ±10 % from one
minute to the next) falls on all of them alike instead of on whichever ran last. Medians over
the rounds; ratios are per scene against its unsmoothed run (× none: of the medians, the
PASS/FAIL measure; per round: each round's run against the same round's unsmoothed run, which
cancels the drift between rounds, with its median and range). Prints a markdown table and one
PASS/FAIL line per smoothed configuration.

  python3 bench/smoothing_cost.py [--build DIR] [--tmp DIR] [--rounds N] [--count N]
      [--scenes "ball dambreak"] [--method zb05]
      [--smoothing "mesh 25 laplacian,mesh 25 taubin,mesh 25 weighted"] [--out FILE.md]

Each smoothing entry is "mesh N METHOD" (--mesh-smoothing N --mesh-smoothing-method METHOD) or
"constrained N METHOD" (--constrained-smoothing N with that method; issue #17's targets: ≤ 1.50×
the unsmoothed time, ≤ 1.25× its peak RSS).
"""
import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

TIME_TARGET, RSS_TARGET = 1.30, 1.25
CONSTRAINED_TIME_TARGET = 1.50


def time_target(entry):
    return CONSTRAINED_TIME_TARGET if entry.startswith("constrained") else TIME_TARGET


def config_args(entry):
    words = entry.split()
    if not words or words[0] == "none":
        return []
    if len(words) != 3 or words[0] not in ("mesh", "constrained"):
        sys.exit(f"smoothing_cost: cannot parse '{entry}' (want 'mesh|constrained N METHOD')")
    return [f"--{words[0]}-smoothing", words[1], "--mesh-smoothing-method", words[2]]


def main():
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", default=os.path.join(repo, "build", "release"))
    ap.add_argument("--tmp", default=tempfile.gettempdir())
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--count", type=int, default=1000000)
    ap.add_argument("--jitter", type=float, default=0.3)
    ap.add_argument("--scenes", default="ball dambreak")
    ap.add_argument("--method", default="zb05")
    ap.add_argument("--smoothing", default="mesh 25 laplacian,mesh 25 taubin,mesh 25 weighted")
    ap.add_argument("--out")
    a = ap.parse_args()
    ss = os.path.join(a.build, "surfstream")
    if not os.access(ss, os.X_OK):
        sys.exit(f"smoothing_cost: need {ss} (ninja -C {a.build} surfstream)")
    if a.rounds < 1 or a.count < 1:
        sys.exit("smoothing_cost: --rounds and --count must be positive")
    configs = ["none"] + [s.strip() for s in a.smoothing.split(",") if s.strip()]
    for c in configs:
        config_args(c)
    work = tempfile.mkdtemp(prefix="surfstream_smoothing_cost.", dir=a.tmp)
    out, stats = os.path.join(work, "out"), os.path.join(work, "stats.json")
    runs = {}  # (scene, config) -> list of (seconds, rss MB)
    loads = []
    t0 = time.time()
    try:
        for scene in a.scenes.split():
            spec = f"scene:{scene}:{a.count}" + (f":jitter={a.jitter:g}" if a.jitter > 0 else "")
            # One discarded run first: the first run of a sequence pays cold caches.
            for r in range(-1, a.rounds):
                for c in (configs if r >= 0 else configs[:1]):
                    shutil.rmtree(out, ignore_errors=True)
                    with open("/proc/loadavg") as f:
                        loads.append(float(f.read().split()[0]))
                    cmd = [ss, "reconstruct", spec, "-o", out, "-r", "0.01", "--method", a.method,
                           "--overwrite", "--quiet", "--stats-json", stats] + config_args(c)
                    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                       text=True)
                    if p.returncode != 0:
                        sys.exit(f"smoothing_cost: {' '.join(cmd)}: {p.stderr.strip()}")
                    s = json.load(open(stats))
                    if r < 0:
                        continue
                    runs.setdefault((scene, c), []).append(
                        (s["seconds_total"], s["peak_rss_bytes"] / 2**20))
                    print(f"  round {r + 1}/{a.rounds} {scene} {c}: {s['seconds_total']:.2f} s",
                          file=sys.stderr)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    commit = subprocess.run(["git", "-C", repo, "rev-parse", "--short", "HEAD"],
                            stdout=subprocess.PIPE, text=True).stdout.strip() or "?"
    lines = [
        f"Conditions: {a.count:,}-particle scenes (jitter {a.jitter:g} r), r = 0.01, method "
        f"{a.method}, commit {commit}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime(t0))}, "
        f"{os.cpu_count()} cores, {a.rounds} interleaved rounds (medians), 1-min load "
        f"{min(loads):.2f}–{max(loads):.2f}, elapsed {(time.time() - t0) / 60:.1f} min. Command: "
        f"`python3 bench/smoothing_cost.py --rounds {a.rounds} --scenes '{a.scenes}' "
        f"--smoothing '{a.smoothing}'`.", "",
        "| scene | smoothing | total s (runs) | × none | × none per round (median; range) | peak RSS MiB | RSS × none |",
        "|---|---|---|---|---|---|---|"]
    checks = []
    for scene in a.scenes.split():
        t_none = statistics.median(t for t, _ in runs[(scene, "none")])
        m_none = statistics.median(m for _, m in runs[(scene, "none")])
        for c in configs:
            ts = [t for t, _ in runs[(scene, c)]]
            t = statistics.median(ts)
            m = statistics.median(mm for _, mm in runs[(scene, c)])
            # Paired: each round's run against that round's unsmoothed run (the drift of the
            # VM's speed from one round to the next cancels).
            per = [x / n for x, (n, _) in zip(ts, runs[(scene, "none")])]
            lines.append(f"| {scene} | {c} | {t:.2f} ({', '.join(f'{x:.2f}' for x in ts)}) | "
                         f"{t / t_none:.2f} | {statistics.median(per):.2f}; "
                         f"{min(per):.2f}–{max(per):.2f} | {m:.0f} | {m / m_none:.2f} |")
            if c != "none":
                ok_t, ok_m = t / t_none <= time_target(c), m / m_none <= RSS_TARGET
                checks.append(f"- {a.method} {c} on {scene}: time {t / t_none:.2f}× "
                              f"{'PASS' if ok_t else 'FAIL'} (≤ {time_target(c):.2f}), peak RSS "
                              f"{m / m_none:.2f}× {'PASS' if ok_m else 'FAIL'} "
                              f"(≤ {RSS_TARGET:.2f}); per-round time ratio median "
                              f"{statistics.median(per):.2f}×")
    text = "\n".join(lines + ["", "Checks:", ""] + checks) + "\n"
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
