"""Mesh: validation and repair, normals, spacing, Laplacian spectrum, exact closest points, sampling."""

import numpy as np

import heatfields as hf
import pytest
import scipy.sparse.linalg as sla

from heatfields.errors import GeometryError, InputError
from heatfields.geometry.mesh import Mesh, closest_points_on_triangles
from heatfields.geometry.shapes import capsule_mesh, icosphere


# ---------------------------------------------------------------------- independent reference
def _ref_point_triangle(p, a, b, c):
    """Brute-force reference, independent of the Voronoi-region code: project on the plane and
    keep the projection if its barycentric coordinates are >= 0, else the best of the three
    clamped segment projections."""
    n = np.cross(b - a, c - a)
    nn = n @ n
    best, bq = np.inf, None
    if nn > 0:
        q = p - ((p - a) @ n) / nn * n
        # barycentric coordinates by areas
        la = np.cross(b - q, c - q) @ n / nn
        lb = np.cross(c - q, a - q) @ n / nn
        lc = 1.0 - la - lb
        if la >= -1e-14 and lb >= -1e-14 and lc >= -1e-14:
            return q, float(np.sum((p - q) ** 2))
    for u, w in ((a, b), (b, c), (c, a)):
        d = w - u
        t = 0.0 if d @ d == 0 else np.clip((p - u) @ d / (d @ d), 0.0, 1.0)
        q = u + t * d
        dd = float(np.sum((p - q) ** 2))
        if dd < best:
            best, bq = dd, q
    return bq, best


def _ref_many(p, A, B, C):
    """Vectorised form of :func:`_ref_point_triangle` for one query against many triangles."""
    n = np.cross(B - A, C - A)
    nn = np.einsum("ij,ij->i", n, n)
    best = np.full(A.shape[0], np.inf)
    ok = nn > 0
    s = np.where(ok, np.einsum("ij,ij->i", p - A, n) / np.where(ok, nn, 1.0), 0.0)
    q = p - s[:, None] * n
    la = np.einsum("ij,ij->i", np.cross(B - q, C - q), n) / np.where(ok, nn, 1.0)
    lb = np.einsum("ij,ij->i", np.cross(C - q, A - q), n) / np.where(ok, nn, 1.0)
    inside = ok & (la >= -1e-14) & (lb >= -1e-14) & (1 - la - lb >= -1e-14)
    best[inside] = np.sum((p - q[inside]) ** 2, axis=1)
    for U, W in ((A, B), (B, C), (C, A)):
        D = W - U
        dd = np.einsum("ij,ij->i", D, D)
        t = np.clip(np.einsum("ij,ij->i", p - U, D) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        e = np.sum((p - (U + t[:, None] * D)) ** 2, axis=1)
        best = np.where(inside, best, np.minimum(best, e))
    return best


def _brute_force(mesh, q):
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return np.sqrt(np.array([_ref_many(p, A, B, C).min() for p in q]))


def _irregular_mesh(rng):
    """A lumpy icosphere (jittered radii) plus one huge triangle floating beside it."""
    m = icosphere(1.0, 2)
    V = np.array(m.vertices) * (1.0 + 0.15 * rng.uniform(-1, 1, size=(m.n_vertices, 1)))
    big = np.array([[3.0, -4.0, -4.0], [3.0, 4.0, -4.0], [3.0, 0.0, 5.0]])
    F = np.vstack([m.faces, np.array([[0, 1, 2]]) + V.shape[0]])
    return Mesh(np.vstack([V, big]), F, orient=False)


# ---------------------------------------------------------------------- construction
def test_icosphere_is_closed_outward_and_has_known_counts():
    for s in (0, 1, 3):
        m = icosphere(2.0, s)
        assert m.n_vertices == 10 * 4**s + 2 and m.n_faces == 20 * 4**s
        assert m.is_closed
        np.testing.assert_allclose(np.linalg.norm(m.vertices, axis=1), 2.0, rtol=1e-12)
        assert m.volume > 0
    m = icosphere(2.0, 3)
    # inscribed polyhedron: slightly less than the ball (chord error ~ h^2 / 8R)
    assert 0.985 < m.volume / (4 / 3 * np.pi * 8) < 1.0
    assert np.all(np.einsum("ij,ij->i", m.vertex_normals, m.vertices / 2.0) > 0.999)


def test_winding_is_repaired_consistent_and_outward():
    ref = icosphere(1.0, 2)
    rng = np.random.default_rng(0)
    F = np.array(ref.faces)
    flip = rng.random(F.shape[0]) < 0.4
    F[flip] = F[flip][:, [0, 2, 1]]
    m = Mesh(ref.vertices, F)
    assert m.repairs["inconsistent_edges"] == 0
    assert m.repairs["flipped_faces"] == int(flip.sum())
    np.testing.assert_allclose(m.face_normals, ref.face_normals, atol=1e-12)
    # a mesh wound entirely inward is turned outward
    inv = Mesh(ref.vertices, np.array(ref.faces)[:, [0, 2, 1]])
    assert inv.volume > 0 and inv.repairs["flipped_faces"] == ref.n_faces
    # orient=False keeps what was given
    raw = Mesh(ref.vertices, F, orient=False)
    assert raw.repairs["inconsistent_edges"] > 0


def test_open_mesh_is_oriented_away_from_its_centroid():
    # a paraboloid cap z = x^2 + y^2 wound downward-facing as given: outward is the convex (-z) side
    g = np.linspace(-1, 1, 9)
    X, Y = np.meshgrid(g, g)
    V = np.c_[X.ravel(), Y.ravel(), (X**2 + Y**2).ravel()]
    idx = np.arange(81).reshape(9, 9)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    F = np.r_[np.c_[a, b, d], np.c_[a, d, c]]
    m = Mesh(V, F)
    centre = np.flatnonzero(np.all(np.isclose(V[:, :2], 0), axis=1))[0]
    assert m.vertex_normals[centre] == pytest.approx([0, 0, -1], abs=1e-12)
    assert m.boundary.sum() == 32 and not m.is_closed


def test_degenerate_duplicate_and_unreferenced_are_repaired_and_reported():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [5, 5, 5.0]])  # vertex 4 unused
    F = np.array([[0, 1, 2], [1, 3, 2], [2, 1, 0], [1, 1, 3]])  # duplicate (reversed) + degenerate
    m = Mesh(V, F)
    assert m.repairs["degenerate_faces"] == 1
    assert m.repairs["duplicate_faces"] == 1
    assert m.repairs["unreferenced_vertices"] == 1
    assert m.n_vertices == 4 and m.n_faces == 2
    np.testing.assert_array_equal(m.kept_vertex_index, [0, 1, 2, 3])
    assert m.area == pytest.approx(1.0)
    with pytest.raises(GeometryError, match="used by no face"):
        Mesh(V, F, remove_unreferenced=False)
    with pytest.raises(InputError, match="outside"):
        Mesh(V, [[0, 1, 7]])
    with pytest.raises(InputError, match="outside"):
        Mesh(V, [[0, -1, 2]])
    with pytest.raises(InputError, match=r"\(F, 3\)"):
        Mesh(V, [[0, 1, 2, 3]])
    with pytest.raises(GeometryError, match="degenerate"):
        Mesh(V, [[0, 0, 1]])
    with pytest.raises(InputError, match="NaN"):
        Mesh(np.r_[V[:3], [[np.nan, 0, 0]]], [[0, 1, 2]])


