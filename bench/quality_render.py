"""quality_render.py — headless pictures for docs/quality.md: a numpy z-buffer renderer (shaded
close-ups of welded meshes, PNG through matplotlib) and the dam-break / wobble plots.

The renderer splats each triangle as a barycentric grid of samples dense enough to cover its
pixels (finer for larger triangles), keeps the nearest sample per pixel, shades it with the
interpolated vertex normal (one key light, ambient, a little specular) and averages 2×2
supersamples. No GPU, GL or display needed. Cost: O(samples log samples), ~1-3 s for a
close-up of a 3M-triangle frame.
"""
import numpy as np

import quality_metrics as qm


def look_at(eye, target, up=(0, 1, 0)):
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    return eye, np.stack([s, u, -f])  # rows: camera x, y, z (looking down -z)


def render(V, F, eye, target, up=(0, 1, 0), fov_deg=30.0, size=(360, 270), ss=2,
           colour=(0.62, 0.72, 0.86)):
    """RGB image (h, w, 3) float in [0, 1] of the mesh seen from eye towards target."""
    W, H = size[0] * ss, size[1] * ss
    eye, Rc = look_at(eye, target, up)
    Pc = (V - eye) @ Rc.T
    z = -Pc[:, 2]
    foc = 0.5 * H / np.tan(np.radians(fov_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        px = W / 2 + foc * Pc[:, 0] / z
        py = H / 2 - foc * Pc[:, 1] / z
    # keep faces in front of the camera and (partly) inside the image
    fz, fx, fy = z[F], px[F], py[F]
    keep = (fz > 1e-9).all(1) & (fx.max(1) >= 0) & (fx.min(1) < W) & (fy.max(1) >= 0) & \
           (fy.min(1) < H)
    F = F[keep]
    N = qm.vertex_normals(V, F)  # from the faces in view (the others are not drawn)
    fx, fy = px[F], py[F]
    ext = np.maximum(np.ptp(fx, axis=1), np.ptp(fy, axis=1))
    nsub = np.clip(np.ceil(ext * 1.1).astype(int), 1, 96)
    pid_all, depth_all, nrm_all = [], [], []
    Nc = N @ Rc.T  # normals in camera space
    for n in np.unique(nsub):
        sel = F[nsub == n]
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        m = (i + j) <= n
        a, b = i[m] / n, j[m] / n
        c = 1 - a - b
        w = np.stack([c, a, b], 1)  # (k, 3) barycentric weights

        def interp(attr):  # attr (nv, d) -> (faces, k, d)
            return np.einsum("kv,fvd->fkd", w, attr[sel])
        p = interp(np.stack([px, py, z], 1)).reshape(-1, 3)
        nn = interp(Nc).reshape(-1, 3)
        xi, yi = np.floor(p[:, 0]).astype(np.int64), np.floor(p[:, 1]).astype(np.int64)
        ok = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
        pid_all.append(yi[ok] * W + xi[ok])
        depth_all.append(p[ok, 2])
        nrm_all.append(nn[ok])
    img = np.empty((H * W, 3))
    yy = np.repeat(np.linspace(1.0, 0.86, H), W)
    img[:] = np.stack([yy, yy, yy * 1.0], 1)  # background: light grey gradient
    if pid_all:
        pid, depth, nrm = np.concatenate(pid_all), np.concatenate(depth_all), np.concatenate(nrm_all)
        order = np.lexsort((depth, pid))
        pid, nrm = pid[order], nrm[order]
        first = np.ones(len(pid), bool)
        first[1:] = pid[1:] != pid[:-1]
        pid, nrm = pid[first], nrm[first]
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1), 1e-12)[:, None]
        nrm[nrm[:, 2] < 0] *= -1  # back faces shaded like front faces
        light = np.array([-0.45, 0.65, 0.62])
        light /= np.linalg.norm(light)
        half = light + np.array([0, 0, 1.0])
        half /= np.linalg.norm(half)
        diff = np.clip(nrm @ light, 0, 1)
        spec = np.clip(nrm @ half, 0, 1) ** 48
        col = np.asarray(colour)[None, :] * (0.22 + 0.78 * diff[:, None]) + 0.35 * spec[:, None]
        img[pid] = np.clip(col, 0, 1)
    img = img.reshape(H, W, 3)
    return img.reshape(size[1], ss, size[0], ss, 3).mean(axis=(1, 3))


