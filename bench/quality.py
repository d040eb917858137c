#!/usr/bin/python3
"""quality.py — issue #16's quality and temporal-coherence bench, one command.

Runs pinned `surfstream reconstruct` recipes (and the OpenVDB peer, and splashsurf when it is
on PATH) on deterministic scenes and sequences written as binary PLY by numpy, welds every
frame through `surfstream export` (the cache's chunks, io/chunk_cache.h) and measures in units
of the particle radius r: accuracy against the volume-equivalent reference and the particle
envelope, flicker of the wobbling sphere, rigid-motion residual, feature keeping, and sequence
statistics with spurious blinks on the real dam break; time and peak RSS beside every row.

  /usr/bin/python3 bench/quality.py [--quick] [--build build/release] [--threads 2]
      [--recipes zb05,sph/taubin25,...] [--scenes sphere,wobble,...] [--json OUT.json]
      [--md OUT.md] [--update-doc docs/quality.md] [--pictures DIR] [--keep DIR]

--quick: the zb05 recipe on a small jittered sphere and a static 3-frame sequence (< 1 min;
tests/bench/test_quality_quick.py checks its values). Full mode: every recipe on every scene
(~15 min on 2 cores). Metrics: bench/quality_metrics.py; scenes: make_scenes() below; the doc
and its figures: docs/quality.md.
"""
import argparse
import glob
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import quality_metrics as qm  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MB = 1024.0 * 1024.0

# ----------------------------------------------------------------------------------------------
# Recipes: a plain list, pinned (every parameter that decides the surface is spelled out, so a
# later change of a default does not silently change a row). Add a line to add a row.
# ----------------------------------------------------------------------------------------------
COMMON = ["--kernel-radius", "4", "--cell-size", "0.5"]
METHODS = [  # (name, arguments)
    ("zb05", ["--method", "zb05", "--iso", "0"]),
    ("ssp07", ["--method", "ssp07", "--iso", "0"]),
    ("sph", ["--method", "sph", "--iso", "0.6"]),
    ("anisotropic", ["--method", "anisotropic", "--iso", "0.5"]),  # boundary compensation on
    ("anisotropic-yt", ["--method", "anisotropic", "--aniso-no-compensation", "--iso", "0.6"]),
    ("apkg07", ["--method", "apkg07", "--iso", "0"]),
]
SMOOTHING = [  # (suffix, arguments)
    ("", ["--mesh-smoothing", "0"]),
    ("taubin25", ["--mesh-smoothing", "25", "--mesh-smoothing-method", "taubin"]),
    ("weighted25", ["--mesh-smoothing", "25", "--mesh-smoothing-method", "weighted"]),
    ("constrained25", ["--mesh-smoothing", "0", "--constrained-smoothing", "25",
                       "--mesh-smoothing-method", "laplacian", "--envelope-inner", "0.5",
                       "--envelope-outer", "2.0"]),
    ("chebyshev48", ["--mesh-smoothing", "0", "--constrained-smoothing", "48",
                     "--mesh-smoothing-method", "chebyshev", "--envelope-inner", "0.5",
                     "--envelope-outer", "2.0"]),
]
RECIPES = [{"name": m + ("/" + s if s else ""), "tool": "surfstream", "method": m,
            "smoothing": s or "none", "args": a + sa + COMMON}
           for m, a in METHODS for s, sa in SMOOTHING]
# Issue #17's candidate default recipe (docs/quality.md, "Default recipe": every surface target
# met, the cost ones missed, so not the CLI default) and its field alone: anisotropic with the
# curvature-compensating cap and iso 0.4.
ANISO_C115 = ["--method", "anisotropic", "--iso", "0.4", "--aniso-compensation-cap", "1.15"]
RECIPES += [{"name": "anisotropic-c115/chebyshev24", "tool": "surfstream", "method": "anisotropic",
             "smoothing": "chebyshev24",
             "args": ANISO_C115 + ["--mesh-smoothing", "24", "--mesh-smoothing-method",
                                   "chebyshev"] + COMMON},
            {"name": "anisotropic-c115", "tool": "surfstream", "method": "anisotropic",
             "smoothing": "none", "args": ANISO_C115 + SMOOTHING[0][1] + COMMON}]
# The two-level smoother (issue #17, session 14): --coarse-fit 32 before the Chebyshev steps,
# unconstrained (24) and constrained (48).
COARSE = ["--coarse-fit", "32"]
RECIPES += [{"name": "zb05/chebyshev24-coarse32", "tool": "surfstream", "method": "zb05",
             "smoothing": "chebyshev24-coarse32",
             "args": METHODS[0][1] + ["--mesh-smoothing", "24", "--mesh-smoothing-method",
                                      "chebyshev"] + COARSE + COMMON},
            {"name": "zb05/chebyshev48-coarse32", "tool": "surfstream", "method": "zb05",
             "smoothing": "chebyshev48-coarse32",
             "args": METHODS[0][1] + SMOOTHING[4][1] + COARSE + COMMON}]
# +spray: isolated particles and small clusters become point chunks (issue #19), default N.
SPRAY = ["--spray", "remove", "--spray-min-cluster", "16", "--spray-link", "4",
         "--spray-hysteresis", "2", "--spray-rejoin-link", "2.5"]
