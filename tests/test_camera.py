"""Virtual depth camera (heatfields.geometry.camera): closed-form ray intersections, occlusion,
grazing drop-out, range noise, determinism, normals, procedural meshes and virtual scans."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.errors import GeometryError, InputError
from heatfields.geometry import DepthCamera, Mesh, look_at, shape_mesh, shapes, virtual_scan
from heatfields.geometry.camera import SCAN_SHAPES, raycast_numpy


def _plane_mesh(z0: float = 0.0, half: float = 1.0) -> Mesh:
    g = np.linspace(-half, half, 11)
    X, Y = np.meshgrid(g, g, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z0)], axis=1)
    idx = np.arange(X.size).reshape(11, 11)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return Mesh(V, F, name="plane")


def test_look_at_axes():
    T = look_at([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], up=[0.0, 0.0, 1.0])
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], [-1.0, 0.0, 0.0], atol=1e-12)  # looks at the target
    np.testing.assert_allclose(R[:, 1], [0.0, 0.0, -1.0], atol=1e-12)  # image y is down = -up
    np.testing.assert_allclose(T[:3, 3], [1.0, 0.0, 0.0])
    with pytest.raises(InputError, match="parallel"):
        look_at([0, 0, 1.0], [0, 0, 0], up=[0, 0, 1.0])
    with pytest.raises(InputError, match="coincide"):
        look_at([0, 0, 1.0], [0, 0, 1.0])


def test_plane_depth_equals_closed_form():
    """A plane z = 0 seen from (0, 0, h) straight down: the depth of every pixel is h (z-depth)
    and the range along the ray is h / cos(angle)."""
    h = 0.5
    cam = DepthCamera(64, 48, fov_deg=60.0, max_incidence_deg=90.0)
    T = look_at([0.0, 0.0, h], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    sc = cam.capture(_plane_mesh(), T, noise=0.0, normals="exact")
    assert sc.cloud.n_points == 64 * 48  # the plane fills the view
    np.testing.assert_allclose(sc.depth, h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sc.cloud.points[:, 2], 0.0, atol=1e-12)
    # the points are where the pixel rays meet the plane: x = h (j - cx) / fx, up to the pose's axes
    d = cam.ray_directions()[sc.pixels[:, 0] * cam.width + sc.pixels[:, 1]]
    Pw = h * d @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(sc.cloud.points, Pw, atol=1e-12)
    np.testing.assert_allclose(sc.cloud.normals, np.tile([0.0, 0.0, 1.0], (sc.cloud.n_points, 1)), atol=1e-12)


def _sphere_setup(radius=0.1, eye=(0.3, -0.2, 0.25), width=96):
    mesh = shapes.icosphere(radius, 4)
    cam = DepthCamera(width, width, fov_deg=50.0, max_incidence_deg=90.0)
    T = look_at(eye, [0.0, 0.0, 0.0], up=[0.0, 0.0, 1.0])
    return mesh, cam, T, np.asarray(eye, dtype=float)


def test_sphere_depths_equal_ray_intersections_and_points_lie_on_mesh():
    mesh, cam, T, eye = _sphere_setup()
    sc = cam.capture(mesh, T, noise=0.0)
    P = sc.cloud.points
    # every returned point lies on the mesh (exact ray-triangle hits)
    _, dist, _ = mesh.closest_point(P)
    assert dist.max() < 1e-9
    # and on the near side: (p - c) . (eye - c) > 0 (back faces and the far side are occluded)
    assert np.all(P @ eye > 0)
    # range = the closed-form intersection of the ray with the plane of the face it hit
    u = (P - eye) / np.linalg.norm(P - eye, axis=1, keepdims=True)
    t = np.linalg.norm(P - eye, axis=1)
    n, a = mesh.face_normals[sc.faces], mesh.vertices[mesh.faces[sc.faces, 0]]
    t_face = np.einsum("ij,ij->i", n, a - eye) / np.einsum("ij,ij->i", n, u)
    np.testing.assert_allclose(t, t_face, rtol=1e-12)
    # ... and of the exact sphere |eye + t u| = R: the facets lie inside it by at most the
    # sagitta R (1 - cos(rho / R)) (rho ~ 4.5 mm circumradius: 1e-4 m), seen along the ray
    # as sagitta / cos(incidence); compare where the incidence is below 60 degrees
    b = u @ eye
    t_sphere = -b - np.sqrt(b * b - (eye @ eye - 0.1**2))
    assert np.all(t >= t_sphere - 1e-12)  # facets are inside the sphere: hit no earlier
    m = sc.incidence_deg < 60.0
    assert m.sum() > 500
    assert np.max(t[m] - t_sphere[m]) < 2 * 1.1e-4
    # every ray that would hit the exact sphere deep inside its silhouette returns a point
    d_all = cam.ray_directions() @ T[:3, :3].T
    d_all /= np.linalg.norm(d_all, axis=1, keepdims=True)
    bb = d_all @ eye
    disc = bb * bb - (eye @ eye - 0.098**2)
    assert np.all(sc.depth.ravel()[disc > 0] > 0)


def test_numba_zbuffer_matches_numpy_reference():
    mesh = shapes.icosphere(0.1, 2)
    cam = DepthCamera(40, 30, fov_deg=55.0)
    T = look_at([0.25, 0.1, -0.2], [0.01, 0.0, 0.0], up=[0.0, 0.0, 1.0])
    z1, f1 = cam.render(mesh, T, backend="numba")
    z2, f2 = cam.render(mesh, T, backend="numpy")
    hit = np.isfinite(z2)
    assert hit.sum() > 200
    np.testing.assert_array_equal(np.isfinite(z1), hit)
    np.testing.assert_allclose(z1[hit], z2[hit], rtol=1e-12)
    # the faces agree except on rays through a shared edge (same depth either way)
    assert np.mean(f1[hit] == f2[hit]) > 0.98
    # the reference ray caster on one ray hitting a triangle head-on
    V = np.array([[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]])
    t, f = raycast_numpy(np.array([[0.0, 0.0, 1.0], [5.0, 0.0, 1.0]]), V, np.array([[0, 1, 2]]))
    np.testing.assert_allclose(t, [2.0, np.inf])
    np.testing.assert_array_equal(f, [0, -1])


def test_grazing_dropout_removes_exactly_the_points_past_the_angle():
    mesh, cam_all, T, eye = _sphere_setup()
    full = cam_all.capture(mesh, T, noise=0.0)
    cam60 = DepthCamera(cam_all.width, cam_all.height, fx=cam_all.fx, max_incidence_deg=60.0)
    part = cam60.capture(mesh, T, noise=0.0)
    # incidence from the analytic ray and the hit face's normal
    P = full.true_points
    u = (P - eye) / np.linalg.norm(P - eye, axis=1, keepdims=True)
    ang = np.rad2deg(np.arccos(np.abs(np.einsum("ij,ij->i", u, full.true_normals))))
    np.testing.assert_allclose(ang, full.incidence_deg, atol=1e-9)
    want = {tuple(p) for p, a in zip(full.pixels.tolist(), ang) if a <= 60.0}
    got = {tuple(p) for p in part.pixels.tolist()}
    assert got == want
    assert 0 < len(got) < full.cloud.n_points
    # on a sphere the incidence at a point is the angle between the ray and (p - c) / R
    a_sphere = np.rad2deg(np.arccos(np.abs(np.einsum("ij,ij->i", u, P / np.linalg.norm(P, axis=1, keepdims=True)))))
    assert np.max(np.abs(a_sphere - ang)) < 3.0  # facet normals vs the sphere's: a few degrees


def test_noise_std_matches_sigma_and_is_deterministic():
    mesh, cam, T, eye = _sphere_setup(width=192)
    clean = cam.capture(mesh, T, noise=0.0)
    sigma = 0.001
    a = cam.capture(mesh, T, noise=sigma, rng=7)
    b = cam.capture(mesh, T, noise=sigma, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a.cloud.points, b.cloud.points)
    c = cam.capture(mesh, T, noise=sigma, rng=8)
    assert not np.array_equal(a.cloud.points, c.cloud.points)
    np.testing.assert_array_equal(a.pixels, clean.pixels)
    # the error is along the ray: r_noisy - r_true ~ N(0, sigma^2)
    e = np.linalg.norm(a.cloud.points - eye, axis=1) - np.linalg.norm(clean.cloud.points - eye, axis=1)
    lateral = np.cross(a.cloud.points - clean.cloud.points, (clean.cloud.points - eye))
    assert np.abs(lateral).max() < 1e-12 * 10
    n = e.size
    assert n > 5000
    # standard error of a sample std is sigma / sqrt(2 n) (~0.9 % here): allow 5 of them
    assert abs(e.std() / sigma - 1.0) < 5.0 / np.sqrt(2 * n)
    assert abs(e.mean()) < 5.0 * sigma / np.sqrt(n)


def test_depth_quantisation():
    mesh, _, T, eye = _sphere_setup()
    q = 0.002
    cam = DepthCamera(64, 64, fov_deg=50.0, depth_resolution=q)
    sc = cam.capture(mesh, T)
    z = sc.depth[np.isfinite(sc.depth)]
    np.testing.assert_allclose(z / q, np.round(z / q), atol=1e-9)


def test_normals_face_the_camera_and_agree_with_the_surface():
    for name, view in (("bowl", "+z"), ("banana", "oblique"), ("cup", [0.3, -1.0, 0.6])):
        sc = virtual_scan(name, view=view, n_points=4000, noise=0.0005, rng=1, return_scan=True)
        cl = sc.cloud
        np.testing.assert_allclose(cl.viewpoint, sc.eye)
        facing = np.einsum("ij,ij->i", cl.normals, sc.eye - cl.points) > 0
        assert facing.mean() >= 0.99, name
        agree = np.einsum("ij,ij->i", cl.normals, sc.true_normals) > 0
        assert agree.mean() >= 0.99, name


def test_camera_that_sees_nothing_raises():
    mesh, cam, _, _ = _sphere_setup()
    T_away = look_at([0.3, 0.0, 0.0], [1.0, 0.0, 0.0], up=[0.0, 0.0, 1.0])
    with pytest.raises(GeometryError, match="sees 0 point"):
        cam.scan(mesh, T_away)
    with pytest.raises(InputError, match="PointCloud"):
        cam.scan(shapes.sphere(200).subset(np.arange(100)), look_at([1, 0, 0], [0, 0, 0]))
    with pytest.raises(InputError, match="rotation"):
        cam.scan(mesh, np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(InputError, match="unknown shape"):
        shape_mesh("teapot")


def test_shape_meshes_carry_the_procedural_shapes():
    """The shape clouds of heatfields.geometry.shapes lie on shape_mesh's meshes (within the
    chordal error of the discretisation), so scanning the mesh is scanning the shape."""
    for name in SCAN_SHAPES:
        m = shape_mesh(name)
        if name == "bumpy":
            assert m.is_closed
            continue
        cloud = getattr(shapes, name)(n=600)
        _, d, _ = m.closest_point(cloud.points)
        assert d.max() < 1e-4, (name, d.max())
        assert m.is_closed == bool(cloud.params["closed"]), name
    # a ShapeCloud can be scanned directly; a moved one is refused
    cam = DepthCamera(48, 48, fov_deg=50.0)
    T = look_at([0.0, -0.4, 0.2], [0.0, 0.0, 0.04])
    assert cam.scan(shapes.cup(n=800), T, rng=0).n_points > 100
    with pytest.raises(GeometryError, match="moved or deformed"):
        cam.scan(shapes.cup(n=800, center=[0.0, 0.0, 0.01]), T)


def test_virtual_scan_is_open_partial_and_about_the_requested_size():
    for name in ("banana", "bent_capsule", "bowl", "cup", "bumpy"):
        cl = virtual_scan(name, n_points=6000, rng=0)
        assert 0.85 * 6000 <= cl.n_points <= 1.15 * 6000, (name, cl.n_points)
        assert cl.boundary.sum() > 50, name  # an open scan has a rim
    # the concave inside of the bowl is seen from above, its underside from below
    top = virtual_scan("bowl", view="+z", n_points=3000, noise=0.0, rng=0, return_scan=True)
    bot = virtual_scan("bowl", view="-z", n_points=3000, noise=0.0, rng=0, return_scan=True)
    assert np.all(top.true_normals[:, 2] > 0) and np.all(bot.true_normals[:, 2] < 0)
    # a closed shape shows at most half of itself (the near side): all points towards the eye
    sc = virtual_scan("sphere", view="+x", n_points=3000, noise=0.0, return_scan=True)
    assert np.all(sc.cloud.points[:, 0] > 0)
