"""Procedural shapes (analytic surfaces and normals, even spacing, targets, phantoms),
deformations (Eq. 6.8-6.9) and sensing noise (Sec. 6.3.4)."""

import numpy as np
import pytest

from heatfields.errors import GeometryError, InputError
from heatfields.geometry import PointCloud, noise, shapes
from heatfields.geometry.deform import Bend, Compose, Scale, Twist, random_deformation
from heatfields.geometry.pointcloud import orient_normals, pca_normals
from heatfields.geometry.shapes import ShapeCloud, phantom_inclusions, phantom_stiffness

N = 1500


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _seg_closest(P, a, b):
    ab = b - a
    t = np.clip((P - a) @ ab / (ab @ ab), 0, 1)
    return a + t[:, None] * ab


def _num_deriv(f, x, h=1e-7):
    return (f(x + h) - f(x - h)) / (2 * h)


# Each reference returns (residual of the implicit surface equation [m], reference unit normal),
# computed from the shape's defining geometry independently of the sampler's parametrisation.
def _ref_sphere(c):
    P = c.points
    return np.linalg.norm(P, axis=1) - 0.05, _unit(P)


def _ref_torus(c):
    P = c.points
    rho = np.linalg.norm(P[:, :2], axis=1)
    ring = np.c_[0.05 * P[:, :2] / rho[:, None], np.zeros(len(P))]
    return np.linalg.norm(P - ring, axis=1) - 0.02, _unit(P - ring)


def _ref_capsule(c):
    q = _seg_closest(c.points, np.array([0, 0, -0.05]), np.array([0, 0, 0.05]))
    return np.linalg.norm(c.points - q, axis=1) - 0.02, _unit(c.points - q)


def _ref_bent_capsule(c):
    k, L, r = 8.0, 0.15, 0.02
    P = c.points
    th = np.arctan2(P[:, 2], -(P[:, 0] - 1 / k))  # arc point O + (1/k)(-cos th, 0, sin th)
    th = np.clip(th, -k * L / 2, k * L / 2)
    q = np.c_[(1 - np.cos(th)) / k, np.zeros(len(P)), np.sin(th) / k]
    return np.linalg.norm(P - q, axis=1) - r, _unit(P - q)


def _ref_banana(c):
    # canal surface = envelope of spheres: min_s |p - c(s)| - r(s) = 0, normal (p - c(s*)) / r(s*)
    L, R, rt, k = 0.18, 0.018, 0.006, 6.0
    s = np.linspace(-L / 2, L / 2, 4001)
    cen = np.c_[(1 - np.cos(k * s)) / k, np.zeros_like(s), np.sin(k * s) / k]
    rs = rt + (R - rt) * np.cos(np.pi * s / L)
    P = c.points
    f = np.linalg.norm(P[:, None, :] - cen[None], axis=2) - rs[None]
    j = np.argmin(f, axis=1)
    return f[np.arange(len(P)), j], _unit(P - cen[j])


def _pear_profile(zeta):
    g = 0.035 + (0.016 - 0.035) / (1 + np.exp(-(zeta - 0.15) / 0.25))
    return np.sqrt(np.clip(1 - zeta**2, 0, None)) * g


def _ref_pear(c):
    P = c.points
    rho = np.linalg.norm(P[:, :2], axis=1)
    zeta = P[:, 2] / 0.05
    res = rho - _pear_profile(zeta)
    # F = rho - r(z): grad = (x/rho, y/rho, -dr/dz), points outward
    drdz = _num_deriv(lambda z: _pear_profile(z / 0.05), P[:, 2], 1e-7)
    g = np.c_[P[:, :2] / np.maximum(rho, 1e-300)[:, None], -drdz]
    ok = np.abs(zeta) < 0.98  # the profile derivative is singular at the poles
    n = _unit(g)
    n[~ok] = c.normals[~ok]
    res[~ok] = 0.0 if np.all(np.abs(res[~ok]) < 1e-6) else 1.0
    return res, n


def _ref_bowl(c):
    Rs = (0.08**2 + 0.04**2) / (2 * 0.04)
    d = c.points - [0, 0, Rs]
    assert np.all(c.points[:, 2] <= 0.04 + 1e-12)
    return np.linalg.norm(d, axis=1) - Rs, _unit(d)


