#!/usr/bin/env python3
"""methods_table.py — every field method x scene, and every smoothing option per method, through
the real `surfstream reconstruct` CLI; accuracy from bench/quality on the welded output.
Driven by bench/methods_table.sh (see there and bench/README.md for the options)."""
import argparse
import json
import os
import platform
import re
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MB = 1024.0 * 1024.0
ALL_METHODS = ["zb05", "ssp07", "sph", "anisotropic", "apkg07"]

# Smoothing options (label, CLI arguments). "none" must stay first: ratios are against it.
SMOOTHING = [
    ("none", []),
    ("grid 1 gaussian", ["--grid-smoothing", "1", "--grid-smoothing-mode", "gaussian"]),
    ("grid 3 gaussian", ["--grid-smoothing", "3", "--grid-smoothing-mode", "gaussian"]),
    ("pde 5", ["--pde-smoothing", "5"]),
    ("pde 10", ["--pde-smoothing", "10"]),
    ("mesh 25 laplacian", ["--mesh-smoothing", "25", "--mesh-smoothing-method", "laplacian"]),
    ("mesh 25 taubin", ["--mesh-smoothing", "25", "--mesh-smoothing-method", "taubin"]),
    ("mesh 25 weighted", ["--mesh-smoothing", "25", "--mesh-smoothing-method", "weighted"]),
    ("grid 1 + mesh 25 weighted", ["--grid-smoothing", "1", "--mesh-smoothing", "25",
                                   "--mesh-smoothing-method", "weighted"]),
    ("grid 1 + mesh 25 taubin", ["--grid-smoothing", "1", "--mesh-smoothing", "25",
                                 "--mesh-smoothing-method", "taubin"]),
    ("pde 5 + mesh 25 taubin", ["--pde-smoothing", "5", "--mesh-smoothing", "25",
                                "--mesh-smoothing-method", "taubin"]),
    ("mesh 10 taubin", ["--mesh-smoothing", "10", "--mesh-smoothing-method", "taubin"]),
    ("mesh 25 weighted + normals area", ["--mesh-smoothing", "25", "--mesh-smoothing-method",
                                         "weighted", "--normals", "area"]),
    ("mesh 25 weighted + normals area + normal smoothing 5",
     ["--mesh-smoothing", "25", "--mesh-smoothing-method", "weighted", "--normals", "area",
      "--normal-smoothing", "5"]),
    ("normals area", ["--normals", "area"]),
    ("normals area + normal smoothing 5", ["--normals", "area", "--normal-smoothing", "5"]),
]


# Rows also run on scenes without an analytic surface (the dam break): volume change and
# components show what smoothing does to droplets and thin parts.
NO_REFERENCE_ROWS = {"none", "mesh 25 laplacian", "mesh 25 taubin", "mesh 25 weighted",
                     "grid 1 + mesh 25 weighted"}


def sh(cmd, **kw):
    return subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def loadavg():
    with open("/proc/loadavg") as f:
        return float(f.read().split()[0])


class Runner:
    def __init__(self, a):
        self.a = a
        self.ss = os.path.join(a.build, "surfstream")
        self.quality = os.path.join(a.build, "quality")
        for b in (self.ss, self.quality):
            if not os.access(b, os.X_OK):
                sys.exit(f"methods_table: need {b} (ninja -C {a.build} surfstream quality)")
        self.work = tempfile.mkdtemp(prefix="surfstream_methods.", dir=a.tmp)
        self.loads = []
        self.failures = []

    def method_available(self, m):
        out = os.path.join(self.work, "probe")
        p = sh([self.ss, "reconstruct", "scene:single", "-o", out, "-r", "0.01", "--method", m,
                "--overwrite", "--quiet"])
        shutil.rmtree(out, ignore_errors=True)
        return p.returncode == 0, (p.stderr.strip().splitlines() or [""])[-1]

    def run(self, spec, radius, method, extra):
        """Runs one configuration a.runs times; returns the median record (or a failure)."""
        out = os.path.join(self.work, "out")
        stats = os.path.join(self.work, "stats.json")
        base = [self.ss, "reconstruct", spec, "-o", out, "-r", str(radius), "--method", method,
                "--overwrite", "--quiet", "--stats-json", stats]
        if self.a.threads:
            base += ["--threads", str(self.a.threads)]
        recs = []
        q = None
        for i in range(self.a.runs):
            shutil.rmtree(out, ignore_errors=True)
            self.loads.append(loadavg())
            p = sh(base + extra)
            if p.returncode != 0:
                msg = (p.stderr.strip().splitlines() or ["?"])[-1]
                self.failures.append(f"{method} {' '.join(extra)} on {spec}: {msg}")
                return {"failed": msg}
            s = json.load(open(stats))
            recs.append(parse_stats(s))
            if i == self.a.runs - 1:
                pq = sh([self.quality, out, "--scene", spec, "--particle-radius", str(radius)])
                if pq.returncode != 0:
                    self.failures.append(f"quality {method} {' '.join(extra)}: {pq.stderr.strip()}")
                    q = {}
                else:
                    q = json.loads(pq.stdout)
        shutil.rmtree(out, ignore_errors=True)
        med = {k: statistics.median([r[k] for r in recs]) for k in recs[0]}
        med.update(q or {})
        med["runs"] = len(recs)
        return med


