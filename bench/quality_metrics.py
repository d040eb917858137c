"""quality_metrics.py — the measures of bench/quality.py on welded triangle meshes and particles.

Computes, in world units (the driver divides by r): signed distance to an analytic reference
(ball, torus about the y axis, axis-aligned box) and normal deviation; topology (components,
boundary / non-manifold edges, Euler characteristic); area and volume; flicker of a surface
that should stay fixed (direction bins); rigid-motion residual (point-to-mesh distance after
removing a known motion); area / volume jerk; spurious component blinks (mesh components
against particle clusters tracked by id). Needs numpy and scipy (Debian python3-numpy,
python3-scipy). Cost: O(F log F) per mesh, O(N log N) per particle frame.
Tests: tests/bench/test_quality_metrics.py (known answers for every measure).
"""
import gzip
import struct

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


# ----------------------------------------------------------------------------------------------
# Files
# ----------------------------------------------------------------------------------------------
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}


def read_ply_mesh(path):
    """Binary little-endian triangle PLY (surfstream export, openvdb_peer) -> (V float64 (n,3),
    F int64 (m,3)). Vertex properties other than x y z are skipped; faces must be triangles."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    if header[0] != "ply" or "binary_little_endian" not in header[1]:
        raise ValueError(f"{path}: not a binary little-endian PLY")
    elements = []  # (name, count, props)
    for line in header[2:]:
        w = line.split()
        if not w:
            continue
        if w[0] == "element":
            elements.append((w[1], int(w[2]), []))
        elif w[0] == "property":
            elements[-1][2].append(w[1:])
    off = end
    V = np.zeros((0, 3))
    F = np.zeros((0, 3), dtype=np.int64)
    for name, count, props in elements:
        if all(p[0] != "list" for p in props):
            dt = np.dtype([(p[1], "<" + _PLY_TYPES[p[0]]) for p in props])
            arr = np.frombuffer(data, dtype=dt, count=count, offset=off)
            off += dt.itemsize * count
            if name == "vertex":
                V = np.stack([arr["x"], arr["y"], arr["z"]], axis=1).astype(np.float64)
        else:
            if name != "face" or len(props) != 1:
                raise ValueError(f"{path}: unsupported list element {name}")
            _, ct, it, _ = props[0]
            dt = np.dtype([("n", "<" + _PLY_TYPES[ct]), ("i", "<" + _PLY_TYPES[it], 3)])
            arr = np.frombuffer(data, dtype=dt, count=count, offset=off)
            off += dt.itemsize * count
            if count and not np.all(arr["n"] == 3):
                raise ValueError(f"{path}: faces are not all triangles")
            F = arr["i"].astype(np.int64)
    return V, F


def write_ply_mesh(path, V, F):
    """Binary PLY of a triangle mesh (float xyz, uchar/uint faces), as surfstream writes it."""
    V = np.asarray(V, dtype="<f4")
    F = np.asarray(F)
    head = ("ply\nformat binary_little_endian 1.0\n"
            f"element vertex {len(V)}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {len(F)}\nproperty list uchar uint vertex_indices\nend_header\n")
    face = np.zeros(len(F), dtype=[("n", "u1"), ("i", "<u4", 3)])
    face["n"] = 3
    face["i"] = F
    with open(path, "wb") as f:
        f.write(head.encode("ascii"))
        f.write(V.tobytes())
        f.write(face.tobytes())


def write_ply_particles(path, P, ids=None):
    """Binary PLY point cloud (float x y z, optional int id): what surfstream and openvdb_peer
    read (formats/ply_reader.h)."""
    P = np.asarray(P, dtype=np.float64)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if ids is not None:
        fields.append(("id", "<i4"))
    arr = np.zeros(len(P), dtype=fields)
    arr["x"], arr["y"], arr["z"] = P[:, 0], P[:, 1], P[:, 2]
    head = ("ply\nformat binary_little_endian 1.0\ncomment written by bench/quality.py\n"
            f"element vertex {len(P)}\nproperty float x\nproperty float y\nproperty float z\n")
    if ids is not None:
        arr["id"] = ids
        head += "property int id\n"
    head += "end_header\n"
    with open(path, "wb") as f:
        f.write(head.encode("ascii"))
        f.write(arr.tobytes())


def read_bgeo(path):
    """SPlisHSPlasH/partio classic BGEO v5 (gzip) -> (P float64 (n,3), id int64 (n,)).
    Layout: ../shared/data/README.md (36-byte big-endian records from byte 102)."""
    raw = gzip.open(path, "rb").read()
    if raw[:5] != b"Bgeo" + b"V" or struct.unpack(">i", raw[5:9])[0] != 5:
        raise ValueError(f"{path}: not a BGEO v5 file")
    n = struct.unpack(">i", raw[9:13])[0]
    rec = np.frombuffer(raw, dtype=">f4", count=9 * n, offset=102).reshape(n, 9)
    ids = np.frombuffer(raw, dtype=">i4", count=9 * n, offset=102).reshape(n, 9)[:, 4]
    return rec[:, :3].astype(np.float64), ids.astype(np.int64)


# ----------------------------------------------------------------------------------------------
# References: signed distance (positive outside) and outward unit normal
# ----------------------------------------------------------------------------------------------
class Ball:
    def __init__(self, centre, radius):
        self.c, self.R = np.asarray(centre, float), float(radius)

    def sdf(self, P):
        q = P - self.c
        d = np.linalg.norm(q, axis=1)
        n = q / np.maximum(d, 1e-300)[:, None]
        return d - self.R, n

    def volume(self):
        return 4.0 / 3.0 * np.pi * self.R ** 3


class Torus:
    """Around the y axis through c: (sqrt(dx² + dz²) − a)² + dy² = b²."""

    def __init__(self, centre, major, minor):
        self.c, self.a, self.b = np.asarray(centre, float), float(major), float(minor)

    def sdf(self, P):
        q = P - self.c
        rho = np.hypot(q[:, 0], q[:, 2])
        s = self.a / np.maximum(rho, 1e-300)
        t = q - np.stack([q[:, 0] * s, np.zeros_like(rho), q[:, 2] * s], axis=1)
        d = np.linalg.norm(t, axis=1)
        return d - self.b, t / np.maximum(d, 1e-300)[:, None]

    def volume(self):
        return 2.0 * np.pi ** 2 * self.a * self.b ** 2


class Box:
    def __init__(self, lo, hi):
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)

    def sdf(self, P):
        c, half = (self.lo + self.hi) / 2, (self.hi - self.lo) / 2
        p = P - c
        q = np.abs(p) - half
        out = np.maximum(q, 0)
        lo = np.linalg.norm(out, axis=1)
        inside = np.minimum(q.max(axis=1), 0)
        d = lo + inside
        n = np.where((lo > 0)[:, None], np.sign(p) * out / np.maximum(lo, 1e-300)[:, None], 0)
        ax = q.argmax(axis=1)
        nin = np.zeros_like(p)
        nin[np.arange(len(p)), ax] = np.sign(p[np.arange(len(p)), ax])
        return d, np.where((lo > 0)[:, None], n, nin)

    def volume(self):
        return float(np.prod(self.hi - self.lo))


# ----------------------------------------------------------------------------------------------
# Mesh measures
# ----------------------------------------------------------------------------------------------
def _cross(a, b):
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def face_geometry(V, F):
    """Per-face doubled-area normal (a × b), area, centroid."""
    p0, p1, p2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    an = _cross(p1 - p0, p2 - p0)
    return an, 0.5 * np.linalg.norm(an, axis=1), (p0 + p1 + p2) / 3.0


def vertex_normals(V, F):
    """Area-weighted vertex normals (sum of a × b of the faces around each vertex), unit."""
    an, _, _ = face_geometry(V, F)
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], an)
    return N / np.maximum(np.linalg.norm(N, axis=1), 1e-300)[:, None]


def components(V, F):
    """(count, label per vertex (-1 for vertices no triangle uses)) of the triangle graph."""
    n = len(V)
    if len(F) == 0:
        return 0, np.full(n, -1)
    rows = np.concatenate([F[:, 0], F[:, 1]])
    cols = np.concatenate([F[:, 1], F[:, 2]])
    g = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    uniq, lab2 = np.unique(lab[used], return_inverse=True)
    out = np.full(n, -1)
    out[used] = lab2
    return len(uniq), out


def topology(V, F, comps=None):
    """components, boundary / non-manifold edge counts, Euler characteristic, closed, genus
    (sum over components of a closed mesh, else None). comps: components(V, F) if known."""
    ncomp, _ = comps or components(V, F)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e[:, 0] * (len(V) + 1) + e[:, 1], return_counts=True)
    used = len(np.unique(F.ravel())) if len(F) else 0
    chi = int(used - len(counts) + len(F))
    boundary = int(np.sum(counts == 1))
    nonmanifold = int(np.sum(counts > 2))
    closed = boundary == 0 and nonmanifold == 0
    genus = (2 * ncomp - chi) / 2 if closed else None
    return {"components": int(ncomp), "boundary_edges": boundary,
            "nonmanifold_edges": nonmanifold, "euler": chi, "closed": bool(closed),
            "genus": genus}


def area_volume(V, F):
    """Total area and enclosed (signed, divergence theorem) volume."""
    if len(F) == 0:
        return 0.0, 0.0
    Vc = V - V.mean(axis=0)
    p0 = Vc[F[:, 0]]
    an = _cross(Vc[F[:, 1]] - p0, Vc[F[:, 2]] - p0)  # p0·(e1 × e2) = p0·(p1 × p2)
    vol = np.einsum("ij,ij->i", p0, an).sum() / 6.0
    return float(0.5 * np.linalg.norm(an, axis=1).sum()), float(vol)


def component_volumes(V, F):
    """(label per face, volume per component) for the closed components of a mesh."""
    n, lab = components(V, F)
    fl = lab[F[:, 0]]
    c = V.mean(axis=0)
    p0, p1, p2 = V[F[:, 0]] - c, V[F[:, 1]] - c, V[F[:, 2]] - c
    v = np.einsum("ij,ij->i", p0, _cross(p1, p2)) / 6.0
    return fl, np.bincount(fl, weights=v, minlength=n)


def accuracy(V, F, ref):
    """Signed vertex distance to the reference (mean = bias, std = bumps, max |d|) and the RMS
    angle (degrees) between the area-weighted vertex normal and the reference normal at the
    closest point. World units."""
    used = np.unique(F.ravel())
    d, nref = ref.sdf(V[used])
    N = vertex_normals(V, F)[used]
    cosang = np.clip(np.einsum("ij,ij->i", N, nref), -1.0, 1.0)
    ang = np.degrees(np.arccos(cosang))
    return {"mean": float(d.mean()), "std": float(d.std()), "max": float(np.abs(d).max()),
            "rms": float(np.sqrt(np.mean(d * d))), "normal_rms_deg": float(np.sqrt(np.mean(ang ** 2)))}


# ----------------------------------------------------------------------------------------------
# Temporal measures
# ----------------------------------------------------------------------------------------------
def radial_bins(V, F, centre, nz=48, nphi=96):
    """Mean radial distance of the surface per equal-area direction bin (nz bins uniform in
    z = cos θ, nphi in azimuth), area-weighted over face centroids; NaN where a bin is empty."""
    _, area, cen = face_geometry(V, F)
    q = cen - np.asarray(centre, float)
    rad = np.linalg.norm(q, axis=1)
    z = q[:, 2] / np.maximum(rad, 1e-300)
    iz = np.clip(((z + 1) * 0.5 * nz).astype(int), 0, nz - 1)
    phi = np.arctan2(q[:, 1], q[:, 0])
    ip = np.clip(((phi + np.pi) / (2 * np.pi) * nphi).astype(int), 0, nphi - 1)
    b = iz * nphi + ip
    w = np.bincount(b, weights=area, minlength=nz * nphi)
    s = np.bincount(b, weights=area * rad, minlength=nz * nphi)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(w > 0, s / w, np.nan)


def flicker(bins_per_frame):
    """Mean over consecutive frame pairs of the RMS over bins of the change of the mean radial
    distance (bins empty in either frame are left out)."""
    vals = []
    for a, b in zip(bins_per_frame[:-1], bins_per_frame[1:]):
        ok = np.isfinite(a) & np.isfinite(b)
        vals.append(float(np.sqrt(np.mean((b[ok] - a[ok]) ** 2))) if ok.any() else float("nan"))
    return float(np.mean(vals)) if vals else float("nan"), vals


def _closest_on_triangles(P, A, B, C):
    """Closest points on triangles (A, B, C) to P, row by row (Ericson, Real-Time Collision
    Detection §5.1.5), vectorized."""
    ab, ac, ap = B - A, C - A, P - A
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = P - B
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = P - C
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(invalid="ignore", divide="ignore"):
        den = 1.0 / (va + vb + vc)
        v, w = vb * den, vc * den
        out = A + ab * v[:, None] + ac * w[:, None]  # interior
        # edges
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        out = np.where(m[:, None], B + (C - B) * t[:, None], out)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t = d2 / (d2 - d6)
        out = np.where(m[:, None], A + ac * t[:, None], out)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t = d1 / (d1 - d3)
        out = np.where(m[:, None], A + ab * t[:, None], out)
    # vertices
    out = np.where(((d6 >= 0) & (d5 <= d6))[:, None], C, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[:, None], B, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[:, None], A, out)
    return out


def point_mesh_distance(Q, V, F, k=12):
    """Unsigned distance from each point of Q to the mesh (V, F): exact distance to the k
    triangles with the nearest centroids (the triangles are small against the distances
    measured, so the closest triangle is among them)."""
    _, _, cen = face_geometry(V, F)
    k = min(k, len(F))
    tree = cKDTree(cen)
    _, idx = tree.query(Q, k=k)
    idx = idx.reshape(len(Q), k)
    best = np.full(len(Q), np.inf)
    for j in range(k):
        t = F[idx[:, j]]
        cp = _closest_on_triangles(Q, V[t[:, 0]], V[t[:, 1]], V[t[:, 2]])
        best = np.minimum(best, np.linalg.norm(Q - cp, axis=1))
    return best


def rigid_residual(meshes, motions, stride=1):
    """RMS distance between consecutive surfaces after removing the known motion:
    motions[i] maps frame i's points to frame i+1 (a function on (n,3) arrays). Both
    directions (frame i moved onto i+1 and frame i+1 moved back) enter the RMS of each pair,
    from every stride-th vertex; returns (mean over pairs, per-pair values)."""
    vals = []
    for i in range(len(meshes) - 1):
        (V0, F0), (V1, F1) = meshes[i], meshes[i + 1]
        fwd, inv = motions[i]
        d1 = point_mesh_distance(fwd(V0[np.unique(F0.ravel())[::stride]]), V1, F1)
        d2 = point_mesh_distance(inv(V1[np.unique(F1.ravel())[::stride]]), V0, F0)
        d = np.concatenate([d1, d2])
        vals.append(float(np.sqrt(np.mean(d * d))))
    return float(np.mean(vals)), vals


def jerk(values):
    """Mean over t of |A(t+1) − 2A(t) + A(t−1)| / A(t) (needs 3 frames; NaN otherwise)."""
    a = np.asarray(values, float)
    if len(a) < 3:
        return float("nan")
    return float(np.mean(np.abs(a[2:] - 2 * a[1:-1] + a[:-2]) / a[1:-1]))


# ----------------------------------------------------------------------------------------------
# Blinks
# ----------------------------------------------------------------------------------------------
def particle_clusters(P, support):
    """Cluster label per particle: connected components of 'closer than support'."""
    n = len(P)
    pairs = cKDTree(P).query_pairs(support, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def mesh_components_per_cluster(V, F, P, cluster, comps=None):
    """Number of mesh components touching each particle cluster: a component maps to the
    clusters of the particles nearest to its vertices (every vertex of a particle surface lies
    within the kernel support of its particles); a component bridging two clusters counts for
    both. comps: components(V, F) if known."""
    ncl = int(cluster.max()) + 1 if len(cluster) else 0
    out = np.zeros(ncl, dtype=np.int64)
    nc, lab = comps or components(V, F)
    if nc == 0:
        return out
    used = lab >= 0
    _, nearest = cKDTree(P).query(V[used], k=1)
    key = np.unique(lab[used].astype(np.int64) * ncl + cluster[nearest])
    np.add.at(out, key % ncl, 1)
    return out


def _stable_links(ids0, cl0, ids1, cl1, keep=0.95):
    """Map cluster -> cluster between two frames where the pair shares >= keep of the larger
    one's particles (by id): the same cluster, neither split nor merged."""
    o0, o1 = np.argsort(ids0), np.argsort(ids1)
    common, i0, i1 = np.intersect1d(ids0[o0], ids1[o1], assume_unique=True, return_indices=True)
    a, b = cl0[o0][i0], cl1[o1][i1]
    n1 = int(cl1.max()) + 1
    uniq, cnt = np.unique(a.astype(np.int64) * n1 + b, return_counts=True)
    s0, s1 = np.bincount(cl0), np.bincount(cl1)
    ka, kb = uniq // n1, uniq % n1
    ok = cnt >= keep * np.maximum(s0[ka], s1[kb])
    return dict(zip(ka[ok].tolist(), kb[ok].tolist()))