RECIPES += [{"name": m + "+spray", "tool": "surfstream", "method": m, "smoothing": "none",
             "spray": True, "args": a + SMOOTHING[0][1] + SPRAY + COMMON}
            for m, a in METHODS if m in ("zb05", "sph")]
# --temporal (issue #18): the position filter by id. --temporal-predict auto: the neighbours'
# affine motion (alpha 0.03, bound 1 r, radius 10 r: the defaults of that mode) where the scene
# has no velocities; the particle's own input velocity (alpha-beta, alpha 0.35, beta 0.05, bound
# 0.5 r) with --fps, i.e. the dam break. alpha and bound are the modes' defaults (not pinned: one
# recipe runs both modes).
TEMPORAL = ["--temporal", "--temporal-predict", "auto", "--temporal-radius", "10",
            "--temporal-beta", "0.05", "--temporal-gamma", "0", "--temporal-velocity", "auto"]
TEMPORAL_BASES = ["zb05", "zb05/weighted25", "sph", "sph/weighted25", "apkg07"]
RECIPES += [dict(r, name=r["name"] + "+temporal", args=r["args"] + TEMPORAL)
            for r in list(RECIPES) if r["name"] in TEMPORAL_BASES]
PEERS = [
    {"name": "openvdb", "tool": "openvdb_peer", "method": "openvdb", "smoothing": "none",
     "args": ["--cell-size", "0.5", "--kernel-radius", "4"]},
    {"name": "splashsurf", "tool": "splashsurf", "method": "splashsurf", "smoothing": "none",
     "args": ["-l", "2", "-c", "0.5", "-t", "0.6"]},
    {"name": "splashsurf/weighted25", "tool": "splashsurf", "method": "splashsurf",
     "smoothing": "weighted25", "args": ["-l", "2", "-c", "0.5", "-t", "0.6",
                                         "--mesh-smoothing-iters=25",
                                         "--mesh-smoothing-weights=on"]},
]
QUICK_RECIPES = ["zb05"]
PICTURE_FRAMES = {"sphere": 0, "dambreak": 36}  # scene -> frame whose mesh --keep keeps
# recipes pictured in docs/quality.md (every method unsmoothed, the peer, one smoothed)
PICTURE_RECIPES = [m for m, _ in METHODS] + ["openvdb", "zb05/weighted25", "zb05/constrained25",
                                              "zb05+spray", "sph+spray"]

# splashsurf 0.14 cannot be built here (no crates registry): its figures as issue #16 quotes
# them, measured on this machine kind (r units; area jerk of the dam break 32-39).
SPLASHSURF_QUOTED = [
    {"recipe": "splashsurf (issue #16)", "sphere_bumps_r": 0.363, "flicker_r": 0.047,
     "dambreak_area_jerk_pct": 0.44},
    {"recipe": "splashsurf/weighted25 (issue #16)", "sphere_bumps_r": 0.247, "flicker_r": 0.035,
     "dambreak_area_jerk_pct": 0.44},
]

R = 0.01       # particle radius of the generated scenes (world units); spacing h = 2r
H = 2 * R


# ----------------------------------------------------------------------------------------------
# Scenes (deterministic: fixed seeds). Each: frames [(P, ids)], radius, what to measure.
# ----------------------------------------------------------------------------------------------
def lattice(lo, hi):
    """Lattice points i·h for integer i in [lo, hi] per axis (inclusive)."""
    ax = [np.arange(lo[k], hi[k] + 1) * H for k in range(3)]
    return np.stack(np.meshgrid(*ax, indexing="ij"), -1).reshape(-1, 3)


def ball_points(radius_h, jitter_h, seed):
    m = int(np.ceil(radius_h))
    P = lattice([-m] * 3, [m] * 3)
    P = P[np.linalg.norm(P, axis=1) <= radius_h * H]
    if jitter_h:
        P = P + np.random.default_rng(seed).uniform(-jitter_h * H, jitter_h * H, P.shape)
    return P