def parse_stats(s):
    sec = {}
    for fr in s["frames"]:
        for k, v in fr["seconds"].items():
            sec[k] = sec.get(k, 0.0) + v
    smooth = sum(fr.get("mesh_smoothing", {}).get("smooth_cpu_s", 0.0) for fr in s["frames"])
    enc = sec.get("encode_write_cpu", sec.get("encode_cpu", 0.0))
    # mesh_cpu already holds the mesh-smoothing pass's seconds (smooth_cpu_s is its share).
    work = sec["gather_cpu"] + sec["field_cpu"] + sec["mesh_cpu"]
    other = enc + sec["write"]
    share = work / (work + other) if work + other > 0 else 1.0
    return {
        "particles_run": s["particles"], "triangles_run": s["triangles"],
        "threads": s["threads"], "total": s["seconds_total"], "read": sec["read"],
        "plan": sec["plan"], "bin": sec["bin"], "bricks_wall": sec["bricks_wall"],
        "gather_cpu": sec["gather_cpu"], "field_cpu": sec["field_cpu"],
        "mesh_cpu": sec["mesh_cpu"], "smooth_cpu": smooth, "encode_cpu": enc,
        "emit": sec["write"], "complete": sec["complete"],
        "up_to_encoder": sec["read"] + sec["plan"] + sec["bin"] + sec["bricks_wall"] * share,
        "rss": s["peak_rss_bytes"] / MB, "bytes_per_triangle": s["bytes_per_triangle"],
    }


def f(v, fmt):
    if v is None:
        return "–"
    return fmt.format(v)


