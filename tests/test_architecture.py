"""The public pieces introduced by the layer refactor (issue 14): spatial queries, walk status
codes, operator caching on geometry objects, renamed arguments and the public SO(3) series."""

import numpy as np
import pytest

import heatfields as hf
from heatfields.errors import HeatfieldsError, InputError, RenamedArgumentError
from heatfields.spatial import SMALL_BATCH, KDTree, TriangleBVH, closest_points_on_triangles
from heatfields.wos import WalkStatus

from _shapes import fibonacci_sphere


@pytest.fixture(scope="module")
def small_cloud():
    return hf.PointCloud(fibonacci_sphere(400))


def test_walk_status_values_match_the_compiled_codes():
    from heatfields.wos import _kernels

    assert [int(s) for s in WalkStatus] == [0, 1, 2, 3]
    assert (WalkStatus.ALIVE, WalkStatus.TERMINATED, WalkStatus.ESCAPED, WalkStatus.CAPPED) == (
        _kernels.ALIVE, _kernels.TERMINATED, _kernels.ESCAPED, _kernels.CAPPED)
    st = np.array([1, 2, 3, 1])
    assert int((st == WalkStatus.TERMINATED).sum()) == 2


def test_kdtree_small_and_large_batches_agree_with_brute_force():
    rng = np.random.default_rng(0)
    P = rng.standard_normal((500, 3))
    tree = KDTree(P)
    for n in (1, SMALL_BATCH + 7):  # one answered by scipy, one by the backend
        X = rng.standard_normal((n, 3))
        d, i = tree.query(X, k=3)
        D = np.linalg.norm(X[:, None, :] - P[None, :, :], axis=2)
        np.testing.assert_allclose(d, np.sort(D, axis=1)[:, :3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(D[np.arange(n)[:, None], i], d, atol=1e-12)
    d1, i1 = tree.query(P[7])  # single query: scalars, (dist, idx)
    assert i1 == 7 and d1 == 0.0
    pairs = tree.query_pairs(0.05)
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    assert pairs.shape[0] == int(np.sum(np.triu(D < 0.05, 1)))


def test_triangle_bvh_matches_brute_force_both_paths():
    rng = np.random.default_rng(1)
    V = rng.standard_normal((40, 3))
    F = rng.integers(0, 40, size=(60, 3))
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])]
    q = 2 * rng.standard_normal((50, 3))
    rep = np.repeat(np.arange(q.shape[0]), F.shape[0])
    t = np.tile(np.arange(F.shape[0]), q.shape[0])
    _, d2, _ = closest_points_on_triangles(q[rep], V[F[t, 0]], V[F[t, 1]], V[F[t, 2]])
    ref = np.sqrt(d2.reshape(q.shape[0], -1).min(axis=1))
    bvh = TriangleBVH(V, F)
    for use_numba in (False, True):
        p, d, f = bvh.closest(q, use_numba=use_numba)
        np.testing.assert_allclose(d, ref, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(p - q, axis=1), d, atol=1e-12)


def test_pointcloud_nearest_is_dist_idx_like_query():
    P = fibonacci_sphere(300)
    c = hf.PointCloud(P)
    d, i = c.nearest(P[[4, 9]])
    np.testing.assert_array_equal(i, [4, 9])
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    dq, iq = c.query(P[[4, 9]], k=1)
    np.testing.assert_array_equal(iq[:, 0], i)


def test_operators_fill_the_geometry_cache():
    from heatfields.operators import grid_laplacian, laplacian, surface_gradient_operator

    c = hf.PointCloud(fibonacci_sphere(400))
    L = laplacian(c)
    assert laplacian(c) is L  # cached on the cloud
    assert any(v is L for v in c.operator_cache.values())
    G = surface_gradient_operator(c)
    assert surface_gradient_operator(c) is G
    g = hf.geometry.Grid((4, 5), 0.5)
    Lg = grid_laplacian(g)
    assert laplacian(g) is Lg
    # the old convenience methods reached upward into operators; they now say where it moved
    with pytest.raises(hf.errors.RenamedArgumentError, match=r"heatfields\.laplacian"):
        c.laplacian()
    with pytest.raises(hf.errors.RenamedArgumentError, match="surface_gradient_operator"):
        c.gradient_operator  # noqa: B018
    with pytest.raises(hf.errors.RenamedArgumentError, match=r"heatfields\.laplacian"):
        g.laplacian()
    np.testing.assert_allclose(np.asarray(Lg.C.sum(axis=1)).ravel(), 0.0, atol=1e-12)
    with pytest.raises(InputError, match="no options"):
        laplacian(g, n_neighbors=3)


