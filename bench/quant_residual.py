#!/usr/bin/env python3
"""quant_residual.py — the rigid-motion residual a position grid would cost, without a rebuild.

Runs bench/quality.py's translate scene with BUILD's surfstream (zb05 and sph), then snaps the
exported vertices to candidate grids — the lattice-aligned step dx/N (lattice planes exact) and
the largest power of two <= dx/D — and prints quality_metrics.rigid_residual for each, in r.
The source cache's own grid must be finer than the candidates (main's dx/294.9 is).

  /usr/bin/python3 bench/quant_residual.py [--build DIR] [--exact 64,80,128] [--pow2 64,128]
"""
import argparse, os, sys, tempfile, types
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import quality as Q  # noqa: E402
import quality_metrics as qm  # noqa: E402

ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
ap.add_argument("--build", default=os.path.join(Q.REPO, "build", "release"))
ap.add_argument("--exact", default="64,80,96,128")
ap.add_argument("--pow2", default="64,128")
ap.add_argument("--tmp", default="/dev/shm" if os.access("/dev/shm", os.W_OK) else None)
a = ap.parse_args()
run = Q.Runner(types.SimpleNamespace(build=a.build, threads=2, extra="", quick=False,
                                     tmp=tempfile.mkdtemp(dir=a.tmp)))
scene = Q.make_scenes(False)["translate"]
methods = dict(Q.METHODS)
r = scene["r"]
dx = 0.5 * r  # Q.COMMON's --cell-size 0.5; the anchor is the world origin
grids = [("as written", None)]
grids += [(f"pow2 <= dx/{d}", 2.0 ** np.floor(np.log2(dx / float(d)))) for d in a.pow2.split(",") if d]
grids += [(f"exact dx/{n}", dx / float(n)) for n in a.exact.split(",") if n]
for m in ("zb05", "sph"):
    meshes, *_ = run.run(dict(name=m, tool="surfstream", args=Q.COMMON + methods[m]), "translate", scene)
    for label, step in grids:
        ms = meshes if step is None else [
            ((np.round(V.astype(np.float64) / step) * step).astype(np.float32).astype(np.float64), F)
            for V, F in meshes]
        res, _ = qm.rigid_residual(ms, scene["motions"], stride=4)
        print(f"{m:5s} {label:16s} rigid residual {res / r:.5f} r", flush=True)