def rotation(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def ball_reference(n, radius_h):
    rv = np.cbrt(3 * n * H ** 3 / (4 * np.pi))
    return {"ref": qm.Ball((0, 0, 0), rv), "env": qm.Ball((0, 0, 0), radius_h * H + R)}


def box_reference(lo_i, hi_i):
    """Flat lattice faces: the outer layer + half a spacing (= the envelope, as h/2 = r)."""
    lo, hi = np.asarray(lo_i) * H - H / 2, np.asarray(hi_i) * H + H / 2
    return {"ref": qm.Box(lo, hi), "env": qm.Box(lo - H / 2 + R, hi + H / 2 - R)}


def make_scenes(quick):
    S = {}
    single = lambda P, **kw: dict(frames=[(P, np.arange(len(P)))], r=R, **kw)  # noqa: E731
    if quick:
        P = ball_points(8, 0.2, seed=7)
        S["quick_sphere"] = single(P, measure="accuracy", **ball_reference(len(P), 8),
                                   what="jittered lattice ball, radius 8 h, jitter ±0.2 h")
        S["static"] = dict(frames=[(P, np.arange(len(P)))] * 3, r=R, measure="flicker",
                           centre=(0, 0, 0), what="the quick sphere, 3 identical frames")
        return S
    P = ball_points(12.5, 0.2, seed=1)  # ~50 r across: the jittered sphere
    S["sphere"] = single(P, measure="accuracy", **ball_reference(len(P), 12.5),
                         what="jittered lattice ball, radius 12.5 h (50 r across), jitter ±0.2 h")
    # issue #17's target sphere: R = 50 r (25 h), ~65k particles (scene:ball:65000:jitter=0.4)
    P50 = ball_points(25, 0.2, seed=4)
    S["ball50"] = single(P50, measure="accuracy", **ball_reference(len(P50), 25),
                         what="jittered lattice ball, radius 25 h (R = 50 r), jitter ±0.2 h")
    # torus about the y axis, major 15 h, minor 5 h, jittered
    m = 21
    T = lattice([-m, -6, -m], [m, 6, m])
    q = np.hypot(T[:, 0], T[:, 2]) - 15 * H
    T = T[q * q + T[:, 1] ** 2 <= (5 * H) ** 2]
    T = T + np.random.default_rng(2).uniform(-0.2 * H, 0.2 * H, T.shape)
    bv = np.sqrt(len(T) * H ** 3 / (2 * np.pi ** 2 * 15 * H))
    S["torus"] = single(T, measure="accuracy", ref=qm.Torus((0, 0, 0), 15 * H, bv),
                        env=qm.Torus((0, 0, 0), 15 * H, 5 * H + R), expect_genus=1,
                        what="jittered torus, major 15 h, minor 5 h (genus 1)")
    S["box"] = single(lattice([0] * 3, [15] * 3), measure="accuracy",
                      **box_reference([0] * 3, [15] * 3), what="16³ lattice cube (edges, corners)")
    S["sheet"] = single(lattice([0, 0, 0], [39, 0, 39]), measure="accuracy",
                        **box_reference([0, 0, 0], [39, 0, 39]), expect_components=1,
                        expect_genus=0, what="one-layer sheet 40×40 (closed, unbroken)")
    S["filament"] = single(lattice([0, 0, 0], [2, 2, 39]), measure="accuracy",
                           **box_reference([0, 0, 0], [2, 2, 39]), expect_components=1,
                           expect_genus=0, what="filament 3×3 particles wide, 40 long (not cut)")
    G = np.concatenate([lattice([0, 0, 0], [29, 3, 29]), lattice([0, 7, 0], [29, 10, 29])])
    S["gap"] = single(G, measure="topology", expect_components=2,
                      what="two 4-layer slabs, facing layers 3 spacings apart (two components)")
    slab = lattice([0, 0, 0], [29, 2, 29])
    drops = np.array([[3 + 6 * i, 7, 3 + 6 * k] for i in range(4) for k in range(4)], float) * H
    S["spray"] = single(np.concatenate([slab, drops]), measure="droplets",
                        droplets=np.arange(len(slab), len(slab) + len(drops)),
                        expect_components=1 + len(drops),
                        what="16 isolated particles 5 spacings over a slab (droplet volume)")
    # wobbling sphere: lattice ball, each particle offset 0.15 h sin(0.3 f + phase) per axis
    B = ball_points(12.5, 0, seed=0)
    ph = np.random.default_rng(3).uniform(0, 2 * np.pi, B.shape)
    S["wobble"] = dict(frames=[(B + 0.15 * H * np.sin(0.3 * f + ph), np.arange(len(B)))
                               for f in range(8)], r=R, measure="flicker", centre=(0, 0, 0),
                       what="lattice ball radius 12.5 h, 8 frames, offsets 0.15 h·sin(0.3 f + φ)")
    d = np.array([0.37, 0.11, 0.05]) * H
    S["translate"] = dict(frames=[(P + f * d, np.arange(len(P))) for f in range(6)], r=R,
                          measure="rigid", motions=[(lambda X: X + d, lambda X: X - d)] * 5,
                          what="the jittered sphere moved by (0.37, 0.11, 0.05) h per frame")
    Rm = rotation((1, 2, 3), np.radians(5))
    S["rotate"] = dict(frames=[(P @ np.linalg.matrix_power(Rm, f).T, np.arange(len(P)))
                               for f in range(6)], r=R, measure="rigid",
                       motions=[(lambda X: X @ Rm.T, lambda X: X @ Rm)] * 5,
                       what="the jittered sphere rotated 5° per frame about (1, 2, 3)")
    return S


def data_dir():
    return os.environ.get("SURFSTREAM_DATA_DIR", os.path.join(REPO, "..", "shared", "data"))


def real_scenes(skips):
    S = {}
    dd = data_dir()
    db = [os.path.join(dd, "sph", "dambreak", f"frame_{f:03d}.bgeo") for f in range(32, 40)]
    if all(os.path.exists(p) for p in db):
        S["dambreak"] = dict(files=db, first=32, r=0.009, measure="sequence",
                             pattern=os.path.join(dd, "sph", "dambreak", "frame_{:03}.bgeo"),
                             # the simulation's frame rate (data README): --temporal's
                             # prediction uses the files' velocities with it
                             surfstream_args=["--fps", "30"],
                             what="SPlisHSPlasH dam break frames 32-39 (166k particles, ids)")
    else:
        skips.append(f"SKIP dambreak: {db[0]} .. frame_039.bgeo not found")
    drop = os.path.join(dd, "sph", "drop", "frame_016.bgeo")
    if os.path.exists(drop):
        S["drop"] = dict(files=[drop], first=16, r=0.0052, measure="sequence", pattern=drop,
                         unsmoothed_only=True,  # 1M particles: keeps the full run short
                         what="SPlisHSPlasH drop frame 16 (1M particles)")
    else:
        skips.append(f"SKIP drop: {drop} not found")
    return S


# ----------------------------------------------------------------------------------------------
# Running the tools
# ----------------------------------------------------------------------------------------------
def sh(cmd):
    return subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def sh_tool(cmd):
    """Runs a measured tool through an intermediate sh: Linux records the forking process's
    memory high-water mark into the exec'd child's ru_maxrss, so a tool spawned straight from
    this (large) Python process would report Python's peak RSS as its own."""
    return sh(["sh", "-c", '"$@"; exit $?', "sh"] + cmd)


def with_extra(args, extra):
    """args with --extra's options: "--opt value" replaces the recipe's value of --opt, others
    are appended (a flag is an option not followed by a value)."""
    args, ex = list(args), extra.split()
    i = 0
    while i < len(ex):
        opt, has_val = ex[i], i + 1 < len(ex) and not ex[i + 1].startswith("--")
        if opt in args and has_val:
            args[args.index(opt) + 1] = ex[i + 1]
        elif opt not in args:
            args += ex[i:i + 1 + has_val]
        i += 1 + has_val
    return args


class Runner:
    def __init__(self, a):
        self.a = a
        self.ss = os.path.join(a.build, "surfstream")
        self.vdb = os.path.join(a.build, "openvdb_peer")
        if not os.access(self.ss, os.X_OK):
            sys.exit(f"quality.py: need {self.ss} (ninja -C {a.build} surfstream openvdb_peer)")
        self.work = tempfile.mkdtemp(prefix="surfstream_quality.", dir=a.tmp)

    def available(self, recipe):
        if recipe["tool"] == "openvdb_peer":
            return os.access(self.vdb, os.X_OK)
        if recipe["tool"] == "splashsurf":
            return shutil.which("splashsurf") is not None
        return True

    def scene_inputs(self, name, scene):
        """Writes the scene's frames as binary PLY once; returns (pattern, [files], first)."""
        if "files" in scene:
            return scene["pattern"], scene["files"], scene["first"]
        d = os.path.join(self.work, "scenes", name)
        files = [os.path.join(d, f"frame_{i}.ply") for i in range(len(scene["frames"]))]
        if not os.path.isdir(d):
            os.makedirs(d)
            for f, (P, ids) in zip(files, scene["frames"]):
                qm.write_ply_particles(f, P, ids)
        return os.path.join(d, "frame_{}.ply"), files, 0

    def run(self, recipe, name, scene):
        """Reconstructs every frame; returns (list of (V, F), seconds, peak RSS MB, out dir)."""
        pattern, files, first = self.scene_inputs(name, scene)
        r = str(scene["r"])
        out = os.path.join(self.work, "runs", recipe["name"].replace("/", "_"), name)
        shutil.rmtree(out, ignore_errors=True)
        os.makedirs(out)
        meshes_paths, secs, rss = [], 0.0, 0.0
        if recipe["tool"] == "surfstream":
            cache, stats = os.path.join(out, "cache"), os.path.join(out, "stats.json")
            cmd = [self.ss, "reconstruct", pattern if len(files) > 1 else files[0], "-o", cache,
                   "-r", r, "--overwrite", "--quiet", "--stats-json", stats,
                   "--threads", str(self.a.threads)] + scene.get("surfstream_args", []) + \
                with_extra(recipe["args"], self.a.extra)
            if len(files) > 1:
                cmd += ["--frames", f"{first}:{first + len(files) - 1}"]
                # A window of a longer simulation (dam break 32:39): the cross-frame state
                # starts at its first frame by choice, not from the frames before it.
                if first > 0 and any(a in cmd for a in ("--temporal", "--spray-hysteresis")):
                    cmd += ["--fresh-state"]
            p = sh_tool(cmd)
            if p.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)}: {p.stderr.strip()}")
            st = json.load(open(stats))
            secs, rss = st["seconds_total"], st["peak_rss_bytes"] / MB
            p = sh([self.ss, "export", cache, "--all-frames", "-o",
                    os.path.join(out, "mesh_{}.ply")])
            if p.returncode != 0:
                raise RuntimeError(f"export {cache}: {p.stderr.strip()}")
            shutil.rmtree(cache)
            self.spray = [f.get("spray") for f in st["frames"]]
            self.points = sorted(glob.glob(os.path.join(out, "mesh_*.points.ply")),
                                 key=lambda q: int(re.findall(r"(-?\d+)\.points\.ply$", q)[0]))
            meshes_paths = sorted((q for q in glob.glob(os.path.join(out, "mesh_*.ply"))
                                   if not q.endswith(".points.ply")),
                                  key=lambda q: int(re.findall(r"(-?\d+)\.ply$", q)[0]))
            if len(meshes_paths) != len(files):
                raise RuntimeError(f"export {cache}: {len(meshes_paths)} meshes for "
                                   f"{len(files)} frames")
        else:
            for i, f in enumerate(files):
                mp = os.path.join(out, f"mesh_{first + i}.ply")
                if recipe["tool"] == "openvdb_peer":
                    cmd = [self.vdb, f, "--particle-radius", r, "--threads", str(self.a.threads),
                           "-o", mp] + recipe["args"]
                else:
                    cmd = ["/usr/bin/time", "-f", "RSSKB %M", "splashsurf", "reconstruct", f,
                           "-r", r, "-o", mp] + recipe["args"]
                t0 = time.monotonic()
                p = sh_tool(cmd)
                wall = time.monotonic() - t0
                if p.returncode != 0:
                    raise RuntimeError(f"{' '.join(cmd)}: {p.stderr.strip()[-400:]}")
                if recipe["tool"] == "openvdb_peer":
                    js = json.loads(p.stdout.strip().splitlines()[-1])
                    secs += js["seconds"]["total"]
                    rss = max(rss, js["peak_rss_bytes"] / MB)
                else:
                    secs += wall
                    m = re.search(r"RSSKB (\d+)", p.stderr)
                    rss = max(rss, int(m.group(1)) / 1024 if m else 0)
                meshes_paths.append(mp)
        meshes = [qm.read_ply_mesh(mp) for mp in meshes_paths]
        if recipe["tool"] != "surfstream":  # openvdb_peer writes inward-facing triangles
            meshes = [(V, F[:, ::-1].copy() if qm.area_volume(V, F)[1] < 0 else F)
                      for V, F in meshes]
        return meshes, secs, rss, out