def test_h_is_mean_edge_length_and_normals_are_area_weighted():
    # unit square split along a diagonal: 4 sides of length 1 and one of sqrt(2)
    sq = Mesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    assert sq.h == pytest.approx((4 + np.sqrt(2)) / 5, rel=1e-14)
    # a "roof" of two triangles of different areas sharing the edge (0, 1)
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 1], [0.5, -3, 1]], dtype=float)
    m = Mesh(V, [[0, 1, 2], [1, 0, 3]], orient=False)
    n1 = np.cross(V[1] - V[0], V[2] - V[0])  # = 2 A1 n1
    n2 = np.cross(V[0] - V[1], V[3] - V[1])
    want = (n1 + n2) / np.linalg.norm(n1 + n2)
    np.testing.assert_allclose(m.vertex_normals[0], want, atol=1e-14)
    np.testing.assert_allclose(m.vertex_normals[2], n1 / np.linalg.norm(n1), atol=1e-14)
    np.testing.assert_allclose(m.face_areas, [np.linalg.norm(n1) / 2, np.linalg.norm(n2) / 2], rtol=1e-14)


# ---------------------------------------------------------------------- Laplacian
def test_sphere_laplacian_spectrum():
    R = 0.5
    m = icosphere(R, 3)
    L = hf.laplacian(m)
    assert L.kind == "mesh" and L.h == pytest.approx(m.h)
    C, M = L.C, L.M
    assert abs(C - C.T).max() < 1e-10
    np.testing.assert_allclose(np.asarray(C.sum(axis=1)).ravel(), 0.0, atol=1e-9)
    assert M.diagonal().sum() == pytest.approx(m.area, rel=1e-9)
    w = np.sort(sla.eigsh(C, k=9, M=M, sigma=-1e-2, which="LM", v0=np.ones(m.n_vertices))[0])
    assert abs(w[0]) < 1e-8
    # Laplace-Beltrami on a sphere: l (l + 1) / R^2, multiplicity 2 l + 1
    np.testing.assert_allclose(w[1:4], 2 / R**2, rtol=0.03)
    np.testing.assert_allclose(w[4:9], 6 / R**2, rtol=0.03)
    assert hf.laplacian(m) is L  # cached


