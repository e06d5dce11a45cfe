"""Walk on Spheres: harmonic functions with known values (interior x^2 - y^2, exterior dipole
z / r^3), 1/sqrt(walks) convergence, the exact exterior return sampler, walk accounting, the
compiled kernel against the numpy path, vector and rotation data, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

import heatfields.wos.solver as wos_solver
from heatfields._numba import HAVE_NUMBA
from heatfields.errors import GeometryError, HeatfieldsError, HeatfieldsWarning, InputError
from heatfields.geometry.pointcloud import PointCloud
from heatfields.geometry.primitives import Box, Capsule, Line, Plane, Sphere
from heatfields.wos import (
    Scene,
    WalkOnSpheres,
    benchmark_wos,
    estimate_covering_radius,
    exterior_return_cos_cdf,
    sample_exterior_return,
)
from heatfields.spatial import KDForest

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed or disabled")


def fibonacci_sphere(n: int, radius: float = 1.0) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5**0.5) * i
    r = np.sqrt(1.0 - z * z)
    return radius * np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def quad(y):
    """u = x^2 - y^2, harmonic."""
    return y[:, 0] ** 2 - y[:, 1] ** 2


def dipole(y):
    """u = z / r^3, harmonic outside the origin, -> 0 at infinity; equals z on the unit sphere."""
    return y[:, 2] / np.linalg.norm(y, axis=1) ** 3


def directions(n, rng):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def sphere_cloud():
    P = fibonacci_sphere(12_000)
    return PointCloud(P, normals=P)


@pytest.fixture(scope="module")
def queries():
    rng = np.random.default_rng(7)
    d = directions(40, rng)
    return {"in": d * rng.uniform(0.2, 0.7, 40)[:, None], "out": d * rng.uniform(1.3, 3.0, 40)[:, None]}


def z_scores(res, truth):
    return (res.value - truth) / res.stderr


def assert_accounting(res, n_walks):
    """Every walk terminated or escaped: the counts add up and none hit the safety cap."""
    np.testing.assert_array_equal(res.n_terminated + res.n_escaped + res.n_capped, n_walks)
    assert res.n_capped.sum() == 0
    assert res.fraction_terminated + res.fraction_escaped == pytest.approx(1.0)


# ---------------------------------------------------------------------------- interior problems
def test_interior_sphere_primitive(queries):
    X = queries["in"]
    res = WalkOnSpheres(Scene().add(Sphere(), quad), epsilon=1e-4).estimate(X, 1024, rng=1)
    z = z_scores(res, quad(X))
    assert np.mean(np.abs(z) < 3) >= 0.95
    assert_accounting(res, 1024)
    assert res.fraction_escaped == 0.0  # an interior walk cannot leave the sphere


def test_interior_rotated_box_primitive(queries):
    R = Rotation.from_euler("zyx", [0.4, 0.2, -0.3]).as_matrix()
    box = Box((0.05, 0.0, -0.05), (1.0, 0.9, 1.1), rotation=R)
    X = queries["in"] * 0.8
    assert np.all(box.contains(X))
    res = WalkOnSpheres(Scene().add(box, quad), epsilon=1e-4).estimate(X, 1024, rng=2)
    assert np.mean(np.abs(z_scores(res, quad(X))) < 3) >= 0.95
    assert_accounting(res, 1024)


def test_interior_sampled_sphere_cloud(sphere_cloud, queries):
    """12k Fibonacci samples, epsilon = 2 h (Table B.3). The O(epsilon) shell bias (about 0.01
    here) stays well below the standard error at 256 walks (about 0.03)."""
    P = sphere_cloud.points
    X = queries["in"]
    solver = WalkOnSpheres(Scene().add(sphere_cloud, quad(P)))
    assert solver.epsilon[0] == pytest.approx(2 * sphere_cloud.h)
    res = solver.estimate(X, 256, rng=3, return_walks=True)
    assert np.mean(np.abs(z_scores(res, quad(X))) < 3) >= 0.95
    assert_accounting(res, 256)
    # the covering radius keeps walkers from jumping through the sampled surface
    end = np.linalg.norm(res.walks["position"], axis=2)
    assert end.max() < 1.0
    assert np.all(res.walks["sample"] >= 0)


def test_plane_half_space():
    """Unbounded scene: u = (z + a) / |x - (0, 0, -a)|^3 (a Poisson kernel of the half-space
    z > 0, bounded and -> 0 at infinity) from its values on the plane z = 0. Every walk ends on
    the plane (no ball, no escapes)."""
    a = 0.5
    src = np.array([0.0, 0.0, -a])

    def u(y):
        return (y[:, 2] + a) / np.linalg.norm(y - src, axis=1) ** 3

    rng = np.random.default_rng(11)
    X = np.column_stack([rng.uniform(-1, 1, 30), rng.uniform(-1, 1, 30), rng.uniform(0.1, 1.0, 30)])
    solver = WalkOnSpheres(Scene().add(Plane(), u), epsilon=1e-4)
    assert not solver.bounded
    res = solver.estimate(X, 1024, rng=4)
    assert np.mean(np.abs(z_scores(res, u(X))) < 3) >= 0.95
    assert res.n_escaped.sum() == 0
    assert_accounting(res, 1024)


# ---------------------------------------------------------------------------- exterior problems
def test_exterior_dipole_sphere_primitive(queries):
    X = queries["out"]
    res = WalkOnSpheres(Scene().add(Sphere(), lambda y: y[:, 2]), epsilon=1e-4).estimate(X, 2048, rng=5)
    assert np.mean(np.abs(z_scores(res, dipole(X))) < 3) >= 0.95
    assert_accounting(res, 2048)
    # the hitting probability of the unit sphere from x is 1/|x| (binomial check per query)
    p = 1.0 / np.linalg.norm(X, axis=1)
    zb = (res.n_terminated - 2048 * p) / np.sqrt(2048 * p * (1 - p))
    assert np.mean(np.abs(zb) < 3) >= 0.95
    # the exact exterior treatment: an escape costs a few moves, not hundreds
    assert res.steps_escaped < 5.0


def test_exterior_dipole_sampled_cloud(sphere_cloud, queries):
    P = sphere_cloud.points
    X = queries["out"]
    res = WalkOnSpheres(Scene().add(sphere_cloud, P[:, 2].copy())).estimate(X, 256, rng=6, return_walks=True)
    assert np.mean(np.abs(z_scores(res, dipole(X))) < 3) >= 0.95
    assert_accounting(res, 256)
    assert res.fraction_escaped > 0.3
    assert np.all(np.linalg.norm(res.walks["position"], axis=2)[res.walks["status"] == 1] > 1.0)


def test_error_falls_like_inverse_sqrt_walks(queries):
    """RMS error over 30 queries at 64 ... 4096 walks: log-log slope -1/2, and the reported
    standard errors are calibrated (RMS z-score about 1)."""
    X = queries["in"][:30]
    solver = WalkOnSpheres(Scene().add(Sphere(), quad), epsilon=1e-4)
    walks = np.array([64, 256, 1024, 4096])
    rmse, rmsz = [], []
    for i, W in enumerate(walks):
        res = solver.estimate(X, int(W), rng=100 + i)
        err = res.value - quad(X)
        rmse.append(np.sqrt(np.mean(err**2)))
        rmsz.append(np.sqrt(np.mean((err / res.stderr) ** 2)))
    slope = np.polyfit(np.log(walks), np.log(rmse), 1)[0]
    assert -0.65 < slope < -0.35, (slope, rmse)
    assert all(0.6 < z < 1.5 for z in rmsz), rmsz


def test_error_falls_on_sampled_cloud(sphere_cloud, queries):
    """On the 12k cloud the error still halves from 64 to 256 walks (the shell bias is far
    below the standard error there)."""
    P = sphere_cloud.points
    X = queries["in"]
    solver = WalkOnSpheres(Scene().add(sphere_cloud, quad(P)))
    r64 = solver.estimate(X, 64, rng=8)
    r256 = solver.estimate(X, 256, rng=9)
    ratio = np.sqrt(np.mean((r64.value - quad(X)) ** 2) / np.mean((r256.value - quad(X)) ** 2))
    assert 1.4 < ratio < 2.9, ratio


# ---------------------------------------------------------------------------- exterior sampler
def test_exterior_return_sampler_matches_harmonic_measure():
    """Return probability a/rho; Legendre moments E[P_l(cos)] = (a/rho)^l; chi-square of the
    cos-angle histogram against the analytic CDF; uniform azimuth; points on the sphere."""
    rng = np.random.default_rng(12)
    c = np.array([0.3, -0.2, 0.1])
    a = 0.8
    rho = 1.7
    n = 200_000
    e = np.array([0.6, 0.0, 0.8])
    x = np.broadcast_to(c + rho * e, (n, 3))
    back, pts = sample_exterior_return(x, c, a, rng=rng)
    p = a / rho
    assert abs(back.mean() - p) < 4 * np.sqrt(p * (1 - p) / n)
    assert np.all(np.isnan(pts[~back]))
    y = pts[back] - c
    np.testing.assert_allclose(np.linalg.norm(y, axis=1), a, rtol=2e-12)
    t = y @ e / a
    m = t.size
    for ell in (1, 2, 3):
        Pl = np.polynomial.legendre.Legendre.basis(ell)(t)
        assert abs(Pl.mean() - p**ell) < 4 * Pl.std() / np.sqrt(m), ell
    edges = np.linspace(-1, 1, 21)
    counts, _ = np.histogram(t, edges)
    expected = m * np.diff(exterior_return_cos_cdf(edges, rho, a))
    assert exterior_return_cos_cdf(-1.0, rho, a) == pytest.approx(0.0, abs=1e-12)
    assert exterior_return_cos_cdf(1.0, rho, a) == pytest.approx(1.0, abs=1e-12)
    chi2 = np.sum((counts - expected) ** 2 / expected)
    assert stats.chi2.sf(chi2, df=len(counts) - 1) > 1e-3
    # azimuth uniform: the component orthogonal to e averages to zero
    perp = y - (y @ e)[:, None] * e
    assert np.all(np.abs(perp.mean(axis=0)) < 4 * perp.std(axis=0) / np.sqrt(m))


def test_exterior_return_sampler_refuses_inside_points():
    with pytest.raises(InputError):
        sample_exterior_return([[0.1, 0.0, 0.0]], [0, 0, 0], 1.0, rng=0)


# ---------------------------------------------------------------------------- walk accounting
def test_safety_cap_is_counted_and_warned():
    X = np.array([[0.0, 0.0, 0.2], [0.1, 0.3, 0.0]])
    solver = WalkOnSpheres(Scene().add(Sphere(), quad), epsilon=1e-6, max_steps=3)
    with pytest.warns(HeatfieldsWarning, match="max_steps"):
        res = solver.estimate(X, 200, rng=0)
    assert res.n_capped.sum() > 0
    np.testing.assert_array_equal(res.n_terminated + res.n_escaped + res.n_capped, 200)
    assert res.fraction_capped == pytest.approx(res.n_capped.sum() / 400)


def test_seed_determinism_and_chunking(monkeypatch, queries):
    """Same seed -> same numbers; walks are keyed by (seed, query, walk), so splitting the
    batch into chunks gives identical results."""
    X = queries["out"][:10]
    solver = WalkOnSpheres(Scene().add(Sphere(), lambda y: y[:, 2]), epsilon=1e-4)
    a = solver.estimate(X, 64, rng=42)
    b = solver.estimate(X, 64, rng=42)
    np.testing.assert_array_equal(a.value, b.value)
    c = solver.estimate(X, 64, rng=43)
    assert not np.array_equal(a.value, c.value)
    monkeypatch.setattr(wos_solver, "_CHUNK_WALKERS", 100)  # 1 query per chunk
    d = solver.estimate(X, 64, rng=42)
    np.testing.assert_array_equal(a.value, d.value)


# ---------------------------------------------------------------------------- backends
@needs_numba
def test_numba_kernel_matches_numpy_path():
    """Mixed scene (two clouds, a capsule, a box; exterior, so jumps and escapes happen): the
    compiled kernel and the numpy path consume the same random numbers and trace the same
    walks."""
    rng = np.random.default_rng(13)
    P = fibonacci_sphere(3000, 0.5)
    Q = fibonacci_sphere(1500, 0.3) + [1.2, 0.0, 0.0]
    f = lambda y: y[:, 0] + 2 * y[:, 2]  # noqa: E731
    scene = (Scene().add(PointCloud(P, normals=P / 0.5), f(P)).add(PointCloud(Q), f(Q))
             .add(Capsule((0, -1.0, -0.3), (0, -1.0, 0.4), 0.15), f).add(Box((0.0, 1.0, 0.0), (0.2, 0.1, 0.3)), f))
    X = rng.normal(size=(16, 3)) * 1.2
    X = X[np.linalg.norm(X, axis=1) > 0.6]
    a = WalkOnSpheres(scene, backend="numba", grid_max=24).estimate(X, 64, rng=5, return_walks=True)
    b = WalkOnSpheres(scene, backend="numpy", grid_max=24).estimate(X, 64, rng=5, return_walks=True)
    for k in ("status", "steps", "boundary", "sample"):
        assert np.mean(a.walks[k] == b.walks[k]) >= 0.999, k
    np.testing.assert_allclose(a.value, b.value, atol=1e-9)
    assert a.fraction_escaped > 0.05 and np.all(a.walks["boundary"][a.walks["status"] == 1] >= 0)
    assert {0, 1, 2, 3} <= set(np.unique(a.walks["boundary"]).tolist())


@needs_numba
def test_numba_kernel_matches_numpy_path_with_mesh():
    """Cloud, box and triangle mesh in one scene: the meshes' out-of-line query
    (``mesh_query``, boundary indices after the clouds and primitives) traces the walks of the
    numpy path, and walks end on every boundary."""
    trimesh = pytest.importorskip("trimesh")
    from heatfields.geometry.mesh import Mesh

    ico = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    mesh = Mesh(np.asarray(ico.vertices) + [0.0, 0.9, 0.0], np.asarray(ico.faces))
    P = fibonacci_sphere(2000, 0.4)
    f = lambda y: y[:, 0] - y[:, 2]  # noqa: E731
    scene = (Scene().add(PointCloud(P, normals=P / 0.4), f(P)).add(Box((0.0, -0.9, 0.0), (0.2, 0.1, 0.3)), f)
             .add(mesh, f(mesh.vertices)))
    rng = np.random.default_rng(31)
    X = rng.normal(size=(12, 3)) * 0.8
    X = X[(np.linalg.norm(X, axis=1) > 0.5) & (np.linalg.norm(X - [0.0, 0.9, 0.0], axis=1) > 0.35)]
    a = WalkOnSpheres(scene, backend="numba", grid_max=24).estimate(X, 64, rng=6, return_walks=True)
    b = WalkOnSpheres(scene, backend="numpy", grid_max=24).estimate(X, 64, rng=6, return_walks=True)
    for k in ("status", "steps", "boundary", "sample"):
        assert np.mean(a.walks[k] == b.walks[k]) >= 0.999, k
    np.testing.assert_allclose(a.value, b.value, atol=1e-9)
    assert {0, 1, 2} <= set(np.unique(a.walks["boundary"]).tolist())


@needs_numba
def test_far_field_grid_bound_is_a_valid_step_radius():
    """At random points of the ball (cloud with its covering radius, and a box): the grid bound
    (compiled and numpy twins, equal) never exceeds the exact safe radius ``min_b (d_b -
    delta_b)``, so a grid move is a sphere inside the safe region, and it is within one cell
    diagonal of it (1-Lipschitz: the nearest corner loses at most twice its distance)."""
    from heatfields.wos._kernels import grid_bound
    from heatfields.wos._numpy_path import grid_bound_np

    P = fibonacci_sphere(2500, 0.4) * [1.0, 0.7, 1.3]
    scene = Scene().add(PointCloud(P), P[:, 0]).add(Box((0.0, 0.9, 0.0), (0.2, 0.1, 0.3)), 1.0)
    solver = WalkOnSpheres(scene, backend="numba", grid_max=32)
    use, G, go, gs, gn = solver._grid_args()
    assert use and solver.covering_radius[0] > 0
    rng = np.random.default_rng(33)
    Y = solver.center + directions(4000, rng) * solver.radius * rng.uniform(0.0, 1.0, (4000, 1)) ** (1 / 3)
    safe = np.min([f(Y)[0] - dl for f, dl in zip(solver._dist_fns(), solver.covering_radius)], axis=0)
    b_np = grid_bound_np(G, go, gs, gn, Y)
    b_nb = np.array([grid_bound(G, go, gs, gn, *y) for y in Y])
    np.testing.assert_array_equal(b_nb, b_np)
    ok = np.isfinite(b_np)
    assert ok.mean() > 0.9
    assert np.all(b_np[ok] <= safe[ok] + 1e-12)
    # every corner of the cell is a grid node inside the ball's cube (finite) where ok
    assert np.all(b_np[ok] >= safe[ok] - np.sqrt(3.0) * gs - 1e-12)
    # far from the boundaries the bound is a grid move (>= t_far) for most points
    far = safe > solver.t_far + np.sqrt(3.0) * gs
    assert np.all(b_np[far & ok] >= solver.t_far)


@needs_numba
def test_compiled_primitive_distances_match_primitives():
    from heatfields.wos._kernels import prim_distance

    R = Rotation.from_euler("xyz", [0.5, 0.1, -0.7]).as_matrix()
    shapes = [Sphere((0.1, 0, 0), 0.7), Plane((0, 0, 0.2), (1, 1, 0)), Line((0, 0, 0), (1, 1, 0)),
              Capsule((0, 0, 0), (0, 0, 1), 0.2), Box((0, 0.1, 0), (0.3, 0.4, 0.5), rotation=R)]
    X = np.random.default_rng(14).normal(size=(200, 3))
    for s in shapes:
        got = np.array([prim_distance(s._code, s._numba_params()[None, :], 0, *x) for x in X])
        np.testing.assert_allclose(got, s.distance(X), atol=1e-13, err_msg=type(s).__name__)


def test_kdforest_matches_kdtree():
    """The compiled k-d trees (two clouds in one forest) equal pykdtree / cKDTree."""
    from heatfields.spatial import KDTree

    rng = np.random.default_rng(15)
    P = fibonacci_sphere(4000) * [1.0, 0.6, 1.4]
    Q = rng.normal(size=(700, 3)) * 0.3 + 3.0
    forest = KDForest.build([P, Q], leafsize=16)
    X = rng.normal(size=(3000, 3)) * 2.0
    for b, pts in enumerate((P, Q)):
        d_ref, i_ref = KDTree(pts).query(X)
        d, i = forest.query(b, X)
        np.testing.assert_allclose(d, d_ref, rtol=0, atol=1e-15)
        assert np.mean(i == i_ref) == 1.0


# ---------------------------------------------------------------------------- vector and rotation data
def test_vector_data(sphere_cloud, queries):
    P = sphere_cloud.points
    X = queries["in"][:20]
    g = lambda y: np.stack([quad(y), y[:, 0] * y[:, 1], y[:, 2]], axis=1)  # noqa: E731
    res = WalkOnSpheres(Scene().add(sphere_cloud, g(P))).estimate(X, 256, rng=16)
    assert res.value.shape == (20, 3) and res.stderr.shape == (20, 3)
    z = (res.value - g(X)) / res.stderr
    assert np.mean(np.abs(z) < 3) >= 0.95
    np.testing.assert_allclose(np.linalg.norm(res.direction, axis=1), 1.0)


def _rz(theta):
    return Rotation.from_rotvec(np.outer(theta, [0.0, 0.0, 1.0])).as_matrix()


def test_rotation_data_interior_markley_mean(sphere_cloud, queries):
    """Rotations about z by alpha * u(y): the Markley mean of rotations about one axis is the
    rotation by the circular mean of the angles, ~ alpha * E[u] = alpha * u(x) for small alpha
    (the cubic correction is ~1e-5 here). Matrices and quaternions give the same result."""
    P = sphere_cloud.points
    X = queries["in"][:20]
    alpha = 0.2
    R = _rz(alpha * quad(P))
    res = WalkOnSpheres(Scene().add(sphere_cloud, R)).estimate(X, 512, rng=17)
    rv = Rotation.from_matrix(res.value).as_rotvec()
    np.testing.assert_allclose(rv[:, :2], 0.0, atol=1e-12)  # still about z
    z = (rv[:, 2] - alpha * quad(X)) / res.stderr
    assert np.mean(np.abs(z) < 3) >= 0.95
    q = Rotation.from_matrix(R).as_quat()
    q[::2] *= -1  # the sign of a quaternion does not matter
    res_q = WalkOnSpheres(Scene().add(sphere_cloud, q, kind="rotation")).estimate(X, 512, rng=17)
    np.testing.assert_allclose(res_q.quaternion, res.quaternion, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(res.value), 1.0, atol=1e-12)


def test_rotation_data_exterior_excludes_escaped(queries):
    """Outside the unit sphere with rotations about z by alpha * z: escaped walks are left out,
    so the mean angle is alpha * E[z | hit] = alpha * (z / r^3) / (1 / r) = alpha * z / r^2.
    (Counting escapes as identity rotations would give alpha * z / r^3.)"""
    X = queries["out"][:20]
    alpha = 0.2
    scene = Scene().add(Sphere(), lambda y: _rz(alpha * y[:, 2]))
    res = WalkOnSpheres(scene, epsilon=1e-4).estimate(X, 2048, rng=18)
    r = np.linalg.norm(X, axis=1)
    ang = Rotation.from_matrix(res.value).as_rotvec()[:, 2]
    z = (ang - alpha * X[:, 2] / r**2) / res.stderr
    assert np.mean(np.abs(z) < 3) >= 0.95
    assert res.n_escaped.sum() > 0
    assert np.all(res.n_terminated + res.n_escaped == 2048)


def test_constant_rotation_and_frames_data():
    R0 = Rotation.from_euler("xyz", [0.3, 0.2, 0.1]).as_matrix()
    res = WalkOnSpheres(Scene().add(Capsule((0, 0, 0), (0, 0, 1), 0.2), R0)).estimate([[0.5, 0.0, 0.5]], 64, rng=0)
    np.testing.assert_allclose(res.value[0], R0, atol=1e-12)
    # analytic frames of a sphere: next to the surface the field equals the local frame
    s = Sphere()
    x = np.array([[0.0, 0.6, 0.8]]) * 1.002
    res = WalkOnSpheres(Scene().add(s, "frames"), epsilon=1e-3).estimate(x, 256, rng=1)
    F = s.frame_at(x)[0]
    ang = np.linalg.norm(Rotation.from_matrix(res.value[0].T @ F).as_rotvec())
    assert ang < 0.05
    res_n = WalkOnSpheres(Scene().add(s, "normals"), epsilon=1e-3).estimate(x, 256, rng=1)
    assert res_n.direction[0] @ F[:, 2] > 0.99


def test_all_walks_escaped_rotation_is_nan():
    scene = Scene().add(Sphere((0, 0, 0), 0.01), np.eye(3))
    res = WalkOnSpheres(scene, epsilon=1e-4).estimate([[50.0, 0.0, 0.0], [0.02, 0.0, 0.0]], 4, rng=0)
    assert res.n_terminated[0] == 0 and res.n_escaped[0] == 4  # hit probability 2e-4
    assert np.all(np.isnan(res.value[0])) and np.isnan(res.stderr[0]) and np.isnan(res.quaternion[0]).all()
    np.testing.assert_allclose(res.value[1], np.eye(3), atol=1e-12) if res.n_terminated[1] else None


# ---------------------------------------------------------------------------- duck-typed boundaries
class AnalyticSphere:
    """Anything with closest_point: here an exact unit sphere without vertices."""

    def closest_point(self, x):
        n = np.linalg.norm(x, axis=1)
        u = np.where(n[:, None] > 0, x / np.where(n > 0, n, 1.0)[:, None], [0.0, 0.0, 1.0])
        return u, np.abs(n - 1.0)


class PointSet:
    """A duck-typed sampled surface with ``points`` (per-point data via the nearest point)."""

    def __init__(self, P):
        self.points = P
        from heatfields.spatial import KDTree

        self._t = KDTree(P)

    def closest_point(self, x):
        d, i = self._t.query(x)
        return self.points[i], d


def test_duck_typed_boundaries(queries):
    X = queries["in"][:20]
    scene = Scene().add(AnalyticSphere(), quad)
    with pytest.raises(InputError, match="center"):
        WalkOnSpheres(scene)
    solver = WalkOnSpheres(scene, center=(0, 0, 0), radius=1.01, epsilon=1e-4)
    assert solver.backend == "numpy"
    res = solver.estimate(X, 512, rng=19)
    assert np.mean(np.abs(z_scores(res, quad(X))) < 3) >= 0.95
    with pytest.raises(InputError, match="numpy"):
        WalkOnSpheres(scene, backend="numba", center=(0, 0, 0), radius=1.01)
    P = fibonacci_sphere(12_000)
    res = WalkOnSpheres(Scene().add(PointSet(P), quad(P)), epsilon=0.03).estimate(X, 256, rng=20)
    assert np.mean(np.abs(z_scores(res, quad(X))) < 3) >= 0.95


def test_mesh_barycentric_data():
    """Per-vertex data on an object with vertices, faces and a closest_point returning the
    face are interpolated barycentrically: linear data are reproduced exactly."""
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])

    class Tri:
        vertices = V
        faces = F

        def closest_point(self, x):
            # the triangle lies in z = 0; queries here project inside it
            cp = x.copy()
            cp[:, 2] = 0.0
            return cp, np.abs(x[:, 2]), np.zeros(len(x), dtype=np.int64)

    solver = WalkOnSpheres(Scene().add(Tri(), np.array([1.0, 3.0, 5.0])), epsilon=1e-3)
    v, w = solver._values(solver.boundaries[0], np.array([[0.2, 0.3, 0.0005]]), np.array([-1]))
    np.testing.assert_allclose(w[0], [0.5, 0.2, 0.3])
    np.testing.assert_allclose(np.sum(w[0] * v[0]), 1.0 + 2 * 0.2 + 4 * 0.3)


# ---------------------------------------------------------------------------- covering radius
def test_covering_radius_estimate_matches_dense_truth(sphere_cloud):
    """Fibonacci samples: the estimate is close to the 99.9% quantile of nearest-sample
    distances of dense surface points (measured 0.70 h) and below epsilon = 2 h."""
    rng = np.random.default_rng(21)
    dense = directions(400_000, rng)
    d, _ = sphere_cloud.tree.query(dense)
    truth = np.quantile(d, 0.999)
    est = estimate_covering_radius(sphere_cloud)
    assert 0.85 * truth < est < 1.25 * truth
    assert est < 2 * sphere_cloud.h


def test_sparse_random_cloud_warns():
    """Uniformly random samples leave holes much wider than their spacing: with epsilon = 2 h
    the covering radius is clipped and the solver says so."""
    rng = np.random.default_rng(22)
    P = directions(3000, rng)
    with pytest.warns(HeatfieldsWarning, match="covering radius"):
        solver = WalkOnSpheres(Scene().add(PointCloud(P, normals=P), P[:, 2].copy()))
    assert solver.covering_radius[0] == pytest.approx(0.75 * solver.epsilon[0])


# ---------------------------------------------------------------------------- bench function
def test_benchmark_wos_reports_walk_statistics(sphere_cloud):
    P = fibonacci_sphere(3000, 0.075)
    out = benchmark_wos(PointCloud(P, normals=P / 0.075), n_queries=20, n_walks=32, rng=0, repeat=1)
    for key in ("ms_per_query", "setup_ms", "fraction_terminated", "fraction_escaped", "mean_steps",
                "steps_terminated", "steps_escaped", "n_points", "baseline_ms_per_query", "warnings"):
        assert key in out
    assert out["fraction_finished"] == pytest.approx(1.0)
    assert out["fraction_capped"] == 0.0
    assert out["n_points"] == 3000 and out["epsilon"] == pytest.approx(2 * PointCloud(P).h)


# ---------------------------------------------------------------------------- bad input
def test_bad_input_raises(sphere_cloud):
    P = sphere_cloud.points
    good = Scene().add(Sphere(), quad)
    solver = WalkOnSpheres(good, epsilon=1e-3)
    with pytest.raises(InputError):
        solver.estimate([[0.0, np.nan, 0.0]], 8, rng=0)
    with pytest.raises(InputError):
        solver.estimate([[np.inf, 0.0, 0.0]], 8, rng=0)
    with pytest.raises(InputError):
        solver.estimate([[0.0, 0.0, 0.0]], 0, rng=0)
    with pytest.raises(InputError):
        solver.estimate([[0.0, 0.0, 0.0]], -5, rng=0)
    with pytest.raises(InputError):
        solver.estimate(np.zeros((3, 2)), 8, rng=0)
    with pytest.raises(InputError, match="empty"):
        WalkOnSpheres(Scene())
    for eps in (0.0, -1e-3, np.nan):
        with pytest.raises(InputError):
            WalkOnSpheres(good, epsilon=eps)
    with pytest.raises(InputError):
        Scene().add(Sphere(), quad, epsilon=0.0)
    # a query inside a solid primitive
    solid = Scene().add(Box((0, 0, 0), (0.2, 0.2, 0.2)), quad, solid=True).add(Sphere((0, 0, 0), 2.0), quad)
    with pytest.raises(GeometryError, match="inside the solid"):
        WalkOnSpheres(solid).estimate([[1.0, 0.0, 0.0], [0.05, 0.0, 0.0]], 8, rng=0)
    WalkOnSpheres(solid).estimate([[1.0, 0.0, 0.0]], 8, rng=0)
    # data problems
    with pytest.raises(InputError, match="one value per point"):
        Scene().add(sphere_cloud, np.zeros(10))
    with pytest.raises(InputError, match="ambiguous"):
        Scene().add(sphere_cloud, np.zeros((P.shape[0], 4)))
    with pytest.raises(InputError, match="same kind"):
        Scene().add(sphere_cloud, quad(P)).add(Sphere((3, 0, 0), 0.5), np.eye(3))
    with pytest.raises(InputError, match="rotation"):
        Scene().add(sphere_cloud, np.ones((P.shape[0], 3, 3)))
    with pytest.raises(InputError):
        Scene().add(sphere_cloud, "curvature")
    with pytest.raises(InputError, match="closest_point"):
        Scene().add(object(), 1.0)
    with pytest.raises(InputError, match="solid"):
        Scene().add(sphere_cloud, quad(P), solid=True)
    with pytest.raises(InputError, match="covering_radius"):
        WalkOnSpheres(Scene().add(sphere_cloud, quad(P), covering_radius=1.0))
    with pytest.raises(InputError, match="does not contain"):
        WalkOnSpheres(good, radius=0.5)
    with pytest.raises(InputError, match="backend"):
        WalkOnSpheres(good, backend="cuda")
    with pytest.raises(InputError, match="epsilon"):
        WalkOnSpheres(Scene().add(Plane(), quad))  # no length scale for a default epsilon
    weird = Scene().add(Sphere(), lambda y: np.zeros(len(y) if len(y) == 1 else len(y) + 1))
    with pytest.raises(InputError, match="returned shape"):
        WalkOnSpheres(weird, epsilon=1e-2).estimate([[0.0, 0.0, 0.0]], 4, rng=0)
    nan_data = Scene().add(Sphere(), lambda y: y[:, 0] if len(y) == 1 else np.full(len(y), np.nan))
    with pytest.raises(InputError, match="NaN"):
        WalkOnSpheres(nan_data, epsilon=1e-2).estimate([[0.0, 0.0, 0.0]], 4, rng=0)
    # every library error is a HeatfieldsError
    with pytest.raises(HeatfieldsError):
        solver.estimate([[0.0, np.nan, 0.0]], 8, rng=0)


def test_line_boundary_runs():
    """A segment has zero capacity: the solver still terminates every walk in its epsilon tube."""
    res = WalkOnSpheres(Scene().add(Line((0, 0, -0.5), (0, 0, 0.5)), lambda y: 1.0 + 0 * y[:, 0]),
                        epsilon=1e-2).estimate([[0.2, 0.0, 0.0]], 256, rng=0)
    assert_accounting(res, 256)
    # u = P(hit the tube) * 1: strictly between 0 and 1
    assert 0.0 < res.value[0] < 1.0


@needs_numba  # Mesh.closest_point's pure-numpy fallback is too slow for a unit test
def test_mesh_boundary():
    """A heatfields Mesh (icosphere, exact closest point with face index): per-vertex data are
    interpolated barycentrically; "normals" uses the mesh's vertex normals."""
    trimesh = pytest.importorskip("trimesh")
    from heatfields.geometry.mesh import Mesh

    ico = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    mesh = Mesh(np.asarray(ico.vertices), np.asarray(ico.faces))
    V = mesh.vertices
    rng = np.random.default_rng(23)
    X = directions(12, rng) * rng.uniform(0.2, 0.6, 12)[:, None]
    solver = WalkOnSpheres(Scene().add(mesh, quad(V)), epsilon=1e-3)
    assert solver.backend == ("numba" if HAVE_NUMBA else "numpy")  # meshes run in the kernel (triangle BVH)
    res = solver.estimate(X, 512, rng=24)
    # the piecewise-linear data differ from x^2 - y^2 by < 0.01 on this mesh (edge 0.15)
    assert np.mean(np.abs(res.value - quad(X)) < 3 * res.stderr + 0.01) >= 0.9
    assert_accounting(res, 512)
    near = np.array([[0.0, 0.0, 1.05], [0.6, 0.8, 0.0]]) * 1.0
    res_n = WalkOnSpheres(Scene().add(mesh, "normals"), epsilon=1e-3).estimate(near, 128, rng=25)
    assert np.all(np.einsum("ij,ij->i", res_n.direction, near / np.linalg.norm(near, axis=1, keepdims=True)) > 0.95)