def _plate_height(rho):
    x = np.clip((rho - 0.07) / 0.05, 0, 1)
    return 0.02 * x**3 * (10 - 15 * x + 6 * x * x)


def _ref_plate(c):
    P = c.points
    rho = np.linalg.norm(P[:, :2], axis=1)
    hp = _num_deriv(_plate_height, rho, 1e-8)
    g = np.c_[hp[:, None] * P[:, :2] / np.maximum(rho, 1e-300)[:, None], -np.ones(len(P))]
    return P[:, 2] - _plate_height(rho), _unit(g)


def _ref_cup(c):
    R, H, f = 0.04, 0.09, 0.008
    P = c.points
    rho = np.linalg.norm(P[:, :2], axis=1)
    er = P[:, :2] / np.maximum(rho, 1e-300)[:, None]
    res = np.empty(len(P))
    n = np.empty((len(P), 3))
    bottom = (rho <= R - f) & (P[:, 2] < f)
    wall = P[:, 2] >= f
    fil = ~bottom & ~wall
    res[bottom] = P[bottom, 2]
    n[bottom] = [0, 0, -1]
    res[wall] = rho[wall] - R
    n[wall] = np.c_[er[wall], np.zeros(wall.sum())]
    d = np.c_[rho[fil] - (R - f), P[fil, 2] - f]
    res[fil] = np.linalg.norm(d, axis=1) - f
    dd = _unit(d)
    n[fil] = np.c_[dd[:, :1] * er[fil], dd[:, 1]]
    assert np.all(P[:, 2] <= H + 1e-12)
    return res, n


def _ref_hemisphere(c):
    assert np.all(c.points[:, 2] >= -1e-12)
    return np.linalg.norm(c.points, axis=1) - 0.06, _unit(c.points)


def _dimple_z(x, y):
    return -0.015 * np.exp(-(x**2 + y**2) / (2 * 0.012**2))


def _ref_gaussian_dimple(c):
    x, y, z = c.points.T
    assert np.all(np.abs(x) <= 0.05 + 1e-12) and np.all(np.abs(y) <= 0.05 + 1e-12)
    zx = _num_deriv(lambda t: _dimple_z(t, y), x)
    zy = _num_deriv(lambda t: _dimple_z(x, t), y)
    return z - _dimple_z(x, y), _unit(np.c_[zx, zy, -np.ones_like(x)])


def _ref_t_shape(c):
    r = 0.015
    P = c.points
    qb = _seg_closest(P, np.array([-0.06, 0, 0]), np.array([0.06, 0, 0]))
    qs = _seg_closest(P, np.array([0, 0, -0.1]), np.array([0, 0, 0.0]))
    db, ds = np.linalg.norm(P - qb, axis=1), np.linalg.norm(P - qs, axis=1)
    q = np.where((db <= ds)[:, None], qb, qs)
    return np.minimum(db, ds) - r, _unit(P - q)


SHAPES = {
    "sphere": _ref_sphere, "torus": _ref_torus, "capsule": _ref_capsule, "bent_capsule": _ref_bent_capsule,
    "banana": _ref_banana, "pear": _ref_pear, "bowl": _ref_bowl, "plate": _ref_plate, "cup": _ref_cup,
    "hemisphere": _ref_hemisphere, "gaussian_dimple": _ref_gaussian_dimple, "t_shape": _ref_t_shape,
}


@pytest.fixture(scope="module")
def clouds():
    return {name: getattr(shapes, name)(N, rng=11) for name in SHAPES}


@pytest.mark.parametrize("name", list(SHAPES))
def test_shape_points_and_normals_are_analytic(clouds, name):
    c = clouds[name]
    assert isinstance(c, ShapeCloud) and c.n_points == N and c.params["shape"] == name
    np.testing.assert_allclose(np.linalg.norm(c.normals, axis=1), 1.0, atol=1e-12)
    res, n_ref = SHAPES[name](c)
    assert np.max(np.abs(res)) < 1e-7, f"points off the {name} surface by {np.max(np.abs(res)):.2e} m"
    # same direction AND same (outward) side as the independent reference normal
    assert np.min(np.einsum("ij,ij->i", c.normals, n_ref)) > 0.999


