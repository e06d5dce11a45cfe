"""Analytic primitives: closest points against brute force, signed-distance signs, normals as
finite-difference gradients, and the documented frame conventions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from heatfields.errors import GeometryError, HeatfieldsError, InputError
from heatfields.geometry.primitives import Box, Capsule, Line, Plane, Sphere

RNG = np.random.default_rng(20240611)
R_BOX = Rotation.from_euler("xyz", [0.3, -0.5, 0.9]).as_matrix()


def _sphere_dirs(n, rng):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def dense_surface(shape, n=200_000, rng=RNG):
    """Dense samples of the surface, built independently of the closest-point code."""
    if isinstance(shape, Sphere):
        return shape.center + shape.radius * _sphere_dirs(n, rng)
    if isinstance(shape, Capsule):
        d = shape.direction
        e1 = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(d, e1)
        t = rng.uniform(0, shape.length, n // 2)
        ph = rng.uniform(0, 2 * np.pi, n // 2)
        cyl = shape.start + t[:, None] * d + shape.radius * (np.cos(ph)[:, None] * e1 + np.sin(ph)[:, None] * e2)
        caps = _sphere_dirs(n // 2, rng) * shape.radius
        caps = np.where((caps @ d)[:, None] < 0, shape.start + caps, shape.end + caps)
        return np.concatenate([cyl, caps])
    if isinstance(shape, Line):
        t = rng.uniform(0, 1, n)
        return shape.start + t[:, None] * (shape.end - shape.start)
    if isinstance(shape, Box):
        he = shape.half_extents
        out = []
        for ax in range(3):
            for sgn in (-1.0, 1.0):
                u = rng.uniform(-1, 1, (n // 6, 3)) * he
                u[:, ax] = sgn * he[ax]
                out.append(u)
        return shape.center + np.concatenate(out) @ shape.rotation.T
    raise AssertionError(type(shape))


SHAPES = [
    Sphere((0.1, -0.2, 0.3), 0.7),
    Capsule((0.0, 0.0, -0.4), (0.2, 0.3, 0.5), 0.25),
    Box((0.2, 0.1, -0.1), (0.5, 0.3, 0.2), rotation=R_BOX),
    Line((-0.5, 0.2, 0.0), (0.6, -0.3, 0.4)),
]


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: type(s).__name__)
def test_closest_point_matches_brute_force(shape):
    """The analytic closest point is on the surface and no dense surface sample is closer."""
    from scipy.spatial import cKDTree

    S = dense_surface(shape)
    X = RNG.normal(size=(400, 3)) * 0.8
    cp, dist = shape.closest_point(X)
    np.testing.assert_allclose(np.linalg.norm(X - cp, axis=1), dist, rtol=0, atol=1e-12)
    np.testing.assert_allclose(shape.distance(cp), 0.0, atol=1e-12)  # on the surface
    d_brute, _ = cKDTree(S).query(X)
    # no surface sample beats the analytic distance ...
    assert np.all(d_brute >= dist - 1e-12)
    # ... and the dense samples come within their spacing (about 3 mm here) of it
    assert np.max(d_brute - dist) < 0.01


def test_plane_closest_point_and_sign():
    p = Plane((0.0, 0.0, 0.5), (0.0, 1.0, 1.0))
    n = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)
    X = RNG.normal(size=(100, 3))
    cp, d = p.closest_point(X)
    np.testing.assert_allclose((cp - [0.0, 0.0, 0.5]) @ n, 0.0, atol=1e-12)
    sd = p.signed_distance(X)
    np.testing.assert_allclose(sd, (X - [0.0, 0.0, 0.5]) @ n, atol=1e-12)
    np.testing.assert_allclose(d, np.abs(sd), atol=1e-12)
    assert not p.bounded
    with pytest.raises(GeometryError):
        p.bounding_sphere()


def test_signed_distance_signs():
    s = Sphere((0, 0, 0), 1.0)
    assert s.signed_distance([0.2, 0.1, 0.0])[0] < 0 < s.signed_distance([1.5, 0.0, 0.0])[0]
    np.testing.assert_allclose(s.signed_distance([[0.0, 0.0, 0.25], [0.0, 3.0, 0.0]]), [-0.75, 2.0])
    c = Capsule((0, 0, 0), (0, 0, 1), 0.2)
    np.testing.assert_allclose(c.signed_distance([[0.1, 0, 0.5], [0.5, 0, 0.5], [0, 0, 1.5]]), [-0.1, 0.3, 0.3])
    b = Box((0, 0, 0), (1.0, 2.0, 3.0))
    np.testing.assert_allclose(b.signed_distance([[0.5, 0, 0], [0, 0, 2.5], [2.0, 0, 0], [2.0, 3.0, 0]]),
                               [-0.5, -0.5, 1.0, np.sqrt(2.0)])
    line = Line((0, 0, 0), (1, 0, 0))
    assert np.all(line.signed_distance(RNG.normal(size=(50, 3))) >= 0)  # a curve has no inside
    np.testing.assert_allclose(line.signed_distance([[0.5, 0.3, 0.4], [-1, 0, 0]]), [0.5, 1.0])
    assert b.contains([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]).tolist() == [True, False]


@pytest.mark.parametrize("shape", SHAPES + [Plane((0, 0, 0.1), (1, 2, 3))], ids=lambda s: type(s).__name__)
def test_normal_is_gradient_of_signed_distance(shape):
    """Central finite differences of the signed distance equal normal(x) (h = 1e-6)."""
    X = RNG.normal(size=(200, 3)) * 0.8
    sd = shape.signed_distance(X)
    X = X[np.abs(sd) > 0.02]  # stay off the surface, where Box/Capsule kinks live
    if isinstance(shape, Box):  # and away from the box's inner medial planes
        loc = (X - shape.center) @ shape.rotation
        q = np.sort(np.abs(loc) - shape.half_extents, axis=1)
        X = X[(q[:, 2] - q[:, 1] > 0.01) | (q[:, 1] > 0)]
    if isinstance(shape, (Capsule, Line)):  # and off the axis
        X = X[np.abs(shape.signed_distance(X) + shape._radius) > 0.02]
    h = 1e-6
    grad = np.stack([(shape.signed_distance(X + h * e) - shape.signed_distance(X - h * e)) / (2 * h)
                     for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(shape.normal(X), grad, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(shape.normal(X), axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("shape", SHAPES + [Plane((0, 0, 0.1), (1, 2, 3))], ids=lambda s: type(s).__name__)
def test_frames_are_right_handed_with_z_normal(shape):
    X = RNG.normal(size=(300, 3))
    F = shape.frame_at(X)
    np.testing.assert_allclose(np.einsum("qji,qjk->qik", F, F), np.broadcast_to(np.eye(3), F.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(F), 1.0, atol=1e-12)
    np.testing.assert_allclose(F[:, :, 2], shape.normal(X), atol=1e-12)


def test_frame_conventions():
    """Sphere: x along meridians towards the axis pole; Capsule/Line: x = segment direction on
    the cylinder; Box: side faces x = local z, top/bottom x = local x; Plane: constant."""
    s = Sphere((0, 0, 0), 2.0, axis=(0, 0, 1))
    d = _sphere_dirs(500, RNG)
    d = d[np.abs(d[:, 2]) < 0.99]
    F = s.frame_at(3 * d)
    x = F[:, :, 0]
    np.testing.assert_allclose(np.einsum("ij,ij->i", x, d), 0.0, atol=1e-12)
    assert np.all(x[:, 2] > 0)  # points north
    # x is the normalised tangent projection of the axis
    proj = np.array([0, 0, 1.0]) - d[:, 2:3] * d
    np.testing.assert_allclose(x, proj / np.linalg.norm(proj, axis=1, keepdims=True), atol=1e-12)
    # at the pole the secondary axis takes over (still tangent)
    Fp = s.frame_at([[0, 0, 5.0]])[0]
    np.testing.assert_allclose(Fp[:, 2], [0, 0, 1], atol=1e-12)
    assert abs(Fp[2, 0]) < 1e-12

    cap = Capsule((0, 0, 0), (0, 0, 1), 0.3)
    F = cap.frame_at([[0.5, 0.2, 0.4], [-0.1, 0.7, 0.9]])
    np.testing.assert_allclose(F[:, :, 0], [[0, 0, 1], [0, 0, 1]], atol=1e-12)
    line = Line((0, 0, 0), (2, 0, 0))
    F = line.frame_at([[1.0, 0.0, 0.5], [0.3, -0.4, 0.0]])
    np.testing.assert_allclose(F[:, :, 0], [[1, 0, 0], [1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(F[:, :, 2], [[0, 0, 1], [0, -1, 0]], atol=1e-12)

    box = Box((0, 0, 0), (1, 1, 1), rotation=R_BOX)
    side = box.center + R_BOX @ np.array([1.0, 0.2, 0.1])
    top = box.center + R_BOX @ np.array([0.2, -0.1, 1.0])
    F = box.frame_at(np.stack([side, top]))
    np.testing.assert_allclose(F[0, :, 2], R_BOX[:, 0], atol=1e-12)
    np.testing.assert_allclose(F[0, :, 0], R_BOX[:, 2], atol=1e-12)
    np.testing.assert_allclose(F[1, :, 2], R_BOX[:, 2], atol=1e-12)
    np.testing.assert_allclose(F[1, :, 0], R_BOX[:, 0], atol=1e-12)

    pl = Plane((0, 0, 0), (0, 0, 1), x_axis=(1, 1, 0))
    F = pl.frame_at(RNG.normal(size=(5, 3)))
    np.testing.assert_allclose(F, np.broadcast_to(F[0], F.shape), atol=1e-15)
    np.testing.assert_allclose(F[0, :, 0], [2**-0.5, 2**-0.5, 0], atol=1e-12)


def test_degenerate_queries_have_documented_answers():
    s = Sphere((1, 2, 3), 0.5, axis=(0, 1, 0))
    cp, d = s.closest_point([1, 2, 3])
    np.testing.assert_allclose(cp[0], [1, 2.5, 3])
    np.testing.assert_allclose(d, [0.5])
    cap = Capsule((0, 0, 0), (0, 0, 1), 0.2)
    cp, d = cap.closest_point([0, 0, 0.5])
    np.testing.assert_allclose(d, [0.2])
    np.testing.assert_allclose(np.linalg.norm(cp[0, :2]), 0.2)
    box = Box((0, 0, 0), (1, 2, 3))
    cp, d = box.closest_point([0.0, 0.0, 0.0])  # nearest face: +-x at distance 1
    np.testing.assert_allclose(d, [1.0])
    np.testing.assert_allclose(np.abs(cp[0]), [1, 0, 0])


def test_batch_shapes():
    s = Sphere()
    cp, d = s.closest_point([0.1, 0.2, 2.0])
    assert cp.shape == (1, 3) and d.shape == (1,)
    assert s.frame_at(np.zeros((7, 3))).shape == (7, 3, 3)
    assert Box().normal(np.ones((4, 3))).shape == (4, 3)


@pytest.mark.parametrize(
    "make",
    [
        lambda: Sphere((0, 0, 0), 0.0),
        lambda: Sphere((0, 0, np.nan), 1.0),
        lambda: Sphere((0, 0, 0), 1.0, axis=(0, 0, 0)),
        lambda: Plane((0, 0, 0), (0, 0, 0)),
        lambda: Plane((0, 0, 0), (0, 0, 1), x_axis=(0, 0, 2)),
        lambda: Line((1, 1, 1), (1, 1, 1)),
        lambda: Capsule((0, 0, 0), (1, 0, 0), -0.1),
        lambda: Box((0, 0, 0), (1, 0, 1)),
        lambda: Box((0, 0, 0), (1, 1, 1), rotation=np.diag([1.0, 1.0, -1.0])),
    ],
)
def test_bad_parameters_raise(make):
    with pytest.raises(InputError):
        make()


def test_bad_queries_raise():
    with pytest.raises(HeatfieldsError):
        Sphere().closest_point([[0.0, np.nan, 0.0]])
    with pytest.raises(InputError):
        Box().signed_distance(np.zeros((3, 2)))