def test_laplacian_failures_become_geometry_errors(monkeypatch):
    import robust_laplacian

    def boom(*a, **k):
        raise AssertionError("mesh is degenerate")

    monkeypatch.setattr(robust_laplacian, "mesh_laplacian", boom)
    with pytest.raises(GeometryError, match="robust_laplacian"):
        hf.laplacian(icosphere(1.0, 1))


# ---------------------------------------------------------------------- closest points
def test_point_triangle_voronoi_regions_closed_form():
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    P = np.array([
        [0.2, 0.3, 0.7],     # face: projection, distance 0.7
        [-1.0, -2.0, 0.5],   # vertex a
        [3.0, -0.5, 0.0],    # vertex b
        [-0.2, 4.0, -1.0],   # vertex c
        [0.5, -2.0, 0.0],    # edge ab
        [-3.0, 0.4, 1.0],    # edge ca
        [1.0, 1.0, 0.0],     # edge bc (midpoint)
    ])
    want = np.array([[0.2, 0.3, 0], a, b, c, [0.5, 0, 0], [0, 0.4, 0], [0.5, 0.5, 0]])
    q, d2, bary = closest_points_on_triangles(P, *(np.broadcast_to(v, P.shape) for v in (a, b, c)))
    np.testing.assert_allclose(q, want, atol=1e-15)
    np.testing.assert_allclose(d2, np.sum((P - want) ** 2, axis=1), atol=1e-14)
    np.testing.assert_allclose(bary.sum(axis=1), 1.0, atol=1e-15)
    assert np.all(bary >= -1e-15)


def test_point_triangle_matches_reference_and_handles_degenerate():
    rng = np.random.default_rng(4)
    T = rng.normal(size=(400, 3, 3))
    T[:50, 2] = 0.3 * T[:50, 0] + 0.7 * T[:50, 1]  # collinear (zero area)
    T[50:60, 1] = T[50:60, 0]  # two coincident vertices
    P = rng.normal(size=(400, 3)) * 2
    q, d2, _ = closest_points_on_triangles(P, T[:, 0], T[:, 1], T[:, 2])
    ref = np.array([_ref_point_triangle(p, *t)[1] for p, t in zip(P, T)])
    np.testing.assert_allclose(d2, ref, rtol=1e-10, atol=1e-13)
    ref_v = np.array([_ref_many(p, t[None, 0], t[None, 1], t[None, 2])[0] for p, t in zip(P, T)])
    np.testing.assert_allclose(ref_v, ref, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(np.sum((q - P) ** 2, axis=1), d2, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("use_numba", [True, False])
def test_mesh_closest_point_equals_brute_force(use_numba):
    rng = np.random.default_rng(7)
    m = _irregular_mesh(rng)
    near = np.asarray(m.vertices)[rng.choice(m.n_vertices, 60)] + rng.normal(scale=0.05, size=(60, 3))
    far = rng.normal(scale=4.0, size=(60, 3))
    on = m.sample_surface(20, rng)[0]
    q = np.vstack([near, far, on, [[0.0, 0.0, 0.0]]])
    p, d, f = m._closest_chunk(q, use_numba=use_numba)
    ref = _brute_force(m, q)
    np.testing.assert_allclose(d, ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(p - q, axis=1), d, rtol=1e-10, atol=1e-12)
    # the returned point lies on the returned face
    tri = np.asarray(m.vertices)[np.asarray(m.faces)[f]]
    back = np.array([_ref_many(pp, t[None, 0], t[None, 1], t[None, 2])[0] for pp, t in zip(p, tri)])
    assert np.all(back < 1e-20)
    np.testing.assert_allclose(d[120:140], 0.0, atol=1e-12)


def test_closest_point_batch_api_and_sphere_distance():
    m = icosphere(1.0, 4)
    rng = np.random.default_rng(1)
    q = rng.normal(size=(3000, 3))
    p, d, f = m.closest_point(q, chunk=700)
    r = np.linalg.norm(q, axis=1)
    # flat facets lie inside the sphere by at most the sagitta of the largest facet
    sag = (np.max(m.edge_lengths) / np.sqrt(3)) ** 2 / 2
    assert np.all(np.abs(d - np.abs(r - 1.0)) <= sag + 1e-12)
    p1, d1, f1 = m.closest_point(q[0])
    assert p1.shape == (1, 3) and d1[0] == pytest.approx(d[0])
    with pytest.raises(InputError):
        m.closest_point(np.ones((3, 2)))


# ---------------------------------------------------------------------- conversions, sampling
def test_sample_points_is_area_uniform_and_on_the_surface():
    # two triangles of areas 1 and 3 (not coplanar)
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0], [0, 0, 2], [0, 3, 2.0]])
    m = Mesh(V, [[0, 1, 2], [0, 3, 4]], orient=False)
    np.testing.assert_allclose(m.face_areas, [1.0, 3.0])
    n = 8000
    pts, face, bary = m.sample_surface(n, rng=3)
    frac = np.mean(face == 1)
    assert abs(frac - 0.75) < 4 * np.sqrt(0.75 * 0.25 / n)  # 4-sigma binomial band
    assert np.all(bary >= 0) and np.allclose(bary.sum(axis=1), 1)
    # uniform inside a triangle: the mean barycentric coordinates are (1/3, 1/3, 1/3)
    np.testing.assert_allclose(bary.mean(axis=0), 1 / 3, atol=4 * np.sqrt(1 / 18 / n))
    _, d, _ = m.closest_point(pts)
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    a = m.sample_surface(50, rng=9)[0]
    b = m.sample_surface(50, rng=9)[0]
    np.testing.assert_array_equal(a, b)