@pytest.mark.parametrize("name", list(SHAPES))
def test_shape_sampling_is_even_and_orientation_matches_the_library_rule(clouds, name):
    c = clouds[name]
    d, _ = c.tree.query(c.points, k=2)
    nn = d[:, 1]
    assert nn.std() / nn.mean() < 0.2  # i.i.d. uniform sampling gives ~0.52
    assert nn.min() > 0.5 * nn.mean()
    # heatfields' orientation rule (orient_normals): sum n . (p - centroid) > 0
    assert np.sum(np.einsum("ij,ij->i", c.normals, c.points - c.points.mean(axis=0))) > 0
    # estimated PCA normals, oriented by the library, agree with the exact ones almost everywhere
    idx = c.tree.query(c.points, k=16)[1]
    est = orient_normals(c.points, pca_normals(c.points, idx), idx)
    assert np.mean(np.einsum("ij,ij->i", est, c.normals) > 0.9) > 0.97


def test_sampling_is_area_uniform():
    # capsule: the cylinder holds L / (L + 2 r) of the area
    c = shapes.capsule(4000, radius=0.02, length=0.1, rng=3)
    frac = np.mean(np.abs(c.points[:, 2]) <= 0.05)
    assert frac == pytest.approx(0.1 / 0.14, abs=0.01)
    # sphere: a cap above z = R/2 holds 1/4 of the area (Archimedes)
    s = shapes.sphere(4000, radius=1.0)
    assert np.mean(s.points[:, 2] > 0.5) == pytest.approx(0.25, abs=0.003)
    # pear: upper-half area by quadrature of the profile, 2 pi int r sqrt(1 + r'^2) dz
    z = np.linspace(-0.05, 0.05, 200001)
    r = _pear_profile(z / 0.05)
    dA = 2 * np.pi * r * np.sqrt(1 + np.gradient(r, z) ** 2)
    want = np.trapezoid(dA[z > 0], z[z > 0]) / np.trapezoid(dA, z)
    p = shapes.pear(4000, rng=5)
    assert np.mean(p.points[:, 2] > 0) == pytest.approx(want, abs=0.015)


def test_determinism_and_seeds():
    a = shapes.banana(600)
    b = shapes.banana(600)
    np.testing.assert_array_equal(a.points, b.points)
    c = shapes.banana(600, rng=4)
    d = shapes.banana(600, rng=np.random.default_rng(4))
    np.testing.assert_array_equal(c.points, d.points)
    assert not np.allclose(shapes.banana(600, rng=5).points, c.points)
    s1, s2 = shapes.sphere(500, rng=1), shapes.sphere(500, rng=2)
    assert not np.allclose(s1.points, s2.points)
    np.testing.assert_allclose(np.linalg.norm(s1.points, axis=1), 0.05, rtol=1e-12)


def test_landmarks_ends_and_center():
    p = shapes.pear(500, height=0.1)
    np.testing.assert_allclose(p.ends, [[0, 0, -0.05], [0, 0, 0.05]])
    # the ends are the extreme points of the pear along its axis
    assert p.points[:, 2].min() >= -0.05 - 1e-12 and p.points[:, 2].max() <= 0.05 + 1e-12
    b = shapes.banana(800)
    assert np.linalg.norm(b.ends[0] - b.ends[1]) > 0.15
    # each end lies on the surface: distance to the nearest sample < 2 h
    d, _ = b.tree.query(b.ends, k=1)
    assert np.all(d < 2 * b.h)
    cap = shapes.capsule(500, center=[1.0, 2.0, 3.0])
    np.testing.assert_allclose(cap.ends, [[1, 2, 2.93], [1, 2, 3.07]], atol=1e-12)
    np.testing.assert_allclose(cap.points.mean(axis=0), [1, 2, 3], atol=5e-4)
    t = shapes.t_shape(900)
    assert t.landmarks["tips"].shape == (3, 3)


