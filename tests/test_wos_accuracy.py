"""Walk on Spheres on point clouds at the default shell: the local surface fits remove the
O(epsilon) shell bias (issue 9 part 5). Harmonic data z / R on a 3,000-point Fibonacci sphere
(h ~ 0.062 R, epsilon = 2 h ~ 0.124 R): with the sample shell alone the estimates were +10%
at 0.5 R and +17% at 1.3 R (measured, 20k walks); the fits bring them within 3%."""

from __future__ import annotations

import numpy as np
import pytest

from _shapes import fibonacci_sphere
from heatfields._numba import HAVE_NUMBA
from heatfields.geometry.pointcloud import PointCloud
from heatfields.wos import Scene, WalkOnSpheres
from heatfields.wos.surface_fit import fit_local_surfaces

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed or disabled (100k walks)")


R = 0.4  # not 1, so that a length-scale slip would show


@pytest.fixture(scope="module")
def sphere3k():
    P = fibonacci_sphere(3000, R)
    return PointCloud(P), P[:, 2] / R


def exact(X):
    """u = z / R inside, u = R^2 z / r^3 outside (both harmonic, equal to z / R on the sphere)."""
    r = np.linalg.norm(X, axis=1)
    return np.where(r < R, X[:, 2] / R, R**2 * X[:, 2] / r**3)


@needs_numba
def test_default_shell_bias_below_3_percent(sphere3k):
    cloud, g = sphere3k
    d = np.array([0.36, -0.48, 0.8])  # an off-axis direction (unit)
    X = np.array([[0.0, 0.0, 0.5 * R], 0.5 * R * d, [0.0, 0.0, 1.3 * R], 1.3 * R * d])
    wos = WalkOnSpheres(Scene().add(cloud, g))
    assert wos.epsilon[0] == pytest.approx(2 * cloud.h)
    res = wos.estimate(X, 100_000, rng=3)
    rel = (res.value - exact(X)) / exact(X)
    # standard errors are ~0.3% here, so 3% is a bias bound, not noise
    assert np.all(res.stderr / np.abs(exact(X)) < 0.006)
    assert np.all(np.abs(rel) < 0.03), rel
    # and the sample shell alone is biased by several percent at the same walks (what was fixed)
    old = WalkOnSpheres(Scene().add(cloud, g), surface_fit=False).estimate(X[2:3], 100_000, rng=3)
    assert (old.value[0] - exact(X[2:3])[0]) / exact(X[2:3])[0] > 0.08


def test_fit_shell_ends_walks_near_the_surface(sphere3k):
    """Walks end within the fitted shell (a few mm for R = 0.4 m), not within 2 h of a sample,
    and never cross the sampled sphere (the step radius stays conservative)."""
    cloud, g = sphere3k
    wos = WalkOnSpheres(Scene().add(cloud, g), backend="numpy")
    X = np.array([[0.0, 0.1, 0.15], [0.3, 0.3, 0.3]])
    res = wos.estimate(X, 2000, rng=1, return_walks=True)
    pos = res.walks["position"]
    ok = res.walks["status"] == 1
    r = np.linalg.norm(pos, axis=2)
    gap = np.abs(r - R)[ok]
    assert np.quantile(gap, 0.99) < 0.2 * cloud.h
    assert np.all(r[0][ok[0]] < R) and np.all(r[1][ok[1]] > R)


def test_fit_model_error_on_sphere_matches_curvature(sphere3k):
    """The fitted curvature of a sphere is 1 / R; offsets and tilts are tiny."""
    cloud, _ = sphere3k
    f = fit_local_surfaces(cloud, patch=cloud.h, epsilon_fit=0.1 * cloud.h)
    np.testing.assert_allclose(f.c2, 1.0 / R, rtol=0.03)
    assert np.all(f.c0 < 0.01 * cloud.h)
    assert np.all(f.c1 < 0.05)


@needs_numba
def test_noisy_cloud_model_sees_the_noise():
    """Noise of 0.3 h: the model error grows with it (offset term 1.5-5 noise sigmas), so walks
    end in a wider shell; the fits still beat the sample shell (measured +7% / +19% against
    +16% / +33% at 0.5 R / 1.3 R with epsilon = 4 h)."""
    rng = np.random.default_rng(0)
    P = fibonacci_sphere(3000, R)
    sigma = 0.3 * PointCloud(P).h
    Pn = P + rng.normal(scale=sigma, size=P.shape)
    noisy = PointCloud(Pn)
    X = np.array([[0.0, 0.0, 0.5 * R], [0.0, 0.0, 1.3 * R]])
    err = {}
    for fit in (True, False):
        wos = WalkOnSpheres(Scene().add(noisy, Pn[:, 2] / R), epsilon=4 * noisy.h, surface_fit=fit)  # wider: noisy gaps
        if fit:
            assert 1.5 * sigma < np.median(wos.surface_fits[0].c0) < 5 * sigma
        err[fit] = np.abs(wos.estimate(X, 20_000, rng=2).value - exact(X)) / exact(X)
    assert np.all(err[True] < 0.7 * err[False]), err