def test_to_pointcloud_and_sample_points_carry_normals():
    m = icosphere(1.0, 2)
    c = m.to_pointcloud()
    np.testing.assert_array_equal(c.points, m.vertices)
    np.testing.assert_allclose(c.normals, m.vertex_normals)
    s = m.sample_points(500, rng=0)
    assert s.n_points == 500
    assert np.all(np.einsum("ij,ij->i", s.normals, s.points) > 0.98)
    sf = m.sample_points(200, rng=0, normals="face")
    _, _, f = m.closest_point(sf.points)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", sf.normals, m.face_normals[f])), 1.0, atol=1e-9)


def test_capsule_mesh_is_closed_outward_with_the_right_volume():
    r, L = 0.02, 0.1
    m = capsule_mesh(r, L, n_around=48, n_cap=12)
    assert m.is_closed and m.repairs["flipped_faces"] == 0
    assert m.volume == pytest.approx(np.pi * r**2 * L + 4 / 3 * np.pi * r**3, rel=0.01)
    V = np.asarray(m.vertices)
    axis_pt = np.c_[np.zeros(len(V)), np.zeros(len(V)), np.clip(V[:, 2], -L / 2, L / 2)]
    np.testing.assert_allclose(np.linalg.norm(V - axis_pt, axis=1), r, rtol=1e-12)
    assert np.all(np.einsum("ij,ij->i", m.vertex_normals, V - axis_pt) > 0)


def test_rigid_motion_keeps_spacing_and_distances():
    from scipy.spatial.transform import Rotation

    m = icosphere(1.0, 2)
    R = Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix()
    t = np.array([1.0, 2.0, -0.5])
    mt = m.transformed(R, t)
    assert mt.h == pytest.approx(m.h, rel=1e-12) and mt.area == pytest.approx(m.area, rel=1e-12)
    q = np.random.default_rng(0).normal(size=(50, 3))
    np.testing.assert_allclose(mt.closest_point(q @ R.T + t)[1], m.closest_point(q)[1], rtol=1e-9, atol=1e-12)


def test_each_piece_is_oriented_separately_and_triangle_soups_are_left_alone():
    a = icosphere(1.0, 2)
    b = icosphere(0.5, 2, center=[5.0, 0, 0])
    F = np.vstack([a.faces, np.asarray(b.faces)[:, [0, 2, 1]] + a.n_vertices])  # second sphere inward
    m = Mesh(np.vstack([a.vertices, b.vertices]), F)
    assert m.repairs["flipped_faces"] == b.n_faces
    assert m.volume == pytest.approx(a.volume + b.volume, rel=1e-12)
    # unconnected triangles carry no orientation information: nothing is flipped
    V = np.asarray(a.vertices)[np.asarray(a.faces)].reshape(-1, 3)
    soup = Mesh(V, np.arange(V.shape[0]).reshape(-1, 3)[:, [0, 2, 1]])
    assert soup.repairs["flipped_faces"] == 0 and soup.volume == pytest.approx(-a.volume, rel=1e-12)
