"""Compiled one-point workspace queries and the cached grid mode (issue 16, item 1):
the same estimator as FieldScene.query, no per-call allocation, and the cached mode's error
on a sphere whose harmonic extension is known in closed form."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from _shapes import fibonacci_sphere
from scipy.spatial.transform import Rotation

from heatfields.errors import GeometryError, InputError
from heatfields.fields import FieldScene, OrientationField
from heatfields.fields.fastquery import CompiledQuery, FrameGrid, _jacobi4_top
from heatfields.geometry import PointCloud, shapes
from heatfields.geometry.primitives import Sphere
from heatfields.lie import rotation_angle


@pytest.fixture(scope="module")
def banana():
    field = OrientationField(shapes.banana(1500), keypoints="auto", beta=1000)
    scene = FieldScene([field])
    rng = np.random.default_rng(0)
    i = rng.choice(field.n_points, 12, replace=False)
    X = field.cloud.points[i] + rng.uniform(0.004, 0.03, (12, 1)) * field.cloud.normals[i]
    return field, scene, X


def _seed(r: int) -> int:
    # the walk seed FieldScene.query(rng=r) draws from its Generator
    return int(np.random.default_rng(r).integers(0, 2**63 - 1))


def test_jacobi_top_eigenpair_matches_lapack():
    rng = np.random.default_rng(3)
    for _ in range(20):
        Q = rng.standard_normal((50, 4))
        S = Q.T @ Q
        w, V = np.linalg.eigh(S)
        lam, k = _jacobi4_top(S.copy(), np.zeros((4, 4)))
        Vj = np.zeros((4, 4))
        _jacobi4_top(S.copy(), Vj)
        assert abs(lam - w[-1]) < 1e-10 * w[-1]
        assert abs(abs(Vj[:, k] @ V[:, -1]) - 1.0) < 1e-10


def test_compiled_query_equals_field_scene_query_with_the_same_seed(banana):
    field, scene, X = banana
    cq = scene.compiled_query(256)
    for q in range(X.shape[0]):
        ref = scene.query(X[q:q + 1], n_walks=256, rng=100 + q)
        r = cq.query(X[q], seed=_seed(100 + q))
        # same walks: the same estimator term by term, only the eigen-solver differs (rounding)
        assert r.n_terminated == ref.n_terminated[0] and r.n_escaped == ref.n_escaped[0]
        np.testing.assert_allclose(r.frame, ref.frames[0], atol=1e-9)
        assert r.distance == pytest.approx(ref.distance[0], abs=1e-12)
        assert r.smoothed_distance == pytest.approx(ref.smoothed_distance[0], abs=1e-12)
        assert r.progress == pytest.approx(ref.progress[0], abs=1e-12)
        assert r.surface_progress == pytest.approx(ref.surface_progress[0], abs=1e-12)
        assert r.angular_stderr == pytest.approx(ref.angular_stderr[0], abs=1e-9)
        assert r.concentration == pytest.approx(ref.concentration[0], abs=1e-12)
        assert r.inside == bool(ref.inside[0]) and r.past_rim == bool(ref.past_rim[0])
        np.testing.assert_allclose(r.rim_direction, ref.rim_direction[0], atol=0)
        np.testing.assert_allclose(r.boundary_fraction, ref.boundary_fraction[0], atol=1e-12)


def test_compiled_default_stream_is_statistically_the_4096_walk_estimate(banana):
    field, scene, X = banana
    cq = CompiledQuery(scene, 256, seed=5)
    big = scene.compiled_query(4096)
    z = []
    for q in range(X.shape[0]):
        r = cq.query(X[q]).copy()
        ref = big.query(X[q], seed=_seed(q))
        old = scene.query(X[q:q + 1], n_walks=4096, rng=q)  # the per-call path: same walks as `ref`
        assert rotation_angle(ref.frame, old.frames[0]) < 1e-9
        se = np.hypot(r.angular_stderr, ref.angular_stderr)
        z.append(rotation_angle(r.frame, ref.frame) / se)
        assert abs(r.progress - ref.progress) < 0.1
    # the angle over its standard error: a chi-like statistic of mean ~1.2-1.6 when unbiased
    assert np.median(z) < 3.0, z


def test_compiled_stream_calls_differ_and_reproduce(banana):
    _, scene, X = banana
    a = CompiledQuery(scene, 64, seed=9)
    b = CompiledQuery(scene, 64, seed=9)
    r1 = a.query(X[0]).copy()
    r2 = a.query(X[0]).copy()
    assert rotation_angle(r1.frame, r2.frame) > 0  # next walks of the stream
    np.testing.assert_array_equal(b.query(X[0]).frame, r1.frame)


def test_compiled_query_allocates_nothing_per_call(banana):
    _, scene, X = banana
    cq = scene.compiled_query(256)
    x = np.ascontiguousarray(X[1])
    for _ in range(5):
        cq.query(x)
    tracemalloc.start()
    before, _ = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    for _ in range(200):
        cq.query(x)
    after, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert after - before < 2048, after - before  # nothing kept per call
    assert peak - before < 4096, peak - before  # and no buffers made inside a call


def test_compiled_query_errors(banana):
    field, scene, X = banana
    cq = scene.compiled_query(64)
    with pytest.raises(InputError, match="shape"):
        cq.query(X[:2])
    with pytest.raises(InputError, match="finite"):
        cq.query([np.nan, 0.0, 0.0])
    with pytest.raises(InputError, match="far outside"):
        cq.query(field.cloud.points.mean(axis=0) + 1e3)
    prim = FieldScene([field], [Sphere((0.5, 0, 0), 0.05)])
    with pytest.raises(InputError, match="point-cloud fields only"):
        CompiledQuery(prim)


def test_compiled_query_raises_when_no_walk_terminates(banana):
    field, scene, _ = banana
    cq = CompiledQuery(scene, 8, min_terminated=1, max_walks=8)
    far = field.cloud.points.mean(axis=0) + np.array([0.0, 0.0, 0.9 * scene.max_distance])
    with pytest.raises(GeometryError, match="reached a surface"):
        for _ in range(20):  # 8 walks from ~90 radii away: each reaches the banana with p ~ 1%
            cq.query(far)


class _SphereField:
    """A duck-typed field on a Fibonacci sphere of radius R: progress ``(1 + z / R) / 2`` and frames
    rotated about the world z-axis by ``alpha z / R``. Outside the sphere, conditioned on reaching
    it (WoS averages only terminated walks), the harmonic extension of ``z / R`` is ``R z / r^2``
    (the exterior l = 1 solution ``(R / r)^2 cos(theta)`` over the hitting probability ``R / r``)."""

    def __init__(self, n=3000, R=0.1, alpha=0.2):
        self.R, self.alpha = R, alpha
        self.cloud = PointCloud(fibonacci_sphere(n, R))
        self.geometry = self.cloud
        z = self.cloud.points[:, 2] / R
        self.progress = 0.5 * (1.0 + z)
        self.surface_frames = Rotation.from_rotvec(np.outer(alpha * z, [0, 0, 1.0])).as_matrix()
        self.keypoints = (int(np.argmin(z)), int(np.argmax(z)))
        self.n_points = self.cloud.n_points

    def exact(self, X):
        g = self.R * X[:, 2] / np.einsum("ij,ij->i", X, X)  # E[z / R | the walk ends on the sphere]
        return 0.5 * (1.0 + g), self.alpha * g  # progress, rotation angle about z (first order in alpha)


@pytest.mark.parametrize("lazy", [False, True])
def test_cached_grid_error_bound_on_a_sphere_with_closed_form(lazy):
    f = _SphereField()
    scene = FieldScene([f])
    cq = scene.compiled_query(256)
    spacing = 0.02
    grid = FrameGrid(cq, spacing=spacing, band=(0.04, 0.06), n_walks=128, seed=3, lazy=lazy)
    assert grid.n_nodes > 100
    assert grid.n_evaluated == (0 if lazy else grid.n_nodes)
    rng = np.random.default_rng(4)
    d = rng.normal(size=(150, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    X = d * (f.R + rng.uniform(0.04, 0.06, (150, 1)))
    p_exact, ang_exact = f.exact(X)
    perr, aerr, lerr = [], [], []
    for x, pe, ae in zip(X, p_exact, ang_exact):
        g = grid.query(x)
        assert g.cached
        R_exact = Rotation.from_rotvec([0, 0, ae]).as_matrix()
        perr.append(abs(g.progress - pe))
        aerr.append(rotation_angle(g.frame, R_exact))
        assert g.distance == pytest.approx(np.linalg.norm(x) - f.R, abs=0.3 * f.cloud.h)  # exact, not cached
        lv = cq.query(x)
        lerr.append(abs(lv.progress - pe))
    # documented bound: node Monte-Carlo error (about the live 256-walk error, averaged over 8
    # nodes) plus the trilinear error spacing^2 / 8 * |d2 p| (|d2 p| <~ 3 R / r^3 here: 0.04),
    # plus the 0.5 h shell bias of the cloud; the live 256-walk error is the yardstick
    interp = spacing**2 / 8 * 3 * 3 * f.R / (f.R + 0.04) ** 3
    assert np.quantile(perr, 0.95) < np.quantile(lerr, 0.95) + interp, (np.quantile(perr, 0.95), np.quantile(lerr, 0.95))
    assert np.median(perr) < 0.015
    # rotation about z by alpha * E[z / R]: exact to O(alpha^3) = 1e-3 rad for this alpha
    assert np.degrees(np.median(aerr)) < 0.5 and np.degrees(np.quantile(aerr, 0.95)) < 1.5
    # outside the band the grid answers with live walks
    assert not grid.query(d[0] * (f.R + 0.15)).cached


def test_cached_grid_error_report(banana):
    field, scene, X = banana
    cq = scene.compiled_query(64)
    grid = FrameGrid(cq, spacing=0.006, band=(0.012, 0.02), n_walks=64)
    rng = np.random.default_rng(1)
    i = rng.choice(field.n_points, 10, replace=False)
    P = field.cloud.points[i] + rng.uniform(0.012, 0.018, (10, 1)) * field.cloud.normals[i]
    rep = grid.error_against(P, n_reference=512)
    assert rep["n_points"] >= 5
    assert 0 <= rep["angle_median_deg"] <= rep["angle_p95_deg"] < 30
    with pytest.raises(InputError, match="band"):
        grid.error_against(P[:1] * 0 + field.cloud.points.mean(axis=0) + 0.5)


def _trilinear_reference(grid, x, node_values):
    """The grid's answer at ``x`` re-derived from independently evaluated corner nodes:
    hemisphere-aligned, weighted quaternion sum, normalised; weighted progress."""
    f = (x - grid._origin) / grid.spacing
    i = np.floor(f).astype(int)
    t = f - i
    n1, n2 = grid._dims[1], grid._dims[2]
    q = np.zeros(4)
    pg = 0.0
    q_ref = None
    for a in (0, 1):
        for b in (0, 1):
            for c in (0, 1):
                k = grid._node_of[((i[0] + a) * n1 + (i[1] + b)) * n2 + (i[2] + c)]
                w = (t[0] if a else 1 - t[0]) * (t[1] if b else 1 - t[1]) * (t[2] if c else 1 - t[2])
                qk, pk = node_values(k)
                q_ref = qk if q_ref is None else q_ref
                q += (w if qk @ q_ref >= 0 else -w) * qk
                pg += w * pk
    return Rotation.from_quat(q / np.linalg.norm(q)).as_matrix(), pg


def test_lazy_grid_evaluates_only_the_cells_it_is_asked_and_in_any_order(banana):
    field, scene, _ = banana
    cq = scene.compiled_query(64)
    spacing = 0.006
    rng = np.random.default_rng(5)
    i = rng.choice(field.n_points, 6, replace=False)
    P = field.cloud.points[i] + rng.uniform(0.013, 0.018, (6, 1)) * field.cloud.normals[i]
    g1 = FrameGrid(cq, spacing=spacing, band=(0.012, 0.02), n_walks=48, seed=9, lazy=True)
    assert g1.n_evaluated == 0 and g1.evaluate_seconds == 0.0
    first = g1.query(P[0])
    assert first.cached
    n1 = g1.n_evaluated
    assert 1 <= n1 <= 8
    frame0 = first.frame.copy()
    # a second point in the same cell evaluates nothing more
    cell = np.floor((P[0] - g1._origin) / spacing)
    x_same = g1._origin + (cell + 0.5) * spacing
    assert g1.query(x_same).cached and g1.n_evaluated == n1
    answers1 = {j: g1.query(P[j]).copy() for j in range(6)}
    assert np.allclose(answers1[0].frame, frame0, atol=1e-13)
    # another lazy grid asked in the reverse order gives the same answers (node values do
    # not depend on which query evaluated them)
    g2 = FrameGrid(cq, spacing=spacing, band=(0.012, 0.02), n_walks=48, seed=9, lazy=True)
    for j in reversed(range(6)):
        r2 = g2.query(P[j])
        assert r2.cached == answers1[j].cached
        assert np.allclose(r2.frame, answers1[j].frame, atol=1e-12)
        assert r2.progress == pytest.approx(answers1[j].progress, abs=1e-12)
    # the answers re-derived from corner nodes evaluated by an independent compiled query
    ref = CompiledQuery(scene, 48, seed=0)

    def node_values(k):
        r = ref._run_checked(g1._X[k], 9, int(k) * ref.max_walks)
        return Rotation.from_matrix(r.frame).as_quat(), r.progress

    for j in range(6):
        if not answers1[j].cached:
            continue
        R, pg = _trilinear_reference(g1, P[j], node_values)
        assert np.allclose(answers1[j].frame, R, atol=1e-10)
        assert answers1[j].progress == pytest.approx(pg, abs=1e-10)
    # fill() evaluates the rest: every band node that some walk reached
    g1.fill()
    assert g1.n_evaluated == int((g1._node_of[g1._cell_of] >= 0).sum())
    assert g1.n_evaluated > n1
    with pytest.raises(InputError, match="lazy"):
        FrameGrid(cq, spacing=spacing, band=(0.012, 0.02), lazy="yes")


def test_lazy_grid_prefetch_keeps_the_answer_and_bounds_the_work_per_query(banana):
    field, scene, _ = banana
    cq = scene.compiled_query(64)
    spacing = 0.006
    rng = np.random.default_rng(6)
    j = rng.choice(field.n_points, 4, replace=False)
    P = field.cloud.points[j] + 0.015 * field.cloud.normals[j]
    plain = FrameGrid(cq, spacing=spacing, band=(0.012, 0.02), n_walks=32, seed=4, lazy=True)
    pre = FrameGrid(cq, spacing=spacing, band=(0.012, 0.02), n_walks=32, seed=4, lazy=True, prefetch=3)
    for x in P:
        before = pre.n_evaluated
        a = plain.query(x).copy()
        b = pre.query(x)
        # the answer is the plain lazy grid's (prefetched nodes restored the result buffers)
        assert b.cached == a.cached
        assert np.allclose(b.frame, a.frame, atol=1e-12) and b.progress == pytest.approx(a.progress, abs=1e-12)
        assert b.distance == pytest.approx(a.distance, abs=1e-15)
        # at most its cell's 8 corners plus `prefetch` neighbours per query
        assert pre.n_evaluated - before <= 8 + 3
        again = pre.n_evaluated
        pre.query(x)
        assert pre.n_evaluated - again <= 3
    assert pre.n_evaluated > plain.n_evaluated
    with pytest.raises(InputError, match="prefetch"):
        FrameGrid(cq, spacing=spacing, band=(0.012, 0.02), lazy=True, prefetch=-1)


def test_lazy_grid_fill_near_a_path_prepares_its_cells_with_the_lazy_values(banana):
    field, scene, _ = banana
    cq = scene.compiled_query(64)
    spacing = 0.006
    rng = np.random.default_rng(7)
    j = rng.choice(field.n_points, 3, replace=False)
    path = field.cloud.points[j] + 0.015 * field.cloud.normals[j]
    lazy = FrameGrid(cq, spacing=spacing, band=(0.012, 0.02), n_walks=32, seed=2, lazy=True)
    pre = FrameGrid(cq, spacing=spacing, band=(0.012, 0.02), n_walks=32, seed=2, lazy=True)
    pre.fill(near=path, radius=2 * spacing)
    n = pre.n_evaluated
    # every evaluated node lies within the radius of the path, and the path's cells are ready
    done = pre._X[pre._done == 1]
    assert n > 0 and np.all(np.min(np.linalg.norm(done[:, None] - path[None], axis=2), axis=1) <= 2 * spacing + 1e-12)
    for x in path:
        a = pre.query(x).copy()
        if a.cached:
            assert pre.n_evaluated == n  # nothing left to evaluate at query time
        b = lazy.query(x)
        assert a.cached == b.cached
        assert np.allclose(a.frame, b.frame, atol=1e-12) and a.progress == pytest.approx(b.progress, abs=1e-12)
    with pytest.raises(InputError, match="near"):
        pre.fill(radius=0.01)
    with pytest.raises(InputError):
        pre.fill(near=path, radius=-1.0)