# ---------------------------------------------------------------------------- meshes
@pytest.fixture(scope="module")
def icosphere():
    from heatfields.geometry import shapes

    return shapes.icosphere(R, 4)


def test_mesh_walked_by_the_kernel_matches_numpy_walk_for_walk(icosphere):
    """Meshes run in the compiled kernel (exact triangle distances through the mesh's BVH); it
    traces the same walks as the numpy path, together with a cloud and a primitive."""
    from heatfields.geometry.primitives import Capsule

    V = np.asarray(icosphere.vertices)
    Q = fibonacci_sphere(800, 0.1) + [0.7, 0.0, 0.0]
    f = lambda y: y[:, 0] + 2 * y[:, 2]  # noqa: E731
    scene = (Scene().add(icosphere, f(V)).add(PointCloud(Q), f(Q))
             .add(Capsule((0, -0.8, -0.2), (0, -0.8, 0.3), 0.1), f))
    X = np.array([[0.0, 0.1, 0.05], [0.2, -0.1, 0.6], [0.5, 0.4, -0.3], [-0.6, 0.1, 0.2]])
    a = WalkOnSpheres(scene, backend="numba", grid_max=24)
    b = WalkOnSpheres(scene, backend="numpy", grid_max=24)
    assert a.backend == "numba" and WalkOnSpheres(scene).backend == ("numba" if HAVE_NUMBA else "numpy")
    ra = a.estimate(X, 64, rng=5, return_walks=True)
    rb = b.estimate(X, 64, rng=5, return_walks=True)
    for k in ("status", "steps", "boundary", "sample"):
        assert np.mean(ra.walks[k] == rb.walks[k]) >= 0.999, k
    np.testing.assert_allclose(ra.value, rb.value, atol=1e-9)
    assert {0, 1, 2} <= set(np.unique(ra.walks["boundary"]).tolist())


@needs_numba
def test_mesh_exact_closest_points_are_unbiased(icosphere):
    """Harmonic data z / R on an icosphere mesh (2,562 vertices, barycentric data): the exact
    triangle distances and their 1e-3 R shell leave only the faceting error (< 1%)."""
    V = np.asarray(icosphere.vertices)
    wos = WalkOnSpheres(Scene().add(icosphere, V[:, 2] / R))
    X = np.array([[0.0, 0.0, 0.5 * R], [0.0, 0.0, 1.3 * R]])
    res = wos.estimate(X, 100_000, rng=4)
    rel = (res.value - exact(X)) / exact(X)
    assert np.all(np.abs(rel) < 0.015), rel


def test_field_scene_walks_meshes_exactly(icosphere):
    """FieldScene on a mesh field walks to the triangles (walks end within the 1e-3 shell of the
    mesh, not within 2 h of a vertex) and takes the frame of the nearest vertex of the closest
    triangle; mesh_closest='vertices' keeps the vertex-cloud walk."""
    from heatfields.fields import FieldScene, OrientationField

    fld = OrientationField(icosphere, keypoints=([0.0, 0.0, -R], [0.0, 0.0, R]), beta=50)
    exact_scene = FieldScene([fld])
    assert exact_scene.scene.boundaries[0].kind == "generic"
    X = np.array([[0.1 * R, 0.2 * R, 0.3 * R], [0.9 * R, 0.6 * R, 0.2 * R]])
    walks = exact_scene._walk(X, 512, np.random.default_rng(0))
    ok = walks["status"] == 1
    _, d, _ = icosphere.closest_point(walks["position"][ok])
    assert d.max() < exact_scene.wos.epsilon[0] <= 1e-3 * exact_scene.wos.radius * 1.01
    q = exact_scene.query(X, n_walks=512, rng=1)
    assert np.all(q.n_terminated > 0) and np.all(np.isfinite(q.frames))
    vert = FieldScene([fld], mesh_closest="vertices")
    assert vert.scene.boundaries[0].kind == "cloud"
    qv = vert.query(X, n_walks=512, rng=1)
    from heatfields.lie import rotation_angle

    # both estimate the same harmonic extension: within a few Monte Carlo standard errors
    se = np.hypot(q.angular_stderr, qv.angular_stderr)
    assert np.all(rotation_angle(q.frames, qv.frames) < 4 * se + 0.02)