# ----------------------------------------------------------------------------------------------
# Measuring
# ----------------------------------------------------------------------------------------------
def particles_of(scene, i):
    if "files" in scene:
        return qm.read_bgeo(scene["files"][i])
    return scene["frames"][i]


def read_points_ply(path):
    """(positions, ids or None) of a `surfstream export` spray points PLY."""
    data = open(path, "rb").read()
    head, body = data.split(b"end_header\n", 1)
    n = int(re.search(rb"element vertex (\d+)", head).group(1))
    props = re.findall(rb"property (\w+) (\w+)", head)
    dt = np.dtype([(name.decode(), "<f4" if t == b"float" else "<u4") for t, name in props])
    a = np.frombuffer(body, dt, count=n)
    ids = None
    if "id_lo" in dt.names:
        ids = a["id_lo"].astype(np.int64) | (a["id_hi"].astype(np.int64) << 32)
    return np.stack([a["x"], a["y"], a["z"]], 1), ids


def spray_measure(stats, points, scene):
    """Spray figures of a +spray run: per-frame spray counts, % of the particles, removed ==
    written, and (with ids, over the frames) class flips."""
    row = {}
    s = [f or {} for f in stats]
    row["spray_per_frame"] = [int(f.get("spray_particles", 0)) for f in s]
    row["clusters_merged_per_frame"] = [int(f.get("clusters_merged", 0)) for f in s]
    row["spray_seconds"] = float(sum(f.get("seconds", 0.0) for f in s))
    row["removed_eq_written"] = all(f.get("removed_from_surface") == f.get("points_written")
                                    for f in s)
    n = []
    for i in range(len(s)):
        if "files" in scene:
            n.append(len(qm.read_bgeo(scene["files"][i])[0]))
        else:
            n.append(len(scene["frames"][i][0]))
    row["spray_pct"] = float(100 * np.max(np.array(row["spray_per_frame"]) / np.array(n)))
    ids = [read_points_ply(p)[1] for p in points] if points else []
    if len(ids) >= 2 and all(x is not None for x in ids):
        flips = {}
        sets = [set(x.tolist()) for x in ids]
        for a, b in zip(sets, sets[1:]):
            for i in a ^ b:
                flips[i] = flips.get(i, 0) + 1
        row["class_flips"] = int(sum(flips.values()))
        row["flipping_more_than_once"] = int(sum(1 for v in flips.values() if v > 1))
    return row


