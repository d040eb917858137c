#!/usr/bin/env python3
"""sph_speed.py — `surfstream reconstruct --method sph` at splashsurf's settings (-l 2 -c 0.5
--iso 0.6) against the OpenVDB Zhu-Bridson pipeline (bench/openvdb_peer) on the real frames, in
the same run, interleaved, medians of N. splashsurf itself cannot be built here: its figures
(measured with the same OpenVDB pipeline in one session, issue #4) enter as ratios to OpenVDB.
Driven by bench/sph_speed.sh."""
import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MB = 1024.0 * 1024.0
sys.path.insert(0, os.path.join(REPO, "bench"))
from methods_table import parse_stats, md_table, replace_block, sh, loadavg  # noqa: E402

# Issue #4: splashsurf 0.14 `-r R -l 2 -c 0.5 -t 0.6`, medians of 3, with the OpenVDB pipeline
# in the same session; targets for surfstream relative to OpenVDB's time.
FRAMES = [
    {"name": "dambreak/frame_036", "path": "sph/dambreak/frame_036.bgeo", "r": 0.009,
     "splash_s": 1.58, "splash_mb": 228, "splash_tris": 2.85e6, "splash_comp": 179,
     "splash_vdb_s": 2.37, "splash_ratio": 0.67, "target_enc": 0.44, "target_e2e": 0.67},
    {"name": "drop/frame_016", "path": "sph/drop/frame_016.bgeo", "r": 0.0052,
     "splash_s": 4.11, "splash_mb": 313, "splash_tris": 3.47e6, "splash_comp": 192,
     "splash_vdb_s": 9.07, "splash_ratio": 0.45, "target_enc": 0.30, "target_e2e": 0.45},
]


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--build", default="build/release")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--tmp", default="/tmp")
    ap.add_argument("--data-dir", default=os.environ.get("SURFSTREAM_DATA_DIR",
                                                         os.path.join(REPO, "..", "shared", "data")))
    ap.add_argument("--peer", help="openvdb_peer binary (default: next to surfstream)")
    ap.add_argument("--out")
    ap.add_argument("--update-doc")
    a = ap.parse_args()
    build = a.build if os.path.isabs(a.build) else os.path.join(REPO, a.build)
    ss, peer, quality = (os.path.join(build, b) for b in ("surfstream", "openvdb_peer", "quality"))
    if a.peer:
        peer = os.path.abspath(a.peer)
    for b in (ss, peer):
        if not os.access(b, os.X_OK):
            sys.exit(f"sph_speed: need {b} (ninja -C {build} surfstream openvdb_peer quality)")
    work = tempfile.mkdtemp(prefix="surfstream_sph.", dir=a.tmp)
    thr = ["--threads", str(a.threads)] if a.threads else []
    loads, rows_t, checks, notes = [], [], [], []
    t0 = time.time()
    try:
        for fr in FRAMES:
            path = os.path.join(a.data_dir, fr["path"])
            if not os.path.isfile(path):
                notes.append(f"SKIP {path} (not found)")
                print(f"SKIP {path}", file=sys.stderr)
                continue
            r = fr["r"]
            S, V = [], []
            comp = None
            for run in range(a.runs):
                out = os.path.join(work, "out")
                stats = os.path.join(work, "s.json")
                shutil.rmtree(out, ignore_errors=True)
                loads.append(loadavg())
                p = sh([ss, "reconstruct", path, "-o", out, "-r", str(r), "--method", "sph",
                        "-l", "2", "-c", "0.5", "--iso", "0.6", "--overwrite", "--quiet",
                        "--stats-json", stats] + thr)
                if p.returncode != 0:
                    sys.exit(f"sph_speed: surfstream failed on {path}: {p.stderr.strip()}")
                S.append(parse_stats(json.load(open(stats))))
                if run == 0 and os.access(quality, os.X_OK):
                    q = sh([quality, out, "--particle-radius", str(r)])
                    if q.returncode == 0:
                        comp = json.loads(q.stdout).get("components")
                shutil.rmtree(out, ignore_errors=True)
                loads.append(loadavg())
                ply = os.path.join(work, "peer.ply")
                p = sh([peer, path, "--particle-radius", str(r), "--cell-size", "0.5",
                        "--kernel-radius", "4", "-o", ply] + thr)
                if p.returncode != 0:
                    sys.exit(f"sph_speed: openvdb_peer failed on {path}: {p.stderr.strip()}")
                pj = json.loads(p.stdout.strip().splitlines()[-1])
                V.append({"total": pj["seconds"]["total"],
                          "rm": pj["seconds"]["raster"] + pj["seconds"]["mesh"],
                          "rss": pj["peak_rss_bytes"] / MB, "tris": pj["triangles"]})
                if os.path.exists(ply):
                    os.remove(ply)
                print(f"  {fr['name']} run {run + 1}/{a.runs}", file=sys.stderr)
            med = statistics.median
            s_tot = med([x["total"] for x in S])
            s_enc = med([x["up_to_encoder"] for x in S])
            s_rss = med([x["rss"] for x in S])
            s_tris = med([x["triangles_run"] for x in S])
            v_tot = med([x["total"] for x in V])
            v_rm = med([x["rm"] for x in V])
            v_rss = med([x["rss"] for x in V])
            re_enc, re_e2e = s_enc / v_tot, s_tot / v_tot
            rows_t.append([fr["name"], f"{S[0]['particles_run']:,}", f"{s_enc:.2f}", f"{s_tot:.2f}",
                           f"{s_rss:.0f}", f"{s_tris:,.0f}", "–" if comp is None else f"{comp:,}",
                           f"{v_tot:.2f}", f"{v_rm:.2f}", f"{v_rss:.0f}",
                           f"**{re_enc:.2f}** (≤ {fr['target_enc']:.2f})",
                           f"**{re_e2e:.2f}** (≤ {fr['target_e2e']:.2f})",
                           f"{fr['splash_ratio']:.2f}",
                           f"{fr['splash_ratio'] / re_e2e:.2f}×"])
            checks.append(f"{fr['name']}: up to encoder {re_enc:.2f}× OpenVDB "
                          f"{'PASS' if re_enc <= fr['target_enc'] else 'FAIL'} (≤ {fr['target_enc']}); "
                          f"end to end {re_e2e:.2f}× {'PASS' if re_e2e <= fr['target_e2e'] else 'FAIL'} "
                          f"(≤ {fr['target_e2e']})")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    commit = sh(["git", "-C", REPO, "rev-parse", "--short", "HEAD"]).stdout.strip()
    L = loads or [float("nan")]
    md = ["### SPH colour field vs splashsurf (through the OpenVDB pipeline)", "",
          f"Conditions: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; commit {commit}; "
          f"{os.cpu_count()} cores; threads {a.threads or 'all'}; {a.runs} runs per tool, "
          f"interleaved, medians; 1-min load before each run min {min(L):.2f} / median "
          f"{statistics.median(L):.2f} / max {max(L):.2f}"
          f"{' — busy shared machine: seconds are inflated and even ratios are noisy' if statistics.median(L) > 1.5 else ''}; "
          f"elapsed {(time.time() - t0) / 60:.1f} min. Command: `bash bench/sph_speed.sh {' '.join(sys.argv[1:])}`.", "",
          "surfstream: `reconstruct FRAME -r R --method sph -l 2 -c 0.5 --iso 0.6` (cache with "
          "Draco chunks written; `to encoder` = read + plan + bin + the pre-encoder share of the "
          "brick wall, bench_core.sh's rule). OpenVDB: `openvdb_peer FRAME -r R --cell-size 0.5 "
          "--kernel-radius 4` (Zhu–Bridson smooth spheres, volumeToMesh, PLY), total = its whole "
          "job. Ratios are surfstream / OpenVDB total; the splashsurf column is splashsurf 0.14 "
          "(`-r R -l 2 -c 0.5 -t 0.6`) / OpenVDB from issue #4 (another session, same machine "
          "kind), and `vs splashsurf` = that ratio / ours (> 1.5 is the target's speed-up).", "",
          md_table(["frame", "particles", "ss to encoder s", "ss end to end s", "ss RSS MB",
                    "ss triangles", "ss components", "VDB total s", "VDB raster+mesh s",
                    "VDB RSS MB", "to encoder / VDB", "end to end / VDB", "splashsurf / VDB",
                    "vs splashsurf"], rows_t), "",
          "splashsurf on the same frames (issue #4): dam break 1.58 s, 228 MB, 2.85M triangles, 179 "
          "components; drop 4.11 s, 313 MB, 3.47M triangles, 192 components.", ""]
    md += ["Checks:", ""] + [f"- {c}" for c in checks] + [""]
    if notes:
        md += ["Notes:", ""] + [f"- {n}" for n in notes] + [""]
    text = "\n".join(md)
    print(text)
    if a.out:
        open(a.out, "w").write(text + "\n")
    if a.update_doc:
        replace_block(a.update_doc, "sph_speed", text)


if __name__ == "__main__":
    main()