def blinks(frames, support, max_run=2, clusters=None, comps=None):
    """Spurious component blinks over a sequence. frames: list of (P, ids, V, F). For every
    particle cluster tracked by id through frames t-1 .. t+L (L <= max_run) without splitting
    or merging, a blink is a run of L frames whose count of mesh components differs from the
    (equal) counts at t-1 and t+L; it counts max |difference| over the run. Real splits and
    merges of clusters break the track and are not counted. clusters: the frames' particle
    cluster labels when already computed (particle_clusters); comps: the meshes' components().
    Returns (total, list of events (frame t, run length L, cluster size))."""
    cls = clusters or [particle_clusters(P, support) for P, _, _, _ in frames]
    comps = comps or [None] * len(frames)
    counts = [mesh_components_per_cluster(V, F, P, c, k)
              for (P, _, V, F), c, k in zip(frames, cls, comps)]
    links = [_stable_links(frames[t][1], cls[t], frames[t + 1][1], cls[t + 1])
             for t in range(len(frames) - 1)]
    total, events = 0, []
    T = len(frames)
    for t in range(1, T - 1):
        for L in range(1, max_run + 1):
            if t + L >= T:
                break
            for k0 in links[t - 1].keys():
                chain = [k0]
                for s in range(t - 1, t + L):
                    nxt = links[s].get(chain[-1])
                    if nxt is None:
                        break
                    chain.append(nxt)
                if len(chain) != L + 2:
                    continue
                n = [int(counts[t - 1 + i][k]) for i, k in enumerate(chain)]
                if n[0] == n[-1] and all(x != n[0] for x in n[1:-1]):
                    total += max(abs(x - n[0]) for x in n[1:-1])
                    events.append((t, L, int(np.sum(cls[t - 1] == k0))))
    return total, events
