#!/usr/bin/python3
"""spray_criteria.py — issue #19's other spray criteria, tried on one shared dam-break frame: a
script removes the particles a criterion calls spray (cluster size at a link, SPH-weighted
neighbour count) and surfstream meshes the rest with zb05 (no --spray, no hysteresis); prints
the spray share and the mesh components per criterion. The neighbour count is
sum_j W(|x_i - x_j|, 4 r) over the cubic spline, divided by its value on a cubic lattice of
spacing 2 r (an isolated particle: 0.32).

  /usr/bin/python3 bench/spray_criteria.py [--build build/release] [--frame 36]
      [--criteria 'c4<16,c4<16|rho<0.4,c2<8,...'] [--threads 2]
A criterion is terms joined by '|': cL<N (cluster at link L r smaller than N), rho<T.

  /usr/bin/python3 bench/spray_criteria.py --schmitt [--k 2,3] [--rejoin 4,3,2.5,2] [--n 16]
simulates --spray-hysteresis K with --spray-rejoin-link L_IN on the raw classes of frames
32-39 by id (no meshing): class flips, particles flipping more than once, of them the ones going
spray -> fluid -> spray, and the largest spray share.
"""
import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import quality_metrics as qm  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
R = 0.009
DEFAULT = ("none,c4<16,c4<16|rho<0.4,c4<16|rho<0.5,c4<16|rho<0.6,c4<16|c2.2<2,c4<16|c2.5<4,"
           "c4<16|c2.5<8,c2.2<8,c2<4,c2<8")


def cubic(q):  # support 1, W(0) = 1
    w = np.zeros_like(q)
    a, b = q < 0.5, (q >= 0.5) & (q < 1)
    w[a] = 6 * (q[a] ** 3 - q[a] ** 2) + 1
    w[b] = 2 * (1 - q[b]) ** 3
    return w


class Features:
    def __init__(self, P):
        self.P, self.tree, self.sizes = P, cKDTree(P), {}
        g = np.arange(-3, 4) * 2 * R
        G = np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3)
        pr = self.tree.query_pairs(4 * R, output_type="ndarray")
        w = cubic(np.linalg.norm(P[pr[:, 0]] - P[pr[:, 1]], axis=1) / (4 * R))
        n = len(P)
        rho = 1 + np.bincount(pr[:, 0], w, n) + np.bincount(pr[:, 1], w, n)
        self.rho = rho / cubic(np.linalg.norm(G, axis=1) / (4 * R)).sum()

    def size(self, link):
        if link not in self.sizes:
            pr = self.tree.query_pairs(link * R, output_type="ndarray")
            n = len(self.P)
            m = coo_matrix((np.ones(len(pr)), (pr[:, 0], pr[:, 1])), shape=(n, n))
            lab = connected_components(m, directed=False)[1]
            self.sizes[link] = np.bincount(lab)[lab]
        return self.sizes[link]

    def spray(self, crit):
        m = np.zeros(len(self.P), bool)
        if crit == "none":
            return m
        for t in crit.split("|"):
            c = re.fullmatch(r"c([\d.]+)<(\d+)", t)
            d = re.fullmatch(r"rho<([\d.]+)", t)
            if c:
                m |= self.size(float(c.group(1))) < int(c.group(2))
            elif d:
                m |= self.rho < float(d.group(1))
            else:
                raise SystemExit(f"bad criterion term {t!r}")
        return m


def schmitt(a, data):
    frames = range(32, 40)
    feats = {}
    for f in frames:
        P, ids = qm.read_bgeo(os.path.join(data, "sph", "dambreak", f"frame_{f:03}.bgeo"))
        feats[f] = Features(P[np.argsort(ids)])  # by id: the rows line up across frames
    for k in (int(x) for x in a.k.split(",")):
        for lin in (float(x) for x in a.rejoin.split(",")):
            cls, run, sets = None, None, []
            for f in frames:
                out_raw = feats[f].size(4.0) < a.n
                attached = feats[f].size(lin) >= a.n
                if cls is None:
                    cls, run = out_raw.copy(), np.zeros(len(out_raw), int)
                else:
                    run = np.where(np.where(cls, attached, out_raw), run + 1, 0)
                    sw = run >= k
                    cls, run[sw] = cls ^ sw, 0
                sets.append(cls.copy())
            S = np.stack(sets)
            flips = np.sum(S[1:] ^ S[:-1], axis=0)
            back = sum(1 for i in np.where(flips > 1)[0]
                       if re.search(r"S\.+S", "".join("S" if v else "." for v in S[:, i])))
            print(f"K {k} L_in {lin:g} r: flips {int(flips.sum())}, flipping more than once "
                  f"{int((flips > 1).sum())} (spray -> fluid -> spray {back}), spray "
                  f"{100 * S.mean(axis=1).max():.2f} % max", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build", default=os.path.join(REPO, "build", "release"))
    ap.add_argument("--frame", type=int, default=36)
    ap.add_argument("--criteria", default=DEFAULT)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--schmitt", action="store_true", help="simulate the hysteresis instead")
    ap.add_argument("--k", default="2,3")
    ap.add_argument("--rejoin", default="4,3,2.5,2")
    ap.add_argument("--n", type=int, default=16)
    a = ap.parse_args()
    data = os.environ.get("SURFSTREAM_DATA_DIR", os.path.join(REPO, "..", "shared", "data"))
    if a.schmitt:
        if not os.path.isdir(os.path.join(data, "sph", "dambreak")):
            print("SKIP the shared dam break not found")
            return
        schmitt(a, data)
        return
    path = os.path.join(data, "sph", "dambreak", f"frame_{a.frame:03}.bgeo")
    if not os.path.exists(path):
        print(f"SKIP {path} not found")
        return
    P = qm.read_bgeo(path)[0]
    feat = Features(P)
    ss = os.path.join(a.build, "surfstream")
    work = tempfile.mkdtemp(prefix="surfstream_spraycrit.", dir="/dev/shm" if os.access(
        "/dev/shm", os.W_OK) else None)
    try:
        for crit in a.criteria.split(","):
            m = feat.spray(crit)
            ply, cache = os.path.join(work, "in.ply"), os.path.join(work, "c")
            qm.write_ply_particles(ply, P[~m])
            shutil.rmtree(cache, ignore_errors=True)
            subprocess.run([ss, "reconstruct", ply, "-r", str(R), "-o", cache, "--quiet",
                            "--threads", str(a.threads), "--kernel-radius", "4", "--cell-size",
                            "0.5", "--method", "zb05", "--iso", "0"], check=True)
            subprocess.run([ss, "export", cache, "-o", os.path.join(work, "m.ply")], check=True,
                           stdout=subprocess.DEVNULL)
            V, F = qm.read_ply_mesh(os.path.join(work, "m.ply"))
            print(f"frame {a.frame} {crit}: spray {100 * m.mean():.2f} %, mesh components "
                  f"{int(qm.components(V, F)[0])}", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
