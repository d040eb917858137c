#!/usr/bin/python3
"""Prototype (issue #17): a two-level smoother for the long waves that a mesh-ring smoother
cannot reach (the lattice facets of a large ball, ~sqrt(2 R h) wide). Python, not seam-safe: it
measures what the method would give, not what it costs (docs/quality.md, session 13).

After a surfstream recipe (default figures: zb05 + --mesh-smoothing 24 chebyshev), the welded
mesh's vertices are binned into coarse cells of side C (2 r); per cell the vertex mean m_c and
the mean unit normal ñ_c (length ≤ 1: opposite faces of a sheet cancel). Per cell a weighted
least-squares quadric h(u, v) over the cells within ρ in the frame of ñ_c (weights
count·(ñ_c·ñ_d)₊^p·(1 − d²/ρ²)²), ρ = clamp(min(α·sqrt(2h/|H|), β/κ_max), ρ_min, ρ_max) with H,
κ_max from a first fit at ρ0; the cell's correction is its normal offset to the quadric; every
vertex moves by the trilinear interpolation of the corrections, clamped to a box of one cell Δx
and projected into the envelope band [r_in, r_out]. --rho 0: a twiced Chebyshev low-pass over
the coarse 26-neighbour graph instead (shrinks curved parts).

  /usr/bin/python3 bench/coarse_smoothing_proto.py --scene ball50 -- --method zb05 --iso 0 \
      --mesh-smoothing 24 --mesh-smoothing-method chebyshev
"""
import argparse
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import quality as q  # noqa: E402
import quality_metrics as qm  # noqa: E402


