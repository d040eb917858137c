#!/usr/bin/python3
"""spray_sweep.py — issue #19's choice of --spray-min-cluster: mesh components per frame and the
share of spray particles on the shared dam break (frames 32-39) for a list of N, against no
spray, for one method; also the spray stage's time and the whole run's.

  /usr/bin/python3 bench/spray_sweep.py [--build build/release] [--method zb05|sph]
      [--n 8,12,16,20,30] [--threads 2] [--frames 32:39] [--link 4] [--hysteresis 1]
      [--rejoin L_IN] [--no-baseline] [--json OUT]
"""
import argparse
import glob
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import quality_metrics as qm  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
METHOD_ARGS = {"zb05": ["--method", "zb05", "--iso", "0"], "sph": ["--method", "sph", "--iso", "0.6"]}


def run(a, n, work):
    data = os.environ.get("SURFSTREAM_DATA_DIR", os.path.join(REPO, "..", "shared", "data"))
    pattern = os.path.join(data, "sph", "dambreak", "frame_{:03}.bgeo")
    out = os.path.join(work, f"n{n}")
    shutil.rmtree(out, ignore_errors=True)
    cache, stats = os.path.join(out, "cache"), os.path.join(out, "stats.json")
    ss = os.path.join(a.build, "surfstream")
    cmd = [ss, "reconstruct", pattern, "--frames", a.frames, "-r", "0.009", "-o", cache,
           "--quiet", "--threads", str(a.threads), "--kernel-radius", "4", "--cell-size", "0.5",
           "--stats-json", stats] + METHOD_ARGS[a.method]
    if n:
        cmd += ["--spray", "remove", "--spray-min-cluster", str(n), "--spray-link", str(a.link),
                "--spray-hysteresis", str(a.hysteresis)]
        if a.rejoin:
            cmd += ["--spray-rejoin-link", str(a.rejoin)]
        if a.hysteresis > 1:
            cmd += ["--fresh-state"]  # a window of the simulation: the classes start fresh
    subprocess.run(cmd, check=True)
    subprocess.run([ss, "export", cache, "--all-frames", "-o", os.path.join(out, "m_{}.ply")],
                   check=True)
    st = json.load(open(stats))
    comps = []
    for p in sorted(q for q in glob.glob(os.path.join(out, "m_*.ply")) if ".points." not in q):
        V, F = qm.read_ply_mesh(p)
        comps.append(int(qm.components(V, F)[0]))
    fr = st["frames"]
    spray = [f.get("spray", {}).get("spray_particles", 0) for f in fr]
    ok = all(f.get("spray", {}).get("removed_from_surface") == f.get("spray", {}).get(
        "points_written") for f in fr)
    pct = [100.0 * s / f["particles"] for s, f in zip(spray, fr)]
    ids = []
    for p in sorted(glob.glob(os.path.join(out, "m_*.points.ply"))):
        head, body = open(p, "rb").read().split(b"end_header\n", 1)
        import re
        k = int(re.search(rb"element vertex (\d+)", head).group(1))
        props = re.findall(rb"property (\w+) (\w+)", head)
        dt = np.dtype([(nm.decode(), "<f4" if t == b"float" else "<u4") for t, nm in props])
        arr = np.frombuffer(body, dt, count=k)
        ids.append(set((arr["id_lo"].astype(np.int64) | (arr["id_hi"].astype(np.int64) << 32))
                       .tolist()))
    flips, multi = 0, 0
    if len(ids) > 1:
        count = {}
        for x, y in zip(ids, ids[1:]):
            for i in x ^ y:
                count[i] = count.get(i, 0) + 1
        flips, multi = sum(count.values()), sum(1 for v in count.values() if v > 1)
    spray_s = sum(f.get("spray", {}).get("seconds", 0.0) for f in fr)
    shutil.rmtree(out, ignore_errors=True)
    return dict(n=n, comps=comps, spray_pct_max=max(pct), spray=spray, removed_eq_written=ok,
                flips=flips, flip_more_than_once=multi, seconds=st["seconds_total"],
                spray_seconds=spray_s)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build", default=os.path.join(REPO, "build", "release"))
    ap.add_argument("--method", default="zb05", choices=sorted(METHOD_ARGS))
    ap.add_argument("--n", default="8,12,16,20,30")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", default="32:39")
    ap.add_argument("--link", type=float, default=4.0, help="--spray-link, multiples of r")
    ap.add_argument("--hysteresis", type=int, default=1, help="--spray-hysteresis K")
    ap.add_argument("--rejoin", type=float, default=0,
                    help="--spray-rejoin-link, multiples of r (0: the default, 2.5)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the run without spray")
    ap.add_argument("--json", default="")
    a = ap.parse_args()
    work = tempfile.mkdtemp(prefix="surfstream_spray.", dir="/dev/shm" if os.access(
        "/dev/shm", os.W_OK) else None)
    rows = []
    try:
        for n in ([] if a.no_baseline else [0]) + [int(x) for x in a.n.split(",")]:
            r = run(a, n, work)
            rows.append(r)
            print(f"{a.method} L={a.link:g} K={a.hysteresis} L_in={a.rejoin or 'default'} "
                  f"N={n or '-':>3}: components/frame {r['comps']} (max "
                  f"{max(r['comps'])}), spray {r['spray_pct_max']:.2f} % max, removed == written "
                  f"{r['removed_eq_written']}, class flips {r['flips']} ({r['flip_more_than_once']}"
                  f" more than once), {r['seconds']:.1f} s (spray stage {r['spray_seconds']:.2f} s)",
                  flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if a.json:
        json.dump(rows, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()
