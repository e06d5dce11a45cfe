"""Compiled scene set-up kernels (issue 16, item 2) against their numpy twins and exact
references: surface fits, surface anchors, the k-d forest build, the certified neighbour-list
search, forest distances and the shared neighbour table."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.fields.openscan import _anchors_numpy, surface_anchors
from heatfields.geometry import PointCloud, shapes
from heatfields.spatial import KDForest, KDTree, knn_nearest, neighbour_lists
from heatfields.spatial.kdforest import _build_tree, _build_tree_numpy
from heatfields.wos.surface_fit import _fit_numpy, fit_local_surfaces


@pytest.fixture(scope="module")
def cloud():
    c = shapes.banana(2000, rng=1)
    _ = c.normals
    return c


def test_compiled_surface_fits_equal_numpy(cloud):
    f = fit_local_surfaces(cloud, patch=1e-3, epsilon_fit=1e-4)
    d, i = cloud.neighbours(25)
    g = _fit_numpy(np.asarray(cloud.points), np.asarray(cloud.normals), d, i, 1e-3, 1e-4)
    for a in ("c0", "c1", "c2", "reach", "normals"):
        np.testing.assert_allclose(getattr(f, a), getattr(g, a), rtol=1e-8, atol=1e-14)


def test_compiled_surface_anchors_equal_numpy(cloud):
    a = surface_anchors(cloud)
    b = _anchors_numpy(cloud.points, cloud.normals, cloud.frames, cloud.knn[1])
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert np.abs(a - cloud.points).max() > 0  # the anchors moved (the test can fail)


def test_anchor_condition_bounds_decide_like_the_eigenvalues():
    """The Cholesky bounds of the anchors' condition test: where they decide (+1 / -1), the
    decision is the eigenvalues' (cond_2 < 1e10); undecided (0) only near the threshold or for
    matrices that are not numerically positive definite. 6 x 6 SPD matrices with condition
    numbers 1e2 .. 1e16 and rank-deficient ones."""
    from heatfields._numba import njit
    from heatfields.fields.openscan import _cond_decision

    decide = njit(lambda G, A: _cond_decision(G, A))
    rng = np.random.default_rng(5)
    seen = set()
    for c in np.r_[10.0 ** rng.uniform(2, 16, 300), 10.0 ** rng.uniform(9.5, 10.5, 300)]:
        Q = np.linalg.qr(rng.normal(size=(6, 6)))[0]
        lam = np.exp(rng.uniform(0, np.log(c), 6))
        lam[0], lam[1] = 1.0, c  # condition number c
        G = (Q * lam) @ Q.T
        G = 0.5 * (G + G.T) * 10.0 ** rng.uniform(-6, 6)
        d = decide(G, np.empty((6, 6)))
        seen.add(d)
        if d != 0:
            assert (d > 0) == (c < 1e10), c
        else:
            assert 1e10 / 6**1.5 * 0.99 < c < 1e10 * 6**1.5 * 1.01 or c > 1e13, c  # the bounds are n^1.5 apart
    assert seen == {-1, 0, 1}
    x = rng.normal(size=20)
    R = np.stack([np.ones(20), x, 2 * x, x * x, x, x], axis=1)  # rank 3
    assert decide(R.T @ R, np.empty((6, 6))) in (0, -1)


def test_compiled_tree_build_is_a_valid_tree_with_exact_queries(cloud):
    P = np.asarray(cloud.points)
    box, right, start, end, perm = _build_tree(P, 16)
    box2, _, _, _, _ = _build_tree_numpy(P, 16)
    assert box.shape == box2.shape  # same node count (median splits of the same sizes)
    assert np.array_equal(np.sort(perm), np.arange(P.shape[0]))
    leaves = right < 0
    assert np.all(end[leaves] - start[leaves] <= 16)
    for node in np.flatnonzero(leaves)[:50]:  # every leaf's points lie in its box
        p = P[perm[start[node]:end[node]]]
        assert np.all(p >= box[node, :3] - 1e-15) and np.all(p <= box[node, 3:] + 1e-15)
    fo = KDForest.build([P, P[::3] + 0.01], leafsize=16)
    X = np.random.default_rng(0).normal(P.mean(axis=0), 0.05, (2000, 3))
    d, i = fo.query(0, X)
    d2, i2 = KDTree(P).query(X, k=1)
    np.testing.assert_allclose(d, d2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(fo.min_distance(X), np.minimum(d2, KDTree(P[::3] + 0.01).query(X, k=1)[0]),
                               rtol=0, atol=1e-15)


def test_certified_neighbour_search_is_exact(cloud):
    P = np.asarray(cloud.points)
    fo = KDForest.build([P], leafsize=32)
    nbr, r2 = neighbour_lists(fo, [cloud.neighbours(31)])
    rng = np.random.default_rng(2)
    idx = rng.integers(0, P.shape[0], 3000)
    h = cloud.h
    X = P[idx] + rng.normal(0, 1.5 * h, (3000, 3))
    pos = np.argsort(fo.sample)
    d_true, i_true = KDTree(P).query(X, k=1)
    n_cert = 0
    for x, j0, dt, it in zip(X, pos[idx], d_true, i_true):
        d2, j, ok = knn_nearest(fo.pts, nbr, r2, x[0], x[1], x[2], j0, np.inf)
        if ok:
            n_cert += 1
            assert abs(np.sqrt(d2) - dt) < 1e-15 and fo.sample[j] == it
    assert n_cert > 1500  # most queries within 1.5 h of their start sample are certified
    # the gate: start points farther than sqrt(gate2) are not tried
    _, _, ok = knn_nearest(fo.pts, nbr, r2, X[0, 0], X[0, 1], X[0, 2], pos[idx[0]], 0.0)
    assert not ok


def test_shared_neighbour_table_slices_equal_fresh_queries():
    c = PointCloud(shapes.banana(1500, rng=2).points)
    d31, i31 = c.neighbours(31)
    d25, i25 = c.neighbours(25)
    dq, iq = c.query(c.points, 25)
    np.testing.assert_allclose(d25, dq, rtol=0, atol=0)
    assert np.mean(i25 == iq) > 0.999  # ties aside
    assert np.shares_memory(d25, d31)  # one table
    assert not d31.flags.writeable


def test_compiled_geodesics_equal_scipy_dijkstra(cloud):
    """The progress' graph geodesics (compiled adjacency + heap Dijkstra) are scipy's
    dijkstra(min_only) on the field's k-NN graph bit for bit: one and several sources (with a
    repeat), and unreachable points (a second, separate piece) at infinity."""
    import scipy.sparse as sp

    from heatfields._numba import HAVE_NUMBA
    from heatfields.fields import OrientationField

    if not HAVE_NUMBA:
        pytest.skip("numba disabled: scipy answers")
    f = OrientationField(cloud)
    for src in (f.keypoints.start, np.array([3, 700, 700, 1999])):
        ref = sp.csgraph.dijkstra(f._graph, directed=False, indices=src, min_only=True)
        np.testing.assert_array_equal(f._geodesic(src), ref)
    P = np.vstack([np.asarray(cloud.points), np.asarray(cloud.points)[:300] + 10.0])
    g = OrientationField.__new__(OrientationField)  # only the graph of a two-piece cloud is needed
    g.cloud = PointCloud(P)
    ref = sp.csgraph.dijkstra(g._graph, directed=False, indices=np.array([0]), min_only=True)
    got = g._geodesic(np.array([0]))
    np.testing.assert_array_equal(got, ref)
    assert np.isinf(got[-300:]).all() and np.isfinite(got[:-300]).all()


def test_covering_probes_from_the_neighbour_table_equal_the_forest(cloud):
    """The covering radius' probe distances answered from each sample's neighbour table (with
    the exactness test, the rest by the forest) are the forest's for every probe, bit for bit;
    the compiled offset covariances equal numpy's einsum."""
    from heatfields._numba import HAVE_NUMBA
    from heatfields.wos.covering import _offset_covariances, cloud_forest, covering_probe_distances

    if not HAVE_NUMBA:
        pytest.skip("numba disabled: the forest/numpy path answers")
    P = np.asarray(cloud.points)
    tab = cloud.neighbours(31)
    sel = np.arange(0, P.shape[0], 2)
    f = cloud_forest(cloud, 32)
    got = covering_probe_distances(P, cloud.tree, sel, knn=tab, forest=f)
    ref = covering_probe_distances(P, cloud.tree, sel, knn=(tab[0][:, :9], tab[1][:, :9]), forest=f)  # forest only
    assert got.shape[0] > 500
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_allclose(got, covering_probe_distances(P, cloud.tree, sel), rtol=0, atol=1e-15)  # k-d tree
    nb = P[tab[1][sel, 1:9]] - P[sel][:, None, :]
    cen = nb - nb.mean(axis=1, keepdims=True)
    # bit for bit here (the same summation order); allclose keeps the test independent of einsum's kernels
    np.testing.assert_allclose(_offset_covariances(nb), np.einsum("ski,skj->sij", cen, cen), rtol=1e-13, atol=1e-22)


def test_compiled_rim_directions_equal_numpy():
    """Outward rim directions of an open scan (a sphere cut below its equator): the compiled
    kernel against the numpy steps, up to rounding; rim samples and their neighbours get unit
    vectors, pointing away from the scan (up, out of the cut) at the rim."""
    from heatfields.fields.openscan import _rim_numpy, rim_directions

    x = np.random.default_rng(2).normal(size=(6000, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    c = PointCloud(x[x[:, 2] < -0.2])
    a = rim_directions(c)
    b = _rim_numpy(c.points, c.normals, c.knn[1], np.asarray(c.boundary))
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)
    rim = np.asarray(c.boundary) & (c.points[:, 2] > -0.25)
    assert rim.sum() > 20
    np.testing.assert_allclose(np.linalg.norm(a[rim], axis=1), 1.0, atol=1e-12)
    assert np.mean(a[rim, 2] > 0.5) > 0.9