def measure(name, scene, meshes):
    r = scene["r"]
    row = {}
    V, F = meshes[0]
    comps = [qm.components(Vm, Fm) for Vm, Fm in meshes]
    topo = qm.topology(V, F, comps[0])
    area, vol = qm.area_volume(V, F)
    row.update(triangles=int(len(F)), components=topo["components"], closed=topo["closed"],
               genus=topo["genus"], euler=topo["euler"])
    kind = scene["measure"]
    if kind == "accuracy":
        acc = qm.accuracy(V, F, scene["ref"])
        env = qm.accuracy(V, F, scene["env"])
        nvol = len(scene["frames"][0][0]) * H ** 3
        row.update(bias_r=acc["mean"] / r, bumps_r=acc["std"] / r, max_r=acc["max"] / r,
                   normal_rms_deg=acc["normal_rms_deg"], env_bias_r=env["mean"] / r,
                   env_bumps_r=env["std"] / r, volume_err_pct=100 * (vol - nvol) / nvol)
    if kind == "droplets":
        P = scene["frames"][0][0]
        fl, vols = qm.component_volumes(V, F)
        _, lab = qm.components(V, F)
        used = lab >= 0
        _, near = qm.cKDTree(P).query(V[used], k=1)
        is_drop = np.isin(near, scene["droplets"])
        comp_drop = np.zeros(len(vols), bool)
        comp_drop[np.unique(lab[used][is_drop])] = True
        dv = vols[comp_drop]
        row.update(droplets_kept=int(comp_drop.sum()), droplets=len(scene["droplets"]),
                   droplet_volume_h3=float(dv.mean() / H ** 3) if len(dv) else 0.0,
                   droplet_radius_r=float(np.cbrt(3 * dv.mean() / (4 * np.pi)) / r)
                   if len(dv) else 0.0)
    for key in ("expect_components", "expect_genus"):
        if key in scene:
            got = row["components"] if key == "expect_components" else row["genus"]
            row.setdefault("feature_ok", True)
            row["feature_ok"] = bool(row["feature_ok"] and got == scene[key] and topo["closed"])
    if kind == "flicker":
        bins = [qm.radial_bins(Vm, Fm, scene["centre"]) for Vm, Fm in meshes]
        fl, per = qm.flicker(bins)
        row.update(flicker_r=fl / r, flicker_pairs_r=[v / r for v in per])
    if kind == "rigid":
        res, per = qm.rigid_residual(meshes, scene["motions"], stride=4)  # 25k points a frame
        row.update(rigid_r=res / r, rigid_pairs_r=[v / r for v in per])
    if kind == "sequence":
        av = [qm.area_volume(Vm, Fm) for Vm, Fm in meshes]
        row.update(frames=len(meshes), area=[a for a, _ in av], volume=[v for _, v in av],
                   components_per_frame=[int(c[0]) for c in comps],
                   area_jerk_pct=100 * qm.jerk([a for a, _ in av]),
                   volume_jerk_pct=100 * qm.jerk([v for _, v in av]))
        if len(meshes) >= 3:
            if "particles" not in scene:  # read and cluster once per scene, not per recipe
                scene["particles"] = [particles_of(scene, i) for i in range(len(meshes))]
                scene["clusters"] = [qm.particle_clusters(P, 4 * r) for P, _ in scene["particles"]]
            frames = [(*scene["particles"][i], *meshes[i]) for i in range(len(meshes))]
            n, ev = qm.blinks(frames, support=4 * r, clusters=scene["clusters"], comps=comps)
            row.update(blinks=n, blink_events=ev[:20])
    return row


