#!/usr/bin/env python3
"""--sharp-gradients grid vs field (issue 24): Hermite normals of Extended Marching Cubes from the
node grid or from the method's analytic gradient (zb05), on a particle block (scene:block, spacing
2 r), free and resting in a --boundary box (floor and two walls at −r).

Per run: the dihedral angle across the mesh edges that lie on the block's free creases (median,
p10; 90° is the true crease), the RMS distance (in Δx) of the vertices within 1.5 Δx of a free
crease to the ideal box (its faces where the flat parts of the mesh lie: the median coordinate of
the vertices on each face's middle), with the box the wall-contact crease angles too, and the
wall time (--threads 1, best of REPEAT).
Usage: bench/sharp_gradients.py SURFSTREAM WORKDIR [N=8000] [REPEAT=3]"""
import os, subprocess, sys, time
import numpy as np
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from boundary_gap import read_ply

R = 0.01
DX = 0.5 * R

def run(exe, out, n, extra, repeat):
    ply = out + '.ply'
    best = 1e9
    for _ in range(repeat):
        t0 = time.time()
        subprocess.run([exe, 'reconstruct', 'scene:block:%d' % n, '-r', str(R), '-o', out,
                        '--overwrite', '--quiet', '--threads', '1', '--merged', ply] + extra,
                       check=True)
        best = min(best, time.time() - t0)
    v, f = read_ply(ply)
    return v, f, best

def face_normals(v, f):
    t = v[f]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    return n / (np.linalg.norm(n, axis=1)[:, None] + 1e-30)

def measure(v, f, walls):
    """walls: the axes whose low side is a wall (at −r)."""
    lo, hi = v.min(0), v.max(0)
    mid = 0.5 * (lo + hi)
    # The ideal box: per face, the median coordinate of the vertices in its middle third.
    box_lo, box_hi = lo.copy(), hi.copy()
    for a in range(3):
        o = [b for b in range(3) if b != a]
        inner = np.all(np.abs(v[:, o] - mid[o]) < (hi[o] - lo[o]) / 6, axis=1)
        for side in (0, 1):
            w = hi[a] if side else lo[a]
            sel = inner & (np.abs(v[:, a] - w) < 1.0 * DX)
            if side: box_hi[a] = np.median(v[sel, a])
            else: box_lo[a] = np.median(v[sel, a])
    # Free creases: box edges between two faces that are not walls.
    def dist_to_box(p):
        c, h = 0.5 * (box_lo + box_hi), 0.5 * (box_hi - box_lo)
        e = np.abs(p - c) - h
        out = np.linalg.norm(np.maximum(e, 0), axis=1)
        return np.where(out > 0, out, e.max(1))
    def near_free_crease(p, tol):
        near = []
        for a in range(3):
            for sa in (0, 1):
                if sa == 0 and a in walls: continue
                wa = box_hi[a] if sa else box_lo[a]
                for b in range(a + 1, 3):
                    for sb in (0, 1):
                        if sb == 0 and b in walls: continue
                        wb = box_hi[b] if sb else box_lo[b]
                        c = [x for x in range(3) if x not in (a, b)][0]
                        near.append((np.abs(p[:, a] - wa) < tol) & (np.abs(p[:, b] - wb) < tol) &
                                    (p[:, c] > box_lo[c] + 3 * DX) & (p[:, c] < box_hi[c] - 3 * DX))
        return np.any(near, axis=0)
    vsel = near_free_crease(v, 1.5 * DX)
    rms = float(np.sqrt(np.mean(dist_to_box(v[vsel]) ** 2)) / DX)
    n = face_normals(v, f)
    # Dihedral angles across mesh edges whose midpoint lies within 0.5 Δx of a free crease.
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    tri = np.tile(np.arange(len(f)), 3)
    key = np.minimum(e[:, 0], e[:, 1]) * (len(v) + 1) + np.maximum(e[:, 0], e[:, 1])
    order = np.argsort(key, kind='stable')
    k, t = key[order], tri[order]
    pair = np.nonzero(k[1:] == k[:-1])[0]
    ta, tb = t[pair], t[pair + 1]
    ed = e[order][pair]
    midp = 0.5 * (v[ed[:, 0]] + v[ed[:, 1]])
    esel = near_free_crease(midp, 0.75 * DX)
    ang = np.degrees(np.arccos(np.clip(np.sum(n[ta] * n[tb], axis=1), -1, 1)))
    # Only the edge carrying the turn: the largest angle per crease neighbourhood is what a
    # renderer sees; report the distribution of the angles above 30° (the feature edges).
    crease = np.sort(ang[esel & (ang > 30)])
    # Wall contact: edges between a triangle on a wall plane and one off it.
    wall = np.zeros(len(f), bool)
    for a in walls:
        wall |= np.all(np.abs(v[f][:, :, a] + R) < 0.05 * DX, axis=1)
    wsel = wall[ta] != wall[tb]
    wc = np.sort(ang[wsel])
    q = lambda x, p: float(x[int(len(x) * p)]) if len(x) else float('nan')
    return dict(rms=rms, nv=int(vsel.sum()), crease_med=q(crease, 0.5), crease_p10=q(crease, 0.1),
                crease_n=int(len(crease)), wall_med=q(wc, 0.5), wall_p10=q(wc, 0.1), wall_n=int(len(wc)))

def main():
    exe, work = sys.argv[1:3]
    n = int(sys.argv[3]) if len(sys.argv) > 3 else 8000
    repeat = int(sys.argv[4]) if len(sys.argv) > 4 else 3
    os.makedirs(work, exist_ok=True)
    box = ['--boundary', 'box:-0.01,-0.01,-0.01,1,1,1']
    for scene, extra0, walls in (('free', [], ()), ('in box', box, (0, 1, 2))):
        for name, extra in (('plain MC', []), ('sharp grid', ['--sharp-features']),
                            ('sharp field', ['--sharp-features', '--sharp-gradients', 'field'])):
            out = os.path.join(work, 'c_%s_%s' % (scene.replace(' ', ''), name.replace(' ', '_')))
            v, f, secs = run(exe, out, n, extra0 + extra, repeat)
            m = measure(v, f, walls)
            print('%-7s %-12s crease median %5.1f p10 %5.1f (%4d edges)  RMS %.4f dx (%5d v)  '
                  'wall crease median %5.1f p10 %5.1f (%4d)  %.2f s  %d tris' %
                  (scene, name, m['crease_med'], m['crease_p10'], m['crease_n'], m['rms'], m['nv'],
                   m['wall_med'], m['wall_p10'], m['wall_n'], secs, len(f)), flush=True)

if __name__ == '__main__':
    main()