def save_png(path, img):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    plt.imsave(path, (np.clip(img, 0, 1) * 255).astype(np.uint8))


# Close-up views (world units of the scenes; the same view for every method).
VIEWS = {
    # the jittered sphere (radius 12.5 h = 0.25 at r = 0.01): its upper-left quarter
    "sphere": dict(eye=(-0.45, 0.5, 0.55), target=(-0.06, 0.08, 0.05), fov_deg=34.0),
    # dam break frame 36: the splash of the wave against the wall (r = 0.009)
    "dambreak": dict(eye=(0.2, 1.5, 2.8), target=(-1.25, 0.75, 0.0), fov_deg=30.0),
}


def finish_sequence_axes(plt, fig, ax, path):
    """Titles, grid and legend of the three sequence panels; writes the figure."""
    ax[0].set(title="dam break: area / area(32)", xlabel="frame")
    ax[1].set(title="dam break: |A(t+1) − 2A(t) + A(t−1)| / A(t)  [%]", xlabel="frame")
    ax[2].set(title="wobbling sphere: flicker per frame pair [r]", xlabel="frame pair")
    for x in ax:
        x.grid(alpha=0.3)
    ax[0].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_sequences(rows, path):
    """Area over the dam-break frames (relative to the first) and its frame-to-frame second
    difference, and the wobbling sphere's flicker per frame pair, one line per recipe."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    db = [r for r in rows if r["scene"] == "dambreak" and "area" in r]
    wb = [r for r in rows if r["scene"] == "wobble" and "flicker_pairs_r" in r]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8), dpi=80)
    for r in db:
        a = np.asarray(r["area"])
        t = np.arange(32, 32 + len(a))
        style = "--" if r["smoothing"] != "none" else "-"
        ax[0].plot(t, a / a[0], style, label=r["recipe"], lw=1.2)
        if len(a) >= 3:
            ax[1].plot(t[1:-1], 100 * np.abs(a[2:] - 2 * a[1:-1] + a[:-2]) / a[1:-1], style,
                       lw=1.2)
    for r in wb:
        style = "--" if r["smoothing"] != "none" else "-"
        ax[2].plot(np.arange(len(r["flicker_pairs_r"])) + 0.5, r["flicker_pairs_r"], style,
                   lw=1.2, label=r["recipe"])
    finish_sequence_axes(plt, fig, ax, path)


def plot_temporal(rows, path):
    """--temporal against the same recipe without it: dam-break area, its second difference and
    the wobbling sphere's flicker per frame pair (solid: without, dashed: with)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    bases = list(dict.fromkeys(r["recipe"][:-len("+temporal")] for r in rows
                               if r["recipe"].endswith("+temporal")))
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8), dpi=80)
    for i, b in enumerate(bases):
        c = f"C{i}"
        for name, style in ((b, "-"), (b + "+temporal", "--")):
            for r in rows:
                if r["recipe"] != name:
                    continue
                if r["scene"] == "dambreak" and "area" in r:
                    a = np.asarray(r["area"])
                    t = np.arange(32, 32 + len(a))
                    ax[0].plot(t, a / a[0], style, color=c, label=name, lw=1.2)
                    ax[1].plot(t[1:-1], 100 * np.abs(a[2:] - 2 * a[1:-1] + a[:-2]) / a[1:-1],
                               style, color=c, lw=1.2)
                if r["scene"] == "wobble" and "flicker_pairs_r" in r:
                    ax[2].plot(np.arange(len(r["flicker_pairs_r"])) + 0.5, r["flicker_pairs_r"],
                               style, color=c, lw=1.2, label=name)
    finish_sequence_axes(plt, fig, ax, path)