# ----------------------------------------------------------------------------------------------
# Output
# ----------------------------------------------------------------------------------------------
def fmt(v, nd=3):
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "**NO**"
    if isinstance(v, float):
        if v != v:
            return "–"
        return f"{v:.{nd}f}"
    return str(v)


TABLES = [  # (title, scenes, columns (key, header, digits))
    ("Accuracy (units of r; reference = volume-equivalent surface, env = particle envelope)",
     ["quick_sphere", "sphere", "ball50", "torus", "box", "sheet", "filament"],
     [("bias_r", "bias", 3), ("bumps_r", "bumps", 3), ("max_r", "max", 2),
      ("normal_rms_deg", "normal RMS °", 1), ("env_bias_r", "env bias", 2),
      ("volume_err_pct", "vol err %", 1), ("components", "comp", 0), ("genus", "genus", 0),
      ("feature_ok", "feature ok", 0)]),
    ("Temporal coherence (units of r)",
     ["static", "wobble", "translate", "rotate"],
     [("flicker_r", "flicker", 4), ("rigid_r", "rigid residual", 4),
      ("components", "comp (frame 0)", 0)]),
    ("Feature keeping", ["gap", "spray"],
     [("components", "comp", 0), ("feature_ok", "feature ok", 0),
      ("droplets_kept", "droplets kept", 0), ("droplet_volume_h3", "droplet vol / h³", 2),
      ("droplet_radius_r", "droplet radius r", 2)]),
    ("Real data (dam break 32-39: sequence statistics; drop frame 16)", ["dambreak", "drop"],
     [("frames", "frames", 0), ("components_mean", "comp mean", 1),
      ("components_max", "comp max", 0), ("spray_pct", "spray % (max)", 2),
      ("class_flips", "class flips", 0), ("flipping_more_than_once", "flip > 1", 0),
      ("area_jerk_pct", "area jerk %", 3), ("volume_jerk_pct", "volume jerk %", 3),
      ("blinks", "blinks", 0), ("triangles", "tri (first)", 0)]),
]


def markdown(rows, meta):
    run = meta.get("merged_from") or meta
    out = [f"Measured {run['date']} on {run.get('commit', meta['commit'])} ({meta['machine']}, shared), "
           f"threads {meta['threads']}, mode {meta['mode']}: `{meta['command']}` took "
           f"{run['seconds'] / 60:.0f} min, load average {' '.join(run.get('load_avg', []))} "
           f"at the end" + (f"; rows re-run up to {meta['date']} (last on {meta['commit']}) replaced theirs" if
                            meta.get("merged_from") else "") + ".", ""]
    for s in meta["skips"]:
        out.append(f"- {s}")
    if meta["skips"]:
        out.append("")
    for title, scenes, cols in TABLES:
        sel = [r for r in rows if r["scene"] in scenes]
        if not sel:
            continue
        out += [f"#### {title}", "",
                "| scene | recipe | " + " | ".join(c[1] for c in cols) + " | time s | RSS MB |",
                "|---|---|" + "---:|" * (len(cols) + 2)]
        for sc in scenes:
            for r in [x for x in sel if x["scene"] == sc]:
                if "error" in r:
                    out.append(f"| {sc} | {r['recipe']} | error: {r['error'][:80]} |")
                    continue
                cells = [fmt(r.get(k), d) for k, _, d in cols]
                out.append(f"| {sc} | {r['recipe']} | " + " | ".join(cells) +
                           f" | {r['seconds']:.2f} | {r['peak_rss_mb']:.0f} |")
        out.append("")
    out += temporal_table(rows)
    if meta["mode"] == "full":
        out += ["#### splashsurf (not on PATH here: issue #16's figures, same machine kind)", "",
                "| recipe | sphere bumps r | wobble flicker r | dam break area jerk % |",
                "|---|---:|---:|---:|"]
        for q in SPLASHSURF_QUOTED:
            out.append(f"| {q['recipe']} | {q['sphere_bumps_r']:.3f} | {q['flicker_r']:.3f} | "
                       f"{q['dambreak_area_jerk_pct']:.2f} |")
        out.append("")
    return "\n".join(out)


