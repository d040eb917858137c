#!/usr/bin/env python3
"""Gap at the tank walls with and without --boundary (issue 24) on the shared dam break.

The tank's inner box is the union of the particle bounding boxes over the shared frames,
enlarged by r. For each frame and option set: reconstruct (zb05, defaults), export the welded
mesh and measure the mean distance (in r) of the liquid's wall-facing vertices (corners of
triangles within 3 r of a wall plane whose normal points into the wall, cos > 0.7) to the wall
planes the liquid touches, and the wall time.
Usage: [RENDER_DIR=docs/quality] bench/boundary_gap.py SURFSTREAM DATA_DIR WORKDIR [frame ...]"""
import gzip, json, os, subprocess, sys, time
import numpy as np

def read_bgeo(path):
    b = gzip.open(path).read()
    n = int.from_bytes(b[9:13], 'big')
    rec = np.frombuffer(b[102:102 + 36 * n], dtype='>f4').reshape(n, 9)
    return rec[:, :3].astype(np.float64)

def read_ply(p):
    f = open(p, 'rb'); h = b''
    while True:
        l = f.readline(); h += l
        if l.strip() == b'end_header': break
    hs = h.decode()
    nv = int(hs.split('element vertex ')[1].split()[0]); nf = int(hs.split('element face ')[1].split()[0])
    props = [l.split()[-1] for l in hs.splitlines() if l.startswith('property float')]
    v = np.frombuffer(f.read(4 * len(props) * nv), dtype='<f4').reshape(nv, len(props))[:, :3].astype(float)
    dt = np.dtype([('n', 'u1'), ('i', '<u4', 3)])
    fa = np.frombuffer(f.read(13 * nf), dtype=dt)['i'].astype(np.int64)
    return v, fa

def wall_gap(v, f, lo, hi, r):
    t = v[f]; n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None] + 1e-30
    c = t.mean(axis=1); d = []
    for a in range(3):
        for side, w in ((-1, lo[a]), (1, hi[a])):
            dist = (c[:, a] - w) * -side          # ≥ 0 inside the tank
            sel = (dist < 3 * r) & (n[:, a] * side > 0.7)
            if sel.sum() < 10: continue
            d.append(np.abs(t[sel][:, :, a] - w).ravel())
    d = np.concatenate(d) if d else np.array([np.nan])
    return float(d.mean() / r), int(d.size), float(np.mean(d < 0.05 * 0.5 * r))

def main():
    exe, data, work = sys.argv[1:4]
    frames = [int(x) for x in sys.argv[4:]] or [1, 36]
    render_dir = os.environ.get('RENDER_DIR')
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    r = 0.009
    files = sorted(p for p in os.listdir(data) if p.endswith('.bgeo'))
    lo = np.full(3, np.inf); hi = np.full(3, -np.inf)
    for p in files:
        x = read_bgeo(os.path.join(data, p)); lo = np.minimum(lo, x.min(0)); hi = np.maximum(hi, x.max(0))
    lo -= r; hi += r
    box = 'box:' + ','.join('%.6f' % x for x in list(lo) + list(hi))
    print('tank inner box', box)
    os.makedirs(work, exist_ok=True)
    rows = []
    for fr in frames:
        src = os.path.join(data, 'frame_%03d.bgeo' % fr)
        for name, extra in (('plain', []), ('boundary', ['--boundary', box]),
                            ('boundary+sharp', ['--boundary', box, '--sharp-features'])):
            out = os.path.join(work, 'c_%d_%s' % (fr, name.replace('+', '_')))
            ply = out + '.ply'
            t0 = time.time()
            subprocess.run([exe, 'reconstruct', src, '-r', str(r), '-o', out, '--overwrite', '--quiet',
                            '--threads', '2', '--merged', ply] + extra, check=True)
            secs = time.time() - t0
            v, f = read_ply(ply)
            gap, nv, on = wall_gap(v, f, lo, hi, r)
            rows.append((fr, name, gap, nv, on, secs, len(f)))
            print('frame %d %-15s gap %.3f r over %d wall-facing vertices (%.2f on the wall), '
                  '%.2f s, %d triangles' % rows[-1])
            if render_dir and fr == frames[-1] and name != 'boundary':
                import quality_render as qr
                img = qr.render(v, f, eye=(1.2, -0.45, 1.3), target=(1.75, 0.05, 0.35),
                                size=(480, 320))  # from below the floor and outside the front wall
                qr.save_png(os.path.join(render_dir, 'boundary_%s.png' % name.replace('+', '_')), img)
    json.dump({'box': box, 'rows': rows}, open(os.path.join(work, 'boundary_gap.json'), 'w'), indent=1)

if __name__ == '__main__':
    main()