def test_geometry_does_not_import_operators():
    import ast
    import pathlib

    root = pathlib.Path(hf.__file__).parent / "geometry"
    for p in root.rglob("*.py"):
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom):
                assert "operators" not in (node.module or ""), p


def test_renamed_arguments_raise_with_the_new_name(small_cloud):
    with pytest.raises(RenamedArgumentError, match="renamed beta") as e:
        hf.GeodesicSolver(small_cloud, t_factor=2.0)
    assert isinstance(e.value, HeatfieldsError) and isinstance(e.value, TypeError)
    with pytest.raises(RenamedArgumentError, match="renamed rng"):
        hf.SpectralBasis(small_cloud, 5, seed=1)
    a = hf.SpectralBasis(small_cloud, 5, rng=3)
    b = hf.SpectralBasis(small_cloud, 5, rng=np.random.default_rng(3))
    np.testing.assert_allclose(a.eigenvalues, b.eigenvalues, rtol=1e-10)
    g1 = hf.GeodesicSolver(small_cloud, beta=2.0)
    assert g1.t == pytest.approx(2.0 * small_cloud.h**2)


def test_so3_series_coefficients_match_closed_forms():
    from heatfields.lie.so3 import so3_exp_unchecked, so3_exp, so3_series_coefficients

    for t in (0.0, 1e-6, 0.3, 0.999, 1.0, 2.5):
        A, B, C, C2, C3 = so3_series_coefficients(t)
        if t > 1e-3:
            s, c = np.sin(t), np.cos(t)
            np.testing.assert_allclose([A, B, C, C2, C3], [s / t, (1 - c) / t**2, (t - s) / t**3,
                                       (t * t + 2 * c - 2) / (2 * t**4), (2 * t - 3 * s + t * c) / (2 * t**5)],
                                       rtol=1e-9)
        else:
            np.testing.assert_allclose([A, B, C, C2, C3], [1, 1 / 2, 1 / 6, 1 / 24, 1 / 120], rtol=1e-9)
    w = np.array([[0.1, -0.4, 0.7]])
    np.testing.assert_allclose(so3_exp_unchecked(w), so3_exp(w), atol=1e-15)


def test_one_capsule_for_primitives_and_robot_links():
    from heatfields.errors import GeometryError
    from heatfields.geometry.primitives import Capsule
    from heatfields.robots import Capsule as RobotCapsule

    assert RobotCapsule is Capsule
    c = Capsule([0, 0, 0], [0, 0, 0.2], 0.05)
    x = np.array([[0.0, 0.0, 0.1], [0.1, 0.0, 0.1], [0.0, 0.0, 0.35]])
    np.testing.assert_allclose(c.signed_distance(x), [-0.05, 0.05, 0.1], atol=1e-15)
    np.testing.assert_allclose(c.distance(x), [0.05, 0.05, 0.1], atol=1e-15)
    np.testing.assert_array_equal(c.p0, c.start)
    seg = Capsule([0, 0, 0], [0.3, 0, 0], 0.0)  # a bare segment (planar-arm links)
    assert seg.area == pytest.approx(0.3) and seg.volume == 0.0
    ball = Capsule([0, 0, 0], [0, 0, 0], 0.1)
    assert ball.volume == pytest.approx(4 / 3 * np.pi * 0.1**3)
    np.testing.assert_allclose(ball.signed_distance([[0.3, 0.0, 0.0]]), [0.2])
    with pytest.raises(GeometryError):
        Capsule([0, 0, 0], [0, 0, 0], 0.0)
