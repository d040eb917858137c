#!/usr/bin/python3
"""Where are the bumps of a surface of the jittered lattice sphere (bench/quality.py "sphere")?

Reconstructs the sphere with a surfstream recipe and splits the radial deviation d(v) of every
welded vertex from its mean into scales: the mean of d over equal-area direction bins (z = cos θ
× azimuth) of side ρ (1, 2, 4, 8, 16 r) is the part longer than ρ; the std of the difference of
consecutive scales tells which wavelengths hold the bumps. It also reports what the envelope
band allows: per vertex direction the radii [a, b] outside the last inner sphere (r_in) on the
ray and inside the outer union (r_out), and the bias and bumps of the volume-equivalent sphere
clamped into [a, b] (a smooth surface the band admits). Figures: docs/methods.md.

  /usr/bin/python3 bench/bump_spectrum.py [--build build/release] [-- recipe args...]
"""
import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import quality as q  # noqa: E402
import quality_metrics as qm  # noqa: E402


def band_interval(P, dirs, r_in, r_out, R0, span):
    """Per direction u: [a, b] of radii t in R0 ± span (sampled every 0.02 r): a = just outside
    the last inner sphere (radius r_in) the ray meets, b = the last radius before the ray leaves
    the union of the outer spheres (radius r_out) beyond a."""
    tree = cKDTree(P)
    ts = np.arange(R0 - span, R0 + span, 0.02 * q.R)
    a = np.full(len(dirs), np.nan)
    b = np.full(len(dirs), np.nan)
    for k0 in range(0, len(dirs), 20000):
        u = dirs[k0:k0 + 20000]
        pts = u[:, None, :] * ts[None, :, None]
        d, _ = tree.query(pts.reshape(-1, 3))
        inner = (d < r_in).reshape(len(u), len(ts))
        outer = (d > r_out).reshape(len(u), len(ts))
        for i in range(len(u)):
            hit = np.nonzero(inner[i])[0]
            j = hit[-1] + 1 if len(hit) else 0  # outside the last inner sphere on the ray
            far = np.nonzero(outer[i, j:])[0]
            k = j + far[0] - 1 if len(far) else len(ts) - 1
            if j < len(ts) and k >= j:
                a[k0 + i], b[k0 + i] = ts[j], ts[k]
    return a, b


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default=os.path.join(q.REPO, "build", "release"))
    ap.add_argument("--r-in", type=float, default=0.5)
    ap.add_argument("--r-out", type=float, default=2.0)
    ap.add_argument("--mesh", default="", help="analyse this welded PLY instead of running")
    ap.add_argument("--radius-h", type=float, default=12.5,
                    help="ball radius in spacings h = 2 r (12.5: bench/quality.py sphere; 25: "
                         "its ball50, issue #17's R = 50 r)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-band", action="store_true", help="skip the envelope band (slow: "
                    "minutes on the R = 50 r ball)")
    ap.add_argument("args", nargs="*")
    a = ap.parse_args()
    P = q.ball_points(a.radius_h, 0.2, seed=a.seed)
    R, H = q.R, q.H
    rv = np.cbrt(3 * len(P) * H ** 3 / (4 * np.pi))
    work = tempfile.mkdtemp(prefix="bumps.", dir="/dev/shm")
    if a.mesh:
        mesh = a.mesh
    else:
        pf = os.path.join(work, "ball.ply")
        qm.write_ply_particles(pf, P, np.arange(len(P)))
        ss = os.path.join(a.build, "surfstream")
        subprocess.run([ss, "reconstruct", pf, "-o", work + "/c", "-r", str(R), "--quiet",
                        "--overwrite", "--kernel-radius", "4", "--cell-size", "0.5"] + a.args,
                       check=True)
        mesh = work + "/m.ply"
        subprocess.run([ss, "export", work + "/c", "-o", mesh], check=True)
    V, F = qm.read_ply_mesh(mesh)
    rad = np.linalg.norm(V, axis=1)
    print(f"vertices {len(V)}  bias {(rad.mean() - rv) / R:+.3f} r  bumps {rad.std() / R:.3f} r"
          f"  (R_ve {rv / R:.2f} r, max |p|+r_in {(np.linalg.norm(P, axis=1).max()) / R + a.r_in:.2f} r)")
    d = rad - rad.mean()
    # scale split: means of d over equal-area direction bins of side ~rho (z = cos θ × φ)
    u = V / rad[:, None]
    phi = np.arctan2(u[:, 1], u[:, 0])
    prev, prev_rho = d, 0
    for rho in (1, 2, 4, 8, 16, 32):
        n = max(1, int(round(np.pi * rv / (rho * R))))  # bins along a meridian
        iz = np.minimum(((u[:, 2] + 1) / 2 * n).astype(int), n - 1)
        ip = np.minimum(((phi + np.pi) / (2 * np.pi) * 2 * n).astype(int), 2 * n - 1)
        key = iz * 2 * n + ip
        sums = np.bincount(key, d, 4 * n * n)
        cnt = np.maximum(np.bincount(key, None, 4 * n * n), 1)
        sm = (sums / cnt)[key]
        print(f"  scale {prev_rho:>2}-{rho:>2} r: std {(prev - sm).std() / R:.3f} r")
        prev, prev_rho = sm, rho
    print(f"  longer than 32 r: std {prev.std() / R:.3f} r")
    u = V / rad[:, None]
    zc = u[:, 2]
    for lo_z, hi_z in ((0.95, 1.0), (0.6, 0.8), (0.5, 0.6)):
        m = (np.abs(zc) >= lo_z) & (np.abs(zc) < hi_z)
        print(f"  |cos θ| in [{lo_z},{hi_z}): mesh − R_ve {(rad[m] - rv).mean() / R:+.3f} r"
              f" (std {rad[m].std() / R:.3f} r)")
    if a.no_band:
        return
    lo, hi = band_interval(P, u, a.r_in * R, a.r_out * R, rv, 3 * R)
    ok = ~np.isnan(lo)
    best = np.clip(rv, lo[ok], hi[ok])
    print(f"  band: [a, b] mean [{(lo[ok].mean() - rv) / R:+.3f}, {(hi[ok].mean() - rv) / R:+.3f}] r"
          f" about R_ve; a > R_ve at {np.mean(lo[ok] > rv) * 100:.1f} %, b < R_ve at"
          f" {np.mean(hi[ok] < rv) * 100:.1f} % of directions")
    print(f"  the sphere R_ve clamped into the band: bias {(best.mean() - rv) / R:+.3f} r bumps "
          f"{best.std() / R:.3f} r")
    viol_in = np.maximum(0, lo[ok] - rad[ok]); viol_out = np.maximum(0, rad[ok] - hi[ok])
    print(f"  mesh radius vs band: below a {np.mean(viol_in > 0.01 * R) * 100:.1f} %, above b "
          f"{np.mean(viol_out > 0.01 * R) * 100:.1f} %; distance to a: mean "
          f"{(rad[ok] - lo[ok]).mean() / R:.3f} r std {(rad[ok] - lo[ok]).std() / R:.3f} r")
    # by angle: the deviation of a smooth sphere vs the inner band edge (the staircase)
    zc = u[:, 2]
    for lo_z, hi_z in ((0.95, 1.0), (0.6, 0.8), (0.5, 0.6)):
        m = ok & (np.abs(zc) >= lo_z) & (np.abs(zc) < hi_z)
        if m.any():
            print(f"  |cos θ| in [{lo_z},{hi_z}): mesh − R_ve {(rad[m] - rv).mean() / R:+.3f} r"
                  f" (std {rad[m].std() / R:.3f}); a − R_ve {(lo[m] - rv).mean() / R:+.3f} r"
                  f" (std {lo[m].std() / R:.3f})")

if __name__ == "__main__":
    main()