def chebyshev_lowpass(X, W, deg):
    """Twiced Chebyshev low-pass (as engine/mesh/mesh_smoothing.cpp) of the rows of X over the
    graph with symmetric weights W (sparse): K = I − D⁻¹W."""
    d = np.asarray(W.sum(axis=1)).ravel()
    iso = d <= 0
    dinv = np.where(iso, 0.0, 1.0 / np.maximum(d, 1e-300))

    def mean(Y):
        M = W @ Y * dinv[:, None]
        M[iso] = Y[iso]
        return M

    def p(X0, n):
        g = np.arccosh(10.0) / n
        kc = 0.5 * g * g
        sigma = (2 + kc) / (2 - kc)
        Z = lambda Y: (kc * Y + 2 * mean(Y)) / (2 - kc)  # noqa: E731
        prev, cur = X0, Z(X0) / sigma
        cp, cc = 1.0, sigma
        for _ in range(1, n):
            cn = 2 * sigma * cc - cp
            nxt = (2 * cc / cn) * Z(cur) - (cp / cn) * prev
            prev, cur, cp, cc = cur, nxt, cc, cn
        return cur

    n1 = max(deg // 2, 1)
    Y = p(X, n1)
    return p(2 * X - Y, max(deg - n1, 1))


BETA = 0.0   # ρ ≤ BETA/κ_max when > 0
RHO0 = 8.0   # the curvature pass's radius (r)
POWER = 1.0  # normal weight (ñ_c·ñ_d)₊^POWER


def mls_correction(M, Ns, cnt, rho, alpha=0.0, rho_min=0.0):
    """Per coarse cell: the normal offset of m_c to the weighted least-squares quadric
    h(u, v) fitted to the cells within rho in the frame of ñ_c (weights count·(ñ_c·ñ_d)₊·
    (1 − d²/ρ²)²); 0 where |ñ_c| < 0.5 or fewer than 8 cells take part."""
    tree = cKDTree(M)
    D = np.zeros_like(M)
    rho_i = np.full(len(M), rho)
    if alpha > 0:
        rho_i[:] = RHO0 * q.R  # facets of a lattice surface of curvature κ are ~sqrt(2 h/κ) wide
        K = np.zeros((len(M), 2))
        mls_fit(M, Ns, cnt, tree, rho_i, D, K)
        rho_i = alpha * np.sqrt(2 * q.H / np.maximum(K[:, 0], 1e-9))
        if BETA > 0:
            rho_i = np.minimum(rho_i, BETA / np.maximum(K[:, 1], 1e-9))
        rho_i = np.clip(rho_i, rho_min, rho)
        D[:] = 0
    mls_fit(M, Ns, cnt, tree, rho_i, D, None)
    reads = sum(len(tree.query_ball_point(M[i], rho_i[i])) for i in range(0, len(M), 50)) * 50
    print(f"  coarse cells {len(M)} for {int(cnt.sum())} vertices; final fit reads {reads} "
          f"cells ({reads / max(len(M), 1):.0f} per cell); rho median {np.median(rho_i) / q.R:.1f} r",
          file=sys.stderr)
    return D


def mls_fit(M, Ns, cnt, tree, rho_i, D, K):
    for i in range(len(M)):
        rho = rho_i[i]
        js = tree.query_ball_point(M[i], rho)
        ln = np.linalg.norm(Ns[i])
        if ln < 0.5 or len(js) < 8:
            continue
        n = Ns[i] / ln
        t1 = np.cross(n, [1, 0, 0] if abs(n[0]) < 0.9 else [0, 1, 0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
        js = np.asarray(js)
        X = M[js] - M[i]
        u, v, h = X @ t1, X @ t2, X @ n
        w = cnt[js] * np.maximum(0, Ns[js] @ n) ** POWER * (1 - np.minimum(1, (X * X).sum(1) / rho ** 2)) ** 2
        if np.count_nonzero(w > 0) < 8:
            continue
        A = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], 1)
        sw = np.sqrt(w)
        coef, *_ = np.linalg.lstsq(A * sw[:, None], h * sw, rcond=None)
        D[i] = coef[0] * n
        if K is not None:
            hess = np.array([[2 * coef[3], coef[4]], [coef[4], 2 * coef[5]]])
            K[i, 0] = 0.5 * abs(np.trace(hess))  # |mean curvature|
            K[i, 1] = np.abs(np.linalg.eigvalsh(hess)).max()  # largest |principal curvature|


def coarse_correction(V, N, C, steps, rho=0.0, alpha=0.0, rho_min=0.0, at=None):
    """Cell statistics from V (normals N), the correction interpolated at `at` (default V)."""
    at = V if at is None else at
    key = np.floor(V / C).astype(np.int64)
    uk, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    nc = len(uk)
    cnt = np.bincount(inv, minlength=nc).astype(float)
    M = np.stack([np.bincount(inv, V[:, k], nc) for k in range(3)], 1) / cnt[:, None]
    Ns = np.stack([np.bincount(inv, N[:, k], nc) for k in range(3)], 1) / cnt[:, None]
    index = {tuple(k): i for i, k in enumerate(uk)}
    if rho > 0:
        D = mls_correction(M, Ns, cnt, rho, alpha, rho_min)
        return interpolate(at, C, index, D)
    rows, cols, ws = [], [], []
    for i, k in enumerate(uk):
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    if dx == dy == dz == 0:
                        continue
                    j = index.get((k[0] + dx, k[1] + dy, k[2] + dz))
                    if j is not None:
                        w = max(0.0, float(Ns[i] @ Ns[j])) * np.sqrt(cnt[i] * cnt[j])
                        if w > 0:
                            rows.append(i); cols.append(j); ws.append(w)
    W = coo_matrix((ws, (rows, cols)), shape=(nc, nc)).tocsr()
    S = chebyshev_lowpass(M, W, steps)
    D = np.sum((S - M) * Ns, axis=1)[:, None] * Ns
    return interpolate(V, C, index, D)


def interpolate(V, C, index, D):
    # trilinear interpolation of D at the vertices over cell centres (missing cells: weight 0)
    f = V / C - 0.5
    b = np.floor(f).astype(np.int64)
    t = f - b
    acc = np.zeros_like(V)
    wsum = np.zeros(len(V))
    for o in np.ndindex(2, 2, 2):
        kk = b + np.array(o)
        w = np.prod(np.where(np.array(o) == 1, t, 1 - t), axis=1)
        j = np.array([index.get(tuple(x), -1) for x in kk])
        ok = j >= 0
        acc[ok] += w[ok, None] * D[j[ok]]
        wsum[ok] += w[ok]
    return acc / np.maximum(wsum, 1e-12)[:, None]


def project(V, raw, P, r_in, r_out, lim):
    tree = cKDTree(P)
    for _ in range(4):
        V = np.clip(V, raw - lim, raw + lim)
        d, i = tree.query(V)
        u = (V - P[i]) / np.maximum(d, 1e-12)[:, None]
        lo, hi = d < r_in, d > r_out
        V[lo] = P[i[lo]] + u[lo] * r_in
        V[hi] = P[i[hi]] + u[hi] * r_out
    return np.clip(V, raw - lim, raw + lim)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="ball50", help="a bench/quality.py scene, or "
                    "ball:RADIUS_H:SEED (jittered lattice ball)")
    ap.add_argument("--build", default=os.path.join(q.REPO, "build", "release"))
    ap.add_argument("--coarse", type=float, default=2.0, help="coarse cell side in r")
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--rho", type=float, default=32.0, help="MLS quadric radius in r (0: "
                    "Chebyshev over the coarse graph instead)")
    ap.add_argument("--alpha", type=float, default=2.5, help="MLS radius per cell "
                    "alpha·sqrt(2 h/|H|) within [--rho-min, --rho] (0: --rho everywhere)")
    ap.add_argument("--rho-min", type=float, default=4.0)
    ap.add_argument("--beta", type=float, default=0.8)
    ap.add_argument("--rho0", type=float, default=8.0)
    ap.add_argument("--power", type=float, default=4.0)
    ap.add_argument("--r-in", type=float, default=0.5)
    ap.add_argument("--r-out", type=float, default=2.0)
    ap.add_argument("--lim", type=float, default=1.0, help="displacement box in cells (0.5 r)")
    ap.add_argument("--stats-raw", action="store_true", help="coarse cell sums from the raw "
                    "(unsmoothed) mesh of the same field, corrections applied to the recipe's")
    ap.add_argument("--fine-after", type=int, default=0, help="coarse correction of the "
                    "recipe's mesh first, then this many Chebyshev steps (Python, unit weights)")
    ap.add_argument("args", nargs="*")
    a = ap.parse_args()
    global BETA, POWER, RHO0
    BETA, POWER, RHO0 = a.beta, a.power, a.rho0
    if a.scene.startswith("ball:"):  # ball:RADIUS_H:SEED, jitter ±0.2 h
        _, rh, seed = a.scene.split(":")
        Pb = q.ball_points(float(rh), 0.2, seed=int(seed))
        sc = dict(frames=[(Pb, np.arange(len(Pb)))], measure="accuracy",
                  **q.ball_reference(len(Pb), float(rh)))
    else:
        sc = q.make_scenes(False)[a.scene]
    work = tempfile.mkdtemp(prefix="coarse.", dir="/dev/shm")
    try:
        run(a, sc, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def run(a, sc, work):
    P, ids = sc["frames"][0]
    pf = os.path.join(work, "p.ply")
    qm.write_ply_particles(pf, P, ids)
    ss = os.path.join(a.build, "surfstream")
    subprocess.run([ss, "reconstruct", pf, "-o", work + "/c", "-r", str(q.R), "--quiet",
                    "--overwrite", "--kernel-radius", "4", "--cell-size", "0.5"] + a.args,
                   check=True)
    subprocess.run([ss, "export", work + "/c", "-o", work + "/m.ply"], check=True)
    V, F = qm.read_ply_mesh(work + "/m.ply")
    R = q.R
    Vs = V
    if a.stats_raw:
        raw = [x for x in a.args]
        for opt in ("--constrained-smoothing", "--mesh-smoothing"):
            if opt in raw:
                raw[raw.index(opt) + 1] = "0"
        subprocess.run([ss, "reconstruct", pf, "-o", work + "/r", "-r", str(q.R), "--quiet",
                        "--overwrite", "--kernel-radius", "4", "--cell-size", "0.5"] + raw,
                       check=True)
        subprocess.run([ss, "export", work + "/r", "-o", work + "/r.ply"], check=True)
        Vs, Fs = qm.read_ply_mesh(work + "/r.ply")
    else:
        Fs = F

    def report(tag, X):
        row = {}
        if sc["measure"] == "accuracy":
            acc = qm.accuracy(X, F, sc["ref"])
            row = {"bias": acc["mean"], "bumps": acc["std"], "max": acc["max"],
                   "normal_deg": acc["normal_rms_deg"]}
        comps = qm.components(X, F)
        topo = qm.topology(X, F, comps)
        vol = qm.area_volume(X, F)
        print(f"{a.scene:9s} {tag:10s} " + " ".join(
            f"{k}={v / R if k in ('bias', 'bumps', 'rms', 'max') else v:.3f}"
            for k, v in row.items())
            + f" comps={topo.get('components')} genus={topo.get('genus')} "
              f"closed={topo.get('closed')} vol={vol[1] / (len(P) * q.H ** 3):.3f}·N h³")
    report("input", V)
    if a.steps > 0:
        N = qm.vertex_normals(Vs, Fs)
        X = V + coarse_correction(Vs, N, a.coarse * R, a.steps, a.rho * R, a.alpha, a.rho_min * R,
                                  at=V)
        if a.fine_after:
            rows = np.concatenate([F[:, 0], F[:, 1], F[:, 2], F[:, 1], F[:, 2], F[:, 0]])
            cols = np.concatenate([F[:, 1], F[:, 2], F[:, 0], F[:, 0], F[:, 1], F[:, 2]])
            W = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(V), len(V))).tocsr()
            W.data[:] = 1.0
            X = chebyshev_lowpass(X, W, a.fine_after)
        X = project(X, V, P, a.r_in * R, a.r_out * R, a.lim * 0.5 * R)
        report(f"C{a.coarse:g}x{a.steps}" + (f"q{a.rho:g}" if a.rho else "") + (f"a{a.alpha:g}" if a.alpha else "") + (f"b{a.beta:g}" if a.beta else "") + (f"p{a.power:g}" if a.power != 1 else ""), X)


if __name__ == "__main__":
    main()
