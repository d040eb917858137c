#!/usr/bin/python3
"""Known-answer tests of bench/quality_metrics.py (run by ctest as bench_quality_metrics).
Every measure on inputs whose value is known exactly: an icosphere whose vertices lie on the
sphere (bias 0, bumps 0), the same mesh translated / rotated (rigid residual 0), a bump of known
height, a static sequence (flicker 0), one lost component for one frame (one blink), a real
merge (no blink). Prints SKIP and exits 0 when numpy/scipy are missing (ctest shows it)."""
import os
import sys
import unittest

try:
    import numpy as np
    import scipy  # noqa: F401
except ImportError as e:  # visible skip (SKIP_REGULAR_EXPRESSION in bench/CMakeLists.txt)
    print(f"SKIP: {e} (install python3-numpy python3-scipy: scripts/quickstart.sh)")
    sys.exit(0)

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "bench"))
import quality_metrics as qm  # noqa: E402


def icosphere(level=3, radius=1.0, centre=(0.0, 0.0, 0.0)):
    """Subdivided icosahedron, vertices projected onto the sphere (outward winding)."""
    t = (1 + 5 ** 0.5) / 2
    V = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t),
         (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    F = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    V = [np.array(v, float) / np.linalg.norm(v) for v in V]
    for _ in range(level):
        mid, nf = {}, []

        def m(a, b):
            k = (min(a, b), max(a, b))
            if k not in mid:
                p = V[a] + V[b]
                V.append(p / np.linalg.norm(p))
                mid[k] = len(V) - 1
            return mid[k]
        for a, b, c in F:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        F = nf
    return np.array(V) * radius + np.asarray(centre), np.array(F, dtype=np.int64)


def torus_mesh(a=3.0, b=1.0, n=64, m=32):
    u, v = np.meshgrid(np.arange(n) * 2 * np.pi / n, np.arange(m) * 2 * np.pi / m, indexing="ij")
    rho = a + b * np.cos(v)
    V = np.stack([rho * np.cos(u), b * np.sin(v), rho * np.sin(u)], axis=-1).reshape(-1, 3)
    idx = np.arange(n * m).reshape(n, m)
    i0, i1 = idx, np.roll(idx, -1, axis=0)
    j0, j1 = i0, np.roll(i0, -1, axis=1)
    k1 = np.roll(i1, -1, axis=1)
    F = np.concatenate([np.stack([j0, j1, k1], -1).reshape(-1, 3),
                        np.stack([j0, k1, i1], -1).reshape(-1, 3)])
    return V, F


class Metrics(unittest.TestCase):
    def test_icosphere_bias_bumps_zero(self):
        V, F = icosphere(4, radius=2.5, centre=(0.3, -0.2, 0.1))
        acc = qm.accuracy(V, F, qm.Ball((0.3, -0.2, 0.1), 2.5))
        self.assertLess(abs(acc["mean"]), 1e-12)
        self.assertLess(acc["std"], 1e-12)
        self.assertLess(acc["max"], 1e-12)
        self.assertLess(acc["normal_rms_deg"], 1.0)  # faceted normals of a level-4 sphere
        topo = qm.topology(V, F)
        self.assertEqual(topo["components"], 1)
        self.assertTrue(topo["closed"])
        self.assertEqual(topo["genus"], 0)
        # the same mesh read back from a float PLY: float precision
        path = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"qm_test_{os.getpid()}.ply")
        qm.write_ply_mesh(path, V, F)
        V2, F2 = qm.read_ply_mesh(path)
        os.remove(path)
        self.assertTrue(np.array_equal(F2, F))
        acc2 = qm.accuracy(V2, F2, qm.Ball((0.3, -0.2, 0.1), 2.5))
        self.assertLess(abs(acc2["mean"]), 1e-6)
        self.assertLess(acc2["std"], 1e-6)

    def test_bias_of_a_scaled_sphere(self):
        V, F = icosphere(3, radius=1.25)
        acc = qm.accuracy(V, F, qm.Ball((0, 0, 0), 1.0))
        self.assertAlmostEqual(acc["mean"], 0.25, places=12)
        self.assertLess(acc["std"], 1e-12)

    def test_bump_of_known_height(self):
        V, F = icosphere(3)
        V = V.copy()
        V[17] *= 1.3  # one vertex pushed out by 0.3
        acc = qm.accuracy(V, F, qm.Ball((0, 0, 0), 1.0))
        self.assertAlmostEqual(acc["max"], 0.3, places=12)
        self.assertGreater(acc["std"], 0)

    def test_area_volume(self):
        V, F = icosphere(5)
        area, vol = qm.area_volume(V, F)
        self.assertAlmostEqual(area / (4 * np.pi), 1, delta=3e-3)
        self.assertAlmostEqual(vol / (4 * np.pi / 3), 1, delta=5e-3)

    def test_torus_genus_and_reference(self):
        V, F = torus_mesh()
        topo = qm.topology(V, F)
        self.assertEqual(topo["genus"], 1)
        self.assertEqual(topo["euler"], 0)
        acc = qm.accuracy(V, F, qm.Torus((0, 0, 0), 3.0, 1.0))
        self.assertLess(acc["max"], 1e-12)

    def test_box_reference(self):
        lo, hi = np.array([0.0, 0, 0]), np.array([1.0, 2, 3])
        box = qm.Box(lo, hi)
        d, n = box.sdf(np.array([[0.5, 1, 1.5], [2.0, 1, 1.5], [2.0, 3, 1.5], [0.5, 0.1, 1.5]]))
        self.assertTrue(np.allclose(d, [-0.5, 1.0, np.sqrt(2), -0.1]))
        self.assertTrue(np.allclose(n[1], [1, 0, 0]) and np.allclose(n[3], [0, -1, 0]))

    def test_rigid_residual_zero_for_translated_and_rotated_mesh(self):
        V, F = icosphere(3)
        d = np.array([0.37, 0.11, 0.05])
        meshes = [(V + i * d, F) for i in range(3)]
        motions = [(lambda P: P + d, lambda P: P - d)] * 2
        res, _ = qm.rigid_residual(meshes, motions)
        self.assertLess(res, 1e-12)
        th = 0.3
        R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
        Vt, _ = torus_mesh()
        meshes = [(Vt, F2) for F2 in [torus_mesh()[1]]] + [(Vt @ R.T, torus_mesh()[1])]
        res, _ = qm.rigid_residual(meshes, [(lambda P: P @ R.T, lambda P: P @ R)])
        self.assertLess(res, 1e-12)
        # and a known non-rigid change: a sphere grown by 0.01 gives about 0.01
        res, _ = qm.rigid_residual([(V, F), (V * 1.01, F)], [(lambda P: P, lambda P: P)])
        self.assertAlmostEqual(res, 0.01, delta=1e-3)

    def test_point_mesh_distance_exact(self):
        V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
        F = np.array([[0, 1, 2]])
        Q = np.array([[0.2, 0.2, 0.5], [-1, -1, 0], [1, 1, 0], [2, 0, 0], [0.5, -1, 0]])
        d = qm.point_mesh_distance(Q, V, F)
        self.assertTrue(np.allclose(d, [0.5, np.sqrt(2), np.sqrt(0.5), 1, 1]))

    def test_flicker_static_zero_and_known_change(self):
        V, F = icosphere(4)
        b0 = qm.radial_bins(V, F, (0, 0, 0))
        f, _ = qm.flicker([b0, b0, b0])
        self.assertEqual(f, 0.0)
        b1 = qm.radial_bins(V * 1.02, F, (0, 0, 0))
        f, _ = qm.flicker([b0, b1])
        # every bin's mean radius grows by 2 %
        self.assertAlmostEqual(f, 0.02 * np.nanmean(b0), delta=1e-3 * 0.02)

    def test_jerk(self):
        self.assertEqual(qm.jerk([1.0, 2.0, 3.0, 4.0]), 0.0)
        self.assertAlmostEqual(qm.jerk([1.0, 1.1, 1.0]), 0.2 / 1.1)

    def _two_blobs(self, gap):
        """Two 2×2×2 particle cubes `gap` apart in x (ids fixed) and a sphere mesh on each."""
        g = np.stack(np.meshgrid(*[np.arange(2) * 0.02] * 3, indexing="ij"), -1).reshape(-1, 3)
        P = np.concatenate([g, g + [gap, 0, 0]])
        return P, np.arange(len(P))

    def _mesh_on(self, centres):
        parts = [icosphere(2, 0.03, c) for c in centres]
        Vs, Fs, off = [], [], 0
        for V, F in parts:
            Vs.append(V)
            Fs.append(F + off)
            off += len(V)
        return np.concatenate(Vs), np.concatenate(Fs)

    def test_one_lost_component_is_one_blink(self):
        P, ids = self._two_blobs(0.5)
        c0, c1 = (0.01, 0.01, 0.01), (0.51, 0.01, 0.01)
        both, one = self._mesh_on([c0, c1]), self._mesh_on([c0])
        frames = [(P, ids, *both), (P, ids, *one), (P, ids, *both), (P, ids, *both)]
        n, events = qm.blinks(frames, support=0.04)
        self.assertEqual(n, 1)
        self.assertEqual(events[0][:2], (1, 1))
        # particle order shuffled between frames: tracking is by id
        perm = np.random.default_rng(1).permutation(len(P))
        frames[2] = (P[perm], ids[perm], *both)
        self.assertEqual(qm.blinks(frames, support=0.04)[0], 1)
        # two frames lost: still one blink; a steady sequence: none
        frames = [(P, ids, *both), (P, ids, *one), (P, ids, *one), (P, ids, *both)]
        self.assertEqual(qm.blinks(frames, support=0.04)[0], 1)
        self.assertEqual(qm.blinks([(P, ids, *both)] * 4, support=0.04)[0], 0)
        # an extra spurious component for one frame (one cluster split in the mesh only)
        three = self._mesh_on([c0, c1, (0.51, 0.0, 0.2)])
        frames = [(P, ids, *both), (P, ids, *three), (P, ids, *both)]
        self.assertEqual(qm.blinks(frames, support=0.04)[0], 1)

    def test_bridge_counts_for_both_clusters(self):
        P, ids = self._two_blobs(0.5)
        V, F = icosphere(2, 0.3, (0.26, 0.01, 0.01))  # one surface around both blobs
        cl = qm.particle_clusters(P, 0.04)
        self.assertEqual(len(np.unique(cl)), 2)
        V = np.concatenate([V, P[:1] + 0.005, P[8:9] + 0.005])  # vertices near each blob
        F = np.concatenate([F, [[len(V) - 2, len(V) - 1, 0]]])
        self.assertEqual(sorted(qm.mesh_components_per_cluster(V, F, P, cl).tolist()), [1, 1])

    def test_real_merge_is_not_a_blink(self):
        far, near = self._two_blobs(0.5), self._two_blobs(0.04)
        c0 = (0.01, 0.01, 0.01)
        two_far = self._mesh_on([c0, (0.51, 0.01, 0.01)])
        one_near = self._mesh_on([(0.03, 0.01, 0.01)])
        frames = [(*far, *two_far), (*near, *one_near), (*far, *two_far)]
        self.assertEqual(qm.blinks(frames, support=0.04)[0], 0)

    def test_component_volumes(self):
        V, F = self._mesh_on([(0, 0, 0), (1, 0, 0)])
        fl, vols = qm.component_volumes(V, F)
        self.assertEqual(len(vols), 2)
        self.assertAlmostEqual(vols[0], vols[1], places=12)
        self.assertAlmostEqual(vols[0] / (4 / 3 * np.pi * 0.03 ** 3), 1, delta=0.05)


if __name__ == "__main__":
    unittest.main(verbosity=2)