def md_table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def scene_label(spec):
    parts = spec.split(":")
    return parts[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--build", default="build/release")
    ap.add_argument("--runs", type=int)
    ap.add_argument("--count", type=int, help="particles per scene (default 1M, quick 100k)")
    ap.add_argument("--radius", type=float, default=0.01)
    ap.add_argument("--jitter", type=float, default=0.3)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--tmp", default="/tmp")
    ap.add_argument("--methods", default=" ".join(ALL_METHODS))
    ap.add_argument("--scenes", default="ball torus dambreak")
    ap.add_argument("--smoothing-scenes", default="ball dambreak")
    ap.add_argument("--smoothing", default="", help="comma-separated labels to run (default all)")
    ap.add_argument("--no-smoothing", action="store_true")
    ap.add_argument("--out", help="also write the markdown here")
    ap.add_argument("--update-doc", help="replace the generated block of this markdown file")
    a = ap.parse_args()
    a.build = a.build if os.path.isabs(a.build) else os.path.join(REPO, a.build)
    if a.runs is None:
        a.runs = 1 if a.quick else 3
    if a.count is None:
        a.count = 100000 if a.quick else 1000000
    R = Runner(a)
    t_start = time.time()
    try:
        md = build_tables(R, a)
    finally:
        shutil.rmtree(R.work, ignore_errors=True)
    md = md.replace("@ELAPSED@", f"{(time.time() - t_start) / 60:.1f} min")
    print(md)
    if a.out:
        with open(a.out, "w") as fo:
            fo.write(md + "\n")
    if a.update_doc:
        replace_block(a.update_doc, "methods_table", md)


def replace_block(path, name, md):
    text = open(path).read()
    b, e = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    i, j = text.find(b), text.find(e)
    if i < 0 or j < i:
        sys.exit(f"{path}: no {b} ... {e} block")
    text = text[: i + len(b)] + "\n" + md.strip() + "\n" + text[j:]
    with open(path, "w") as fo:
        fo.write(text)
    print(f"updated {path} ({name})", file=sys.stderr)


def conditions(R, a, mode):
    commit = sh(["git", "-C", REPO, "rev-parse", "--short", "HEAD"]).stdout.strip()
    dirty = sh(["git", "-C", REPO, "status", "--porcelain", "--untracked-files=no"]).stdout.strip()
    cpu = "?"
    try:
        m = re.search(r"model name\s*:\s*(.*)", open("/proc/cpuinfo").read())
        cpu = m.group(1).strip() if m else platform.processor()
    except OSError:
        pass
    L = R.loads or [float("nan")]
    return (f"Conditions: {mode}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; commit "
            f"{commit}{' (+ uncommitted changes)' if dirty else ''}; {os.cpu_count()} cores ({cpu}); "
            f"threads {a.threads or 'all'}; caches written under {a.tmp}; runs per configuration {a.runs} (medians); "
            f"1-min load average before each run min {min(L):.2f} / median "
            f"{statistics.median(L):.2f} / max {max(L):.2f}"
            f"{' — busy shared machine: seconds are inflated and even time ratios are noisy' if statistics.median(L) > 1.5 else ''}; "
            f"elapsed @ELAPSED@. Command: `bash bench/methods_table.sh {' '.join(shlex.quote(x) for x in sys.argv[1:])}`.")


def build_tables(R, a):
    methods, notes = [], []
    for m in a.methods.split():
        ok, msg = R.method_available(m)
        if ok:
            methods.append(m)
        else:
            notes.append(f"method `{m}` skipped: `surfstream reconstruct --method {m}` fails here ({msg})")
    j = f":jitter={a.jitter:g}" if a.jitter > 0 else ""
    scenes = [f"scene:{name}:{a.count}{j}" for name in a.scenes.split()]
    mode = (f"{'QUICK mode, ' if a.quick else ''}{a.count:,}-particle scenes (requested count; "
            f"jitter {a.jitter:g} r), r = {a.radius:g}, cell 0.5 r, kernel 4 r, default iso per method")
    res = {}
    for sc in scenes:
        for m in methods:
            print(f"  {m} on {sc}", file=sys.stderr)
            res[(m, sc)] = R.run(sc, a.radius, m, [])
    sm_res = {}
    labels = [s for s in SMOOTHING if not a.smoothing or s[0] == "none" or s[0] in a.smoothing.split(",")]
    sm_scenes = [s for s in scenes if scene_label(s) in a.smoothing_scenes.split()]
    if not a.no_smoothing:
        for sc in sm_scenes:
            for m in methods:
                for label, extra in labels:
                    if label == "none":
                        sm_res[(m, sc, label)] = res[(m, sc)]
                        continue
                    if scene_label(sc) == "dambreak" and label not in NO_REFERENCE_ROWS:
                        continue
                    print(f"  {m} {label} on {sc}", file=sys.stderr)
                    sm_res[(m, sc, label)] = R.run(sc, a.radius, m, extra)

    out = ["### Methods on the same scenes", "", conditions(R, a, mode), ""]
    out += ["Time per stage: `read`, `bin`, `bricks` are wall seconds; field (incl. grid/PDE "
            "smoothing), MC (marching cubes + normals) and enc+write (Draco + chunk file) are CPU "
            "seconds summed over threads (they overlap inside `bricks`). `to encoder` = read + plan + "
            "bin + the share of the brick wall time spent before the encoder (bench_core.sh's "
            "field+MC rule). Mparticles/s = particles / total. × zb05 = zb05's total / this "
            "method's total on the same scene (throughput ratio; target ≥ 0.5).", ""]
    head = ["scene", "method", "particles", "total s", "read", "bin", "bricks", "field CPU",
            "MC CPU", "enc+write CPU", "to encoder s", "Mparticles/s", "× zb05", "triangles",
            "peak RSS MB"]
    rows = []
    for sc in scenes:
        z = res.get(("zb05", sc), {})
        for m in methods:
            r = res[(m, sc)]
            if "failed" in r:
                rows.append([scene_label(sc), m, "FAILED: " + r["failed"]] + [""] * (len(head) - 3))
                continue
            rows.append([scene_label(sc), m, f(r["particles_run"], "{:,.0f}"), f(r["total"], "{:.2f}"),
                         f(r["read"], "{:.2f}"), f(r["bin"], "{:.2f}"), f(r["bricks_wall"], "{:.2f}"),
                         f(r["field_cpu"], "{:.2f}"), f(r["mesh_cpu"], "{:.2f}"),
                         f(r["encode_cpu"], "{:.2f}"), f(r["up_to_encoder"], "{:.2f}"),
                         f(r["particles_run"] / r["total"] / 1e6, "{:.3f}"),
                         f(z["total"] / r["total"] if z.get("total") else None, "{:.2f}"),
                         f(r["triangles_run"], "{:,.0f}"), f(r["rss"], "{:.0f}")])
    out += [md_table(head, rows), ""]

    out += ["Accuracy of the welded output (bench/quality) against the reference surface "
            "(volume-equivalent sphere/torus, see *Reference surface*): signed vertex distance in "
            "r (mean = constant offset, std = noise about it), volume error against N·(2r)³, "
            "RMS angle of the area-weighted face normals against the analytic normal. The dam "
            "break has no analytic surface.", ""]
    head = ["scene", "method", "dist mean r", "dist RMS r", "dist std r", "dist max r",
            "volume err %", "normal RMS °", "normal max °", "components", "closed", "χ"]
    rows = []
    for sc in scenes:
        for m in methods:
            r = res[(m, sc)]
            if "failed" in r:
                continue
            rows.append([scene_label(sc), m, f(r.get("dist_mean_r"), "{:+.3f}"),
                         f(r.get("dist_rms_r"), "{:.3f}"), f(r.get("dist_std_r"), "{:.3f}"),
                         f(r.get("dist_max_r"), "{:.3f}"), f(r.get("volume_error_pct"), "{:+.2f}"),
                         f(r.get("normal_face_rms_deg"), "{:.2f}"),
                         f(r.get("normal_face_max_deg"), "{:.1f}"),
                         f(r.get("components"), "{:,}"),
                         "yes" if r.get("closed") else "NO", f(r.get("euler_characteristic"), "{}")])
    out += [md_table(head, rows), ""]
    ref = next((res[(m, s)] for (m, s) in res if "reference_radius_r" in res[(m, s)]), None)
    reft = next((res[(m, s)] for (m, s) in res if "reference_minor_r" in res[(m, s)]), None)
    if ref:
        out.append(f"Reference sphere: R_V = {ref['reference_radius_r']:.2f} r for "
                   f"{ref['particles']:,} particles (generator membership radius "
                   f"{ref['generator_radius_r']:.2f} r); the farthest particle centre + r lies "
                   f"{ref['outer_offset_r']:+.3f} r from it.")
    if reft:
        out.append(f"Reference torus: major {reft['reference_major_r']:.2f} r, minor b_V = "
                   f"{reft['reference_minor_r']:.2f} r (generator {reft['generator_minor_r']:.2f} r); "
                   f"farthest centre + r at {reft['outer_offset_r']:+.3f} r.")
    out.append("")

    # Throughput check.
    checks = []
    for sc in scenes:
        z = res.get(("zb05", sc), {})
        for m in methods:
            r = res[(m, sc)]
            if m == "zb05" or "failed" in r or not z.get("total"):
                continue
            q = z["total"] / r["total"]
            checks.append(f"{m} on {scene_label(sc)}: {q:.2f}× zb05 throughput "
                          f"{'PASS' if q >= 0.5 else 'FAIL'} (target ≥ 0.5)")

    if sm_res:
        out += ["### Smoothing options", "",
                "Same conditions. × none = this row's total / the unsmoothed run's total (mesh "
                "smoothing target: 25 iterations ≤ 1.30× time, ≤ 1.25× peak RSS); Δvol = volume "
                "change against the unsmoothed run, in % of its volume; smooth CPU = mesh "
                "smoothing CPU seconds; `normal RMS °` from face normals; `stored n °` from the "
                "chunks' normals where written.", ""]
        head = ["scene", "method", "smoothing", "total s", "× none", "smooth CPU", "peak RSS MB",
                "RSS × none", "triangles", "dist mean r", "dist RMS r", "dist std r", "dist max r",
                "volume err %", "Δvol %", "normal RMS °", "stored n °", "components"]
        rows = []
        for sc in sm_scenes:
            for m in methods:
                base = sm_res.get((m, sc, "none"), {})
                for label, _ in labels:
                    r = sm_res.get((m, sc, label))
                    if r is None:
                        continue
                    if "failed" in r:
                        rows.append([scene_label(sc), m, label, "failed: " + r["failed"][:60]]
                                    + [""] * (len(head) - 4))
                        continue
                    ok = "total" in base
                    tr = r["total"] / base["total"] if ok else None
                    rr = r["rss"] / base["rss"] if ok else None
                    dv = (100.0 * (r["mesh_volume"] - base["mesh_volume"]) / base["mesh_volume"]
                          if ok and "mesh_volume" in r and base.get("mesh_volume") else None)
                    rows.append([scene_label(sc), m, label, f(r["total"], "{:.2f}"), f(tr, "{:.2f}"),
                                 f(r["smooth_cpu"], "{:.2f}"), f(r["rss"], "{:.0f}"), f(rr, "{:.2f}"),
                                 f(r["triangles_run"], "{:,.0f}"), f(r.get("dist_mean_r"), "{:+.3f}"),
                                 f(r.get("dist_rms_r"), "{:.3f}"), f(r.get("dist_std_r"), "{:.3f}"),
                                 f(r.get("dist_max_r"), "{:.3f}"),
                                 f(r.get("volume_error_pct"), "{:+.2f}"), f(dv, "{:+.2f}"),
                                 f(r.get("normal_face_rms_deg"), "{:.2f}"),
                                 f(r.get("normal_stored_rms_deg"), "{:.2f}"),
                                 f(r.get("components"), "{:,}")])
                    if label.startswith("mesh 25") and "+" not in label and ok:
                        checks.append(f"{m} {label} on {scene_label(sc)}: time {tr:.2f}× "
                                      f"{'PASS' if tr <= 1.30 else 'FAIL'} (≤ 1.30), peak RSS "
                                      f"{rr:.2f}× {'PASS' if rr <= 1.25 else 'FAIL'} (≤ 1.25)")
        out += [md_table(head, rows), ""]
        out += ["Suggested recipe per method, by this rule: score = normal RMS / unsmoothed normal "
                "RMS + dist std / unsmoothed dist std (equal weight to smoothness and to noise), "
                "lowest wins among rows changing the volume by ≤ 1 %; `within cost` also requires "
                "≤ 1.30× the unsmoothed time and ≤ 1.25× its peak RSS:", ""]
        for sc in sm_scenes:
            for m in methods:
                base = sm_res.get((m, sc, "none"), {})
                if "normal_face_rms_deg" not in base:
                    continue
                best = {}
                for label, _ in labels:
                    r = sm_res.get((m, sc, label), {})
                    if "normal_face_rms_deg" not in r or "failed" in r:
                        continue
                    if abs(r["mesh_volume"] - base["mesh_volume"]) > 0.01 * abs(base["mesh_volume"]):
                        continue
                    score = (r["normal_face_rms_deg"] / base["normal_face_rms_deg"]
                             + r["dist_std_r"] / max(base["dist_std_r"], 1e-9))
                    cheap = r["total"] <= 1.30 * base["total"] and r["rss"] <= 1.25 * base["rss"]
                    for key in (("any", "cost") if cheap else ("any",)):
                        if key not in best or score < best[key][0]:
                            best[key] = (score, label, r)

                def desc(b):
                    s_, label, r = b
                    return (f"**{label}** (score {s_:.2f}; normal RMS {base['normal_face_rms_deg']:.2f}° → "
                            f"{r['normal_face_rms_deg']:.2f}°, dist std {base['dist_std_r']:.3f} → "
                            f"{r['dist_std_r']:.3f} r, mean {r['dist_mean_r']:+.3f} r, time "
                            f"{r['total'] / base['total']:.2f}×, RSS {r['rss'] / base['rss']:.2f}×)")
                line = f"- {m} ({scene_label(sc)}): best {desc(best['any'])}"
                if "cost" in best and best["cost"][1] != best["any"][1]:
                    line += f"; within cost {desc(best['cost'])}"
                elif "cost" not in best:
                    line += "; nothing within cost"
                out.append(line)
        out.append("")
    if checks:
        out += ["Checks:", ""] + [f"- {c}" for c in checks] + [""]
    if notes or R.failures:
        out += ["Notes:", ""] + [f"- {n}" for n in notes] + [f"- failed: {x}" for x in R.failures] + [""]
    return "\n".join(out)


if __name__ == "__main__":
    main()