def test_flip_normals_and_validation():
    a = shapes.bowl(400)
    b = shapes.bowl(400, flip_normals=True)
    np.testing.assert_allclose(a.normals, -b.normals)
    with pytest.raises(InputError, match="depth"):
        shapes.bowl(100, radius=0.05, depth=0.08)
    with pytest.raises(InputError, match="self-intersect"):
        shapes.bent_capsule(100, radius=0.2, curvature=10.0)
    with pytest.raises(InputError, match="minor_radius"):
        shapes.torus(100, major_radius=0.01, minor_radius=0.02)
    with pytest.raises(InputError):
        shapes.sphere(0)


# ---------------------------------------------------------------------- targets
def test_x_target_is_a_binary_band_stored_in_red():
    c = shapes.plate(2000, target="x")
    assert set(np.unique(c.target).tolist()) == {0.0, 1.0}
    np.testing.assert_array_equal(c.colors[:, 0], c.target)
    np.testing.assert_array_equal(c.colors[:, 1:], 0.0)
    assert c.target_mask.sum() == int(c.target.sum())
    P = c.points[c.target_mask] - c.points.mean(axis=0)
    # every X point is near one of the two diagonals x = +-y through the centroid (band of width
    # 0.25 * half size, half size = 0.6 * half the projected extent)
    half = 0.6 * 0.5 * np.ptp(c.points[:, 0])
    dist = np.minimum(np.abs(P[:, 0] - P[:, 1]), np.abs(P[:, 0] + P[:, 1])) / np.sqrt(2)
    assert np.all(dist <= 0.125 * half + 1e-9) and np.all(np.abs(P[:, :2]) <= half + 1e-9)
    Q = c.points[~c.target_mask] - c.points.mean(axis=0)
    dq = np.minimum(np.abs(Q[:, 0] - Q[:, 1]), np.abs(Q[:, 0] + Q[:, 1])) / np.sqrt(2)
    inside = np.all(np.abs(Q[:, :2]) <= half - 1e-9, axis=1)
    assert np.all(dq[inside] > 0.125 * half - 1e-9)
    # closed shapes: only the front half (viewed from the shape's view axis) carries the X
    s = shapes.sphere(2000, target="x")
    assert np.all(s.points[s.target_mask, 2] >= -1e-12)


def test_blob_callable_and_array_targets():
    c = shapes.hemisphere(1200, target="blobs", rng=0)
    assert c.target.max() == pytest.approx(1.0) and c.target.min() >= 0
    c2 = shapes.sphere(300, target=lambda P, Nn: (P[:, 2] > 0).astype(float))
    np.testing.assert_array_equal(c2.target, c2.points[:, 2] > 0)
    w = np.linspace(0, 1, 300)
    np.testing.assert_array_equal(shapes.sphere(300, target=w).target, w)
    np.testing.assert_allclose(shapes.blob_target(np.zeros((1, 3)), [[0, 0, 0.1]], 0.1), np.exp(-0.5))
    with pytest.raises(InputError):
        shapes.sphere(300, target="stars")
    with pytest.raises(InputError):
        shapes.sphere(300, target=np.ones(5))


def test_farthest_point_sampling_compiled_matches_numpy():
    rng = np.random.default_rng(0)
    flat = np.c_[rng.random((2000, 2)), np.zeros(2000)]  # one grid layer in z
    clustered = np.r_[rng.normal(scale=1e-3, size=(1500, 3)), rng.normal(size=(50, 3)) * 10]
    for P, n in ((rng.normal(size=(3000, 3)), 200), (flat, 1500), (clustered, 300)):
        np.testing.assert_array_equal(shapes.farthest_point_sampling(P, n, start=7), shapes._fps_numpy(P, n, 7))
    idx = shapes.farthest_point_sampling(P, 50)
    assert len(set(idx.tolist())) == 50