def temporal_table(rows):
    """Each recipe with a +temporal twin: the temporal figures with and without the option and
    the time ratio (summed over the scenes both ran)."""
    by = {(r["scene"], r["recipe"]): r for r in rows if "error" not in r}
    bases = [b for b in dict.fromkeys(r["recipe"][:-len("+temporal")] for r in rows
                                      if r["recipe"].endswith("+temporal"))]
    if not bases:
        return []
    cols = [("wobble", "flicker_r", "flicker r", 4), ("translate", "rigid_r", "rigid r", 4),
            ("rotate", "rigid_r", "rotate r", 4), ("dambreak", "area_jerk_pct", "area jerk %", 3),
            ("dambreak", "volume_jerk_pct", "volume jerk %", 3), ("dambreak", "blinks", "blinks", 0)]
    out = ["#### --temporal: each recipe with and without it (targets: flicker ≤ 0.012 r, "
           "rigid ≤ 0.010 r, area jerk ≤ 0.22 %, blinks 0, time ≤ 1.3×)", "",
           "| recipe | " + " | ".join(c[2] for c in cols) + " | time ratio |",
           "|---|" + "---:|" * (len(cols) + 1)]
    for b in bases:
        for name in (b, b + "+temporal"):
            cells = [fmt(by.get((sc, name), {}).get(k), d) for sc, k, _, d in cols]
            both = [sc for sc in ("wobble", "translate", "rotate", "dambreak")
                    if (sc, b) in by and (sc, b + "+temporal") in by]
            ratio = (sum(by[(sc, name)]["seconds"] for sc in both) /
                     sum(by[(sc, b)]["seconds"] for sc in both)) if both else None
            out.append(f"| {name} | " + " | ".join(cells) + f" | {fmt(ratio, 2)} |")
    return out + [""]


def update_doc(path, md):
    text = open(path).read()
    b, e = "<!-- quality:begin -->", "<!-- quality:end -->"
    if b not in text or e not in text:
        sys.exit(f"quality.py: {path} has no {b} ... {e} block")
    head, rest = text.split(b, 1)
    _, tail = rest.split(e, 1)
    with open(path, "w") as f:
        f.write(head + b + "\n" + md + "\n" + e + tail)


def git_commit():
    """The last commit that changed what the binaries compute (not bench/, docs/, tests/)."""
    src = ["engine", "io", "formats", "cli", "CMakeLists.txt"]
    p = sh(["git", "-C", REPO, "log", "-1", "--format=%h", "--"] + src)
    dirty = sh(["git", "-C", REPO, "status", "--porcelain", "--untracked-files=no", "--"] + src)
    return (p.stdout.strip() or "unknown") + ("+dirty" if dirty.stdout.strip() else "")