def test_given_ball_bounds_duck_typed_exterior():
    """A duck-typed boundary without points inside a given ball: the exterior problem is
    bounded (walks can escape) and matches the dipole."""
    rng = np.random.default_rng(26)
    X = directions(15, rng) * rng.uniform(1.3, 2.5, 15)[:, None]
    solver = WalkOnSpheres(Scene().add(AnalyticSphere(), lambda y: y[:, 2]), center=(0, 0, 0), radius=1.01,
                           epsilon=1e-4)
    assert solver.bounded and solver.radius == pytest.approx(1.01)
    res = solver.estimate(X, 1024, rng=27)
    assert res.n_escaped.sum() > 0
    assert np.mean(np.abs(z_scores(res, dipole(X))) < 3) >= 0.9


def test_public_walk_matches_estimate_walks(queries):
    """``walk`` returns the raw walks that ``estimate`` averages (same seed scheme)."""
    X = queries["out"][:5]
    solver = WalkOnSpheres(Scene().add(Sphere(), lambda y: y[:, 2]), epsilon=1e-3)
    res = solver.estimate(X, 32, rng=np.random.default_rng(3), return_walks=True)
    seed = int(np.random.default_rng(3).integers(0, 2**63 - 1))
    st, steps, tb, ti, pos = solver.walk(X, 32, seed)
    np.testing.assert_array_equal(st.reshape(5, 32), res.walks["status"])
    np.testing.assert_array_equal(pos.reshape(5, 32, 3), res.walks["position"])
    with pytest.raises(InputError):
        solver.walk([[np.nan, 0, 0]], 4, 0)
    with pytest.raises(InputError):
        solver.walk(X, 4, -1)