# ---------------------------------------------------------------------- phantoms
@pytest.mark.parametrize("kind,base", [("hemisphere", 35.0), ("gaussian_dimple", 125.0)])
def test_phantom_stiffness_maps(kind, base):
    c = getattr(shapes, kind)(4000, rng=0)
    E = phantom_stiffness(c)
    b, incl = phantom_inclusions(kind)
    assert b == base and len(incl) == 3
    assert np.min(E) == pytest.approx(base)
    assert np.median(E) == pytest.approx(base)  # most of the surface is healthy tissue
    # at each inclusion centre the stiffness is the baseline + its contrast (exact)
    centres = np.array([i.center for i in incl])
    np.testing.assert_allclose(phantom_stiffness(centres, kind), base + np.array([i.delta for i in incl]))
    # contrasts of Sec. 4.4.2: > 2x on the hemisphere, ~1.4x on the dimple
    ratio = E.max() / base
    assert ratio > 2.0 if kind == "hemisphere" else 1.3 < ratio < 1.5
    # three separate stiff regions on the surface (connected components of E > base)
    import scipy.sparse as sp
    from scipy.spatial import cKDTree

    P = c.points[E > base + 1e-9]
    pairs = cKDTree(P).query_pairs(2.5 * c.h, output_type="ndarray")
    G = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(P), len(P)))
    assert sp.csgraph.connected_components(G, directed=False)[0] == 3
    # the spherical inclusions are dome-shaped: E decreases away from the peak
    i0 = incl[0] if incl[0].kind == "sphere" else incl[1]
    d = np.linalg.norm(c.points - np.array(i0.center), axis=1)
    near = np.argsort(d)[:30]
    assert np.corrcoef(d[near], E[near])[0, 1] < -0.9


def test_phantom_stiffness_needs_a_kind():
    with pytest.raises(InputError, match="kind"):
        phantom_stiffness(np.zeros((3, 3)))
    with pytest.raises(InputError, match="unknown phantom"):
        phantom_stiffness(np.zeros((3, 3)), "kidney")