def pictures(rows, keep, outdir):
    """Shaded close-ups (one per pictured recipe and scene) and the sequence plot."""
    import quality_render as qr
    os.makedirs(outdir, exist_ok=True)
    made = []
    for scene in PICTURE_FRAMES:
        for name in PICTURE_RECIPES:
            src = os.path.join(keep, f"{name.replace('/', '_')}.{scene}.ply")
            if not os.path.exists(src):
                continue
            V, F = qm.read_ply_mesh(src)
            png = os.path.join(outdir, f"{scene}_{name.replace('/', '_')}.png")
            qr.save_png(png, qr.render(V, F, **qr.VIEWS[scene]))
            made.append(png)
    if any(r["scene"] in ("dambreak", "wobble") for r in rows):
        png = os.path.join(outdir, "sequences.png")
        qr.plot_sequences([r for r in rows if not r["recipe"].endswith("+temporal")], png)
        made.append(png)
    if any(r["recipe"].endswith("+temporal") for r in rows):
        png = os.path.join(outdir, "temporal.png")
        qr.plot_temporal(rows, png)
        made.append(png)
    for m in made:
        print(f"quality.py: wrote {m} ({os.path.getsize(m) // 1024} KB)", file=sys.stderr)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--build", default=os.path.join(REPO, "build", "release"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--recipes", default="", help="comma list of recipe names (default all)")
    ap.add_argument("--scenes", default="", help="comma list of scenes (default all)")
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--extra", default="", help="arguments appended to every surfstream "
                    "recipe (exploring settings; rows are not comparable with the pinned ones)")
    ap.add_argument("--define", action="append", default=[], metavar="NAME=ARGS",
                    help="an ad-hoc surfstream recipe (exploring settings): NAME=\"--method ...\"; "
                    "COMMON is appended; select it with --recipes like a pinned one")
    ap.add_argument("--json", default="")
    ap.add_argument("--md", default="")
    ap.add_argument("--update-doc", default="")
    ap.add_argument("--pictures", default="", help="render close-ups and plots into DIR")
    ap.add_argument("--from-json", default="", help="no runs: tables / doc / plots from a "
                    "previous --json (pictures from --keep DIR)")
    ap.add_argument("--merge-json", default="", help="start from this --json's rows: the rows "
                    "run now replace those of the same scene and recipe")
    ap.add_argument("--keep", default="", help="keep the meshes of the pictures' frames in DIR "
                    "(RECIPE.SCENE.ply: sphere frame 0, dam break frame 36)")
    ap.add_argument("--tmp", default="/dev/shm" if os.access("/dev/shm", os.W_OK)
                    else tempfile.gettempdir(), help="work directory (default /dev/shm: tmpfs "
                    "keeps the disk's syncfs out of the times)")
    a = ap.parse_args()
    for d in a.define:
        name, _, args = d.partition("=")
        argv = args.split()
        method = argv[argv.index("--method") + 1] if "--method" in argv else "zb05"
        RECIPES.append({"name": name, "tool": "surfstream", "method": method,
                        "smoothing": "defined", "args": argv + COMMON})
    if a.from_json:
        saved = json.load(open(a.from_json))
        return finish(a, saved["rows"], saved["meta"], a.keep)
    t_start = time.monotonic()
    skips = []
    scenes = make_scenes(a.quick)
    if not a.quick:
        scenes.update(real_scenes(skips))
    if a.scenes:
        want = a.scenes.split(",")
        scenes = {k: v for k, v in scenes.items() if k in want}
    recipes = [r for r in RECIPES if r["name"] in QUICK_RECIPES] if a.quick else list(RECIPES)
    if not a.quick and not a.no_peers:
        recipes += PEERS
    if a.recipes:
        want = a.recipes.split(",")
        recipes = [r for r in RECIPES + PEERS if r["name"] in want]
    run = Runner(a)
    keep = a.keep or (os.path.join(run.work, "keep") if a.pictures else "")
    live = []
    for rc in recipes:
        if run.available(rc):
            live.append(rc)
        else:
            skips.append(f"SKIP {rc['name']}: `{rc['tool']}` not found")
    for s in skips:
        print(s, file=sys.stderr)
    rows = []
    try:
        for name, sc in scenes.items():
            for rc in live:
                if sc.get("unsmoothed_only") and rc["smoothing"] != "none":
                    continue
                row = {"scene": name, "recipe": rc["name"], "method": rc["method"],
                       "smoothing": rc["smoothing"], "command": rc["args"]}
                try:
                    t0 = time.monotonic()
                    meshes, secs, rss, out = run.run(rc, name, sc)
                    t1 = time.monotonic()
                    row.update(seconds=secs, peak_rss_mb=rss)
                    row.update(measure(name, sc, meshes))
                    row.update(wall_run_s=t1 - t0, wall_measure_s=time.monotonic() - t1)
                    if "components_per_frame" in row:
                        row["components_mean"] = float(np.mean(row["components_per_frame"]))
                        row["components_max"] = int(np.max(row["components_per_frame"]))
                    if rc.get("spray"):
                        row.update(spray_measure(run.spray, run.points, sc))
                        if name == "spray":  # the droplets are points now: one component
                            row["feature_ok"] = bool(row["components"] == 1 and row["closed"] and
                                                     row["spray_per_frame"][0] ==
                                                     len(sc["droplets"]))
                    if keep and name in PICTURE_FRAMES:
                        os.makedirs(keep, exist_ok=True)
                        src = os.path.join(out, f"mesh_{PICTURE_FRAMES[name]}.ply")
                        shutil.copy(src, os.path.join(
                            keep, f"{rc['name'].replace('/', '_')}.{name}.ply"))
                    shutil.rmtree(out, ignore_errors=True)
                except RuntimeError as e:
                    row["error"] = str(e)
                rows.append(row)
                brief = {k: row[k] for k in ("bumps_r", "flicker_r", "rigid_r", "area_jerk_pct",
                                             "blinks", "components", "seconds", "wall_run_s",
                                             "wall_measure_s", "error")
                         if k in row}
                print(f"{name:12s} {rc['name']:22s} " +
                      " ".join(f"{k}={fmt(v, 4)}" for k, v in brief.items()), file=sys.stderr)
        if a.merge_json:
            old = json.load(open(a.merge_json))
            new_keys = {(r["scene"], r["recipe"]) for r in rows}
            rows = [r for r in old["rows"] if (r["scene"], r["recipe"]) not in new_keys] + rows
            skips = sorted(set(old["meta"]["skips"]) | set(skips))
        meta = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                "commit": git_commit(), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
                "threads": a.threads, "mode": "quick" if a.quick else "full", "skips": skips,
                "command": "bench/quality.py" + (" --quick" if a.quick else ""),
                "seconds": time.monotonic() - t_start,
                "load_avg": open("/proc/loadavg").read().split()[:3]}
        if a.merge_json:
            meta["merged_from"] = old["meta"].get("merged_from") or {
                k: old["meta"].get(k) for k in ("date", "commit", "seconds", "load_avg")}
        return finish(a, rows, meta, keep)
    finally:
        shutil.rmtree(run.work, ignore_errors=True)


def finish(a, rows, meta, keep):
    md = markdown(rows, meta)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=1)
    if a.md:
        with open(a.md, "w") as f:
            f.write(md + "\n")
    if a.update_doc:
        update_doc(a.update_doc, md)
    if a.pictures and keep:
        pictures(rows, keep, a.pictures)
    print(md)
    print(f"quality.py: {len(rows)} rows in {meta['seconds']:.0f} s", file=sys.stderr)
    return 1 if any("error" in r for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