# ---------------------------------------------------------------------- deformations
def _fd_jacobian(f, P, h=1e-6):
    J = np.empty((P.shape[0], 3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        J[:, :, k] = (f(P + e) - f(P - e)) / (2 * h)
    return J


DEFS = [
    Scale([1.3, 0.7, 1.1], center=[0.01, 0, -0.02]),
    Bend("x", 2.5), Bend(1, -3.0, center=[0, 0.01, 0]), Bend("z", 1.7),
    Twist("x", 2.0), Twist("y", -2.5, center=[0.01, 0, 0]), Twist(2, 3.0),
    random_deformation(0),
]


@pytest.mark.parametrize("dfm", DEFS, ids=[repr(d)[:30] for d in DEFS])
def test_deformation_jacobian_matches_finite_differences(dfm):
    P = np.random.default_rng(1).normal(scale=0.05, size=(200, 3))
    np.testing.assert_allclose(dfm.jacobian(P), _fd_jacobian(dfm.map, P), atol=1e-8)


def test_zero_bend_and_twist_are_identity_and_scale_is_exact():
    P = np.random.default_rng(2).normal(scale=0.05, size=(100, 3))
    for d in (Bend("x", 0.0), Bend("y", 0), Twist("z", 0.0), Twist("x", 0)):
        np.testing.assert_array_equal(d.map(P), P)
        np.testing.assert_array_equal(d.jacobian(P), np.broadcast_to(np.eye(3), (100, 3, 3)))
    s = Scale([2.0, 0.5, 3.0], center=[1.0, 0, 0])
    np.testing.assert_allclose(s.map(P), [1, 0, 0] + (P - [1, 0, 0]) * [2, 0.5, 3], rtol=1e-15)


def test_scaled_sphere_is_an_ellipsoid_with_exact_normals():
    a, b, c = 1.4, 0.6, 1.1
    s = shapes.sphere(1000, radius=1.0)
    e = Scale([a, b, c])(s)
    x, y, z = e.points.T
    np.testing.assert_allclose(x**2 / a**2 + y**2 / b**2 + z**2 / c**2, 1.0, rtol=1e-12)
    n_ref = _unit(np.c_[x / a**2, y / b**2, z / c**2])  # gradient of the implicit ellipsoid
    np.testing.assert_allclose(e.normals, n_ref, atol=1e-12)


def test_twist_and_bend_closed_forms():
    p = np.array([[0.02, 0.01, 0.05]])
    # twist about z by alpha * z: rotation of (x, y) by 3 * 0.05 rad, z unchanged
    th = 3.0 * 0.05
    want = [[0.02 * np.cos(th) - 0.01 * np.sin(th), 0.02 * np.sin(th) + 0.01 * np.cos(th), 0.05]]
    np.testing.assert_allclose(Twist("z", 3.0).map(p), want, rtol=1e-14)
    # Eq. 6.8, bending about y: x and z both move by c * y^2
    np.testing.assert_allclose(Bend("y", 2.0).map(p), [[0.02 + 2e-4, 0.01, 0.05 + 2e-4]], rtol=1e-14)
    # twist preserves the distance to its axis and the coordinate along it
    P = np.random.default_rng(3).normal(scale=0.05, size=(50, 3))
    Q = Twist("x", -2.0).map(P)
    np.testing.assert_allclose(Q[:, 0], P[:, 0])
    np.testing.assert_allclose(np.linalg.norm(Q[:, 1:], axis=1), np.linalg.norm(P[:, 1:], axis=1), rtol=1e-13)
    np.testing.assert_allclose(np.linalg.det(Twist("y", 2.0).jacobian(P)), 1.0, rtol=1e-12)


def test_deformed_normals_stay_orthogonal_to_deformed_tangents():
    c = shapes.pear(800, rng=1)
    dfm = random_deformation(7)
    out = dfm(c)
    # tangents of the undeformed surface: any vector orthogonal to the exact normal
    rng = np.random.default_rng(0)
    t = np.cross(c.normals, _unit(rng.normal(size=(c.n_points, 3))))
    t = _unit(t)
    h = 1e-6
    td = (dfm.map(c.points + h * t) - dfm.map(c.points - h * t)) / (2 * h)  # finite-difference image
    cosang = np.abs(np.einsum("ij,ij->i", out.normals, _unit(td)))
    assert cosang.max() < 1e-7
    np.testing.assert_allclose(np.linalg.norm(out.normals, axis=1), 1.0, atol=1e-12)
    # composition applies the steps in order
    P = c.points[:20]
    step = P
    for s in dfm.steps:
        step = s.map(step)
    np.testing.assert_allclose(dfm.map(P), step)


def test_random_deformation_matches_the_thesis_recipe():
    d = random_deformation(np.random.default_rng(3))
    kinds = [type(s).__name__ for s in d.steps]
    assert kinds == ["Scale", "Bend", "Bend", "Bend", "Twist", "Twist", "Twist"]
    assert np.all((d.steps[0].factors >= 0.6) & (d.steps[0].factors <= 1.4))
    assert all(-3 <= s.curvature <= 3 for s in d.steps[1:4])
    assert all(-3 <= s.rate <= 3 for s in d.steps[4:])
    assert [s.axis for s in d.steps[1:4]] == [0, 1, 2]
    e = random_deformation(3)
    P = np.random.default_rng(0).normal(size=(10, 3))
    np.testing.assert_array_equal(d.map(P), e.map(P))
    only_scale = random_deformation(0, bend=None, twist=None)
    assert len(only_scale.steps) == 1 and isinstance(only_scale, Compose)
    with pytest.raises(InputError):
        random_deformation(0, scale=(2, 1))


def test_deforming_shape_clouds_meshes_and_raw_clouds():
    c = shapes.banana(700, target="x", rng=2)
    d = Bend("z", 3.0).then(Twist("z", 2.0))
    out = d(c)
    assert isinstance(out, ShapeCloud)
    np.testing.assert_array_equal(out.target, c.target)
    np.testing.assert_allclose(out.landmarks["ends"], d.map(c.landmarks["ends"]))
    np.testing.assert_allclose(out.points, d.map(c.points))
    raw = PointCloud(np.asarray(c.points))
    moved = d(raw)
    assert type(moved) is PointCloud and "normals" not in moved.__dict__  # left to be estimated
    from heatfields.geometry.shapes import icosphere

    m = icosphere(0.05, 2)
    dm = Scale([1, 2, 1])(m)
    np.testing.assert_array_equal(dm.faces, m.faces)
    assert dm.volume > 0 and dm.volume == pytest.approx(2 * m.volume, rel=1e-12)
    np.testing.assert_allclose(d(np.asarray(c.points)), out.points)
    with pytest.raises(InputError):
        Bend("w", 1.0)
    with pytest.raises(InputError):
        Scale([1, 0, 1])


# ---------------------------------------------------------------------- noise
def test_gaussian_noise_has_the_requested_std():
    c = shapes.sphere(3000, radius=1.0)
    out = noise.gaussian_noise(c, 0.01, rng=0)
    dev = out.points - c.points
    assert dev.std() == pytest.approx(0.01, rel=0.03)
    assert abs(dev.mean()) < 3 * 0.01 / np.sqrt(dev.size)
    rel = noise.gaussian_noise(c, 0.5, rng=0, relative=True)
    assert (rel.points - c.points).std() == pytest.approx(0.5 * c.h, rel=0.03)
    assert "normals" not in out.__dict__  # re-estimated lazily
    kept = noise.gaussian_noise(c, 0.01, rng=0, keep_normals=True)
    np.testing.assert_allclose(kept.normals, c.normals, atol=1e-15)
    np.testing.assert_array_equal(noise.gaussian_noise(c, 0.01, rng=5).points, noise.gaussian_noise(c, 0.01, rng=5).points)


def test_random_holes_remove_exactly_the_points_near_centres():
    c = shapes.banana(2000, target="x", rng=0)
    centers = c.points[[10, 500, 1500]]
    out = noise.random_holes(c, 0, 0.005, centers=centers)
    d = np.linalg.norm(c.points[:, None] - centers[None], axis=2).min(axis=1)
    assert out.n_points == int(np.sum(d > 0.005))
    d_out = np.linalg.norm(out.points[:, None] - centers[None], axis=2).min(axis=1)
    assert d_out.min() > 0.005
    keep = d > 0.005
    np.testing.assert_array_equal(out.target, c.target[keep])
    np.testing.assert_allclose(out.normals, c.normals[keep], atol=1e-15)
    r = noise.random_holes(c, 10, 0.005, rng=1)
    assert r.n_points < c.n_points
    np.testing.assert_array_equal(noise.holes_mask(c, 10, 0.005, rng=1), noise.holes_mask(c, 10, 0.005, rng=1))


def test_remove_half_and_topological_noise():
    c = shapes.capsule(2000, rng=0)
    out = noise.remove_half(c, normal=[0, 0, 1.0])
    assert np.all(out.points[:, 2] >= c.points.mean(axis=0)[2])
    assert out.n_points == pytest.approx(1000, abs=40)
    r = noise.remove_half(c, rng=3)
    assert 0.35 * c.n_points < r.n_points < 0.65 * c.n_points
    t = noise.topological_noise(shapes.banana(3000, rng=0), rng=4)
    assert t.n_points < 0.5 * 3000
    with pytest.raises(GeometryError, match="leaves"):
        noise.random_holes(c, 0, 1.0, centers=[[0, 0, 0.0]])


def test_perturb_keypoints_returns_cloud_indices():
    c = shapes.banana(1500)
    idx = noise.perturb_keypoints(c, c.ends, 0.0, rng=0)
    np.testing.assert_array_equal(idx, c.index_of(c.ends))
    moved = noise.perturb_keypoints(c, idx, 0.02, rng=1)
    assert moved.shape == (2,) and np.all((0 <= moved) & (moved < c.n_points))


def test_voxel_downsample_keeps_one_point_per_occupied_voxel():
    c = shapes.plate(3000, target="blobs", rng=0)
    vox = 0.01
    out = noise.voxel_downsample(c, vox)
    o = c.points.min(axis=0)
    keys_in = np.floor((c.points - o) / vox).astype(int)
    occupied = {tuple(k) for k in keys_in}
    keys_out = [tuple(k) for k in np.floor((out.points - o) / vox).astype(int)]
    assert len(keys_out) == len(set(keys_out)) == len(occupied) == out.n_points
    assert set(keys_out) == occupied  # a centroid of a voxel's points lies in that voxel
    # brute-force check of the averages for one voxel
    k0 = keys_out[0]
    members = np.all(keys_in == np.array(k0), axis=1)
    np.testing.assert_allclose(out.points[0], c.points[members].mean(axis=0), atol=1e-15)
    np.testing.assert_allclose(out.colors[0], c.colors[members].mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(out.target[0], c.target[members].mean(), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(out.normals, axis=1), 1.0, atol=1e-12)
    with pytest.raises(GeometryError, match="voxel"):
        noise.voxel_downsample(c, 1.0)
