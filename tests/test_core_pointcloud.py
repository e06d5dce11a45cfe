"""PointCloud: spacing, normals, boundary, frames, validation."""

import numpy as np
import pytest

import heatfields as hf
from heatfields.errors import GeometryError, InputError

from _shapes import fibonacci_sphere, jittered_square, random_rotation


def test_sphere_normals_are_outward_and_accurate():
    P = fibonacci_sphere(3000)
    c = hf.PointCloud(P)
    cosang = np.einsum("ij,ij->i", c.normals, P)
    assert np.all(cosang > 0.99)  # PCA on 16 neighbours of a unit sphere: error << 1 degree


def test_normals_consistent_after_rigid_motion():
    P = fibonacci_sphere(2000)
    R, t = random_rotation(3), np.array([0.3, -1.0, 2.0])
    c = hf.PointCloud(P @ R.T + t)
    cosang = np.einsum("ij,ij->i", c.normals, (P @ R.T))
    assert np.all(cosang > 0.99)


def test_viewpoint_orients_single_view_scan():
    P = jittered_square(40)
    up = hf.PointCloud(P, viewpoint=[0, 0, 1.0]).normals
    down = hf.PointCloud(P, viewpoint=[0, 0, -1.0]).normals
    np.testing.assert_allclose(up[:, 2], 1.0, atol=1e-9)
    np.testing.assert_allclose(down[:, 2], -1.0, atol=1e-9)


def test_spacing_h_of_regular_grid():
    n = 30
    g = (np.arange(n) + 0.5) / n
    x, y = np.meshgrid(g, g)
    c = hf.PointCloud(np.c_[x.ravel(), y.ravel(), np.zeros(n * n)])
    assert c.h == pytest.approx(1.0 / n, rel=1e-9)  # every nearest neighbour is one cell away


def test_boundary_of_square_and_closed_sphere():
    c = hf.PointCloud(jittered_square(40, jitter=0.1))
    P = c.points
    edge = np.max(np.abs(P[:, :2]), axis=1) > 0.5 - 1.0 / 40
    interior = np.max(np.abs(P[:, :2]), axis=1) < 0.5 - 3.0 / 40
    assert c.boundary[edge].mean() > 0.95
    assert not c.boundary[interior].any()
    assert not hf.PointCloud(fibonacci_sphere(2000)).boundary.any()


def test_frames_orthonormal_right_handed():
    c = hf.PointCloud(fibonacci_sphere(500))
    F = c.frames
    np.testing.assert_allclose(np.einsum("nji,njk->nik", F, F), np.broadcast_to(np.eye(3), F.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(F), 1.0, atol=1e-12)
    np.testing.assert_allclose(F[:, :, 2], c.normals, atol=1e-12)


@pytest.mark.parametrize(
    "points, error",
    [
        (np.array([[0, 0, np.nan]] * 40), InputError),
        (np.array([[0, 0, np.inf]] * 40), InputError),
        (np.zeros((40, 2)), InputError),
        (np.random.default_rng(0).normal(size=(10, 3)), GeometryError),  # fewer than k+1 points
        (np.c_[np.linspace(0, 1, 50), np.linspace(0, 2, 50), np.linspace(0, 3, 50)], GeometryError),  # collinear
    ],
)
def test_bad_clouds_raise(points, error):
    with pytest.raises(error):
        hf.PointCloud(points)


def test_duplicates_raise_or_merge():
    P = fibonacci_sphere(200)
    Pd = np.vstack([P, P[:5]])
    with pytest.raises(GeometryError, match="coincide"):
        hf.PointCloud(Pd)
    c = hf.PointCloud(Pd, on_duplicates="merge")
    assert c.n_points == 200
    np.testing.assert_array_equal(c.kept_index, np.arange(200))
    hf.laplacian(c)  # no assertion inside robust_laplacian


def test_index_validation():
    c = hf.PointCloud(fibonacci_sphere(100))
    with pytest.raises(InputError, match="out of range"):
        c.check_indices([0, 100])
    with pytest.raises(InputError):
        c.check_indices([-1])


def test_nearest_queries():
    P = fibonacci_sphere(500)
    c = hf.PointCloud(P)
    d, idx = c.nearest(P[[3, 7]] * 1.1)
    np.testing.assert_array_equal(idx, [3, 7])
    np.testing.assert_allclose(d, 0.1, rtol=1e-12)


def _orientation_clouds():
    g = np.linspace(0.0, 1.0, 30)
    X, Y = np.meshgrid(g, g)
    grid = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]  # exact ties in every weight and distance
    two = np.vstack([fibonacci_sphere(1500), fibonacci_sphere(800) * 0.5 + [5.0, 0.0, 0.0]])
    noise = np.random.default_rng(1).normal(size=(2500, 3))  # no surface: many near-ties, mixed signs
    return {"sphere": fibonacci_sphere(3000), "square": jittered_square(50), "grid": grid, "two pieces": two,
            "noise": noise}


@pytest.mark.parametrize("name", list(_orientation_clouds()))
def test_compiled_orientation_equals_the_scipy_path(name):
    """The compiled covariances and spanning-tree signs are the numpy/scipy path's exactly: the
    same tree (Kruskal in scipy's (w, i, j) order, ties included), signs and piece labels."""
    from heatfields._numba import HAVE_NUMBA
    from heatfields.geometry._orient import covariances_kernel
    from heatfields.geometry.pointcloud import _covariances_numpy, _mst_signs, _mst_signs_scipy, pca_normals

    if not HAVE_NUMBA:
        pytest.skip("numba disabled: the compiled path is the scipy one")
    P = _orientation_clouds()[name]
    idx = hf.PointCloud(P).knn[1]
    np.testing.assert_allclose(covariances_kernel(P, idx), _covariances_numpy(P, idx), rtol=1e-12, atol=1e-15)
    n0 = pca_normals(P, idx)
    s1, l1, c1 = _mst_signs(n0, idx)
    s0, l0, c0 = _mst_signs_scipy(n0, idx)
    assert c1 == c0 and (c0 == 2) == (name == "two pieces")
    np.testing.assert_array_equal(l1, l0)
    np.testing.assert_array_equal(s1, s0)


def test_compiled_orientation_equals_the_scipy_path_on_the_bottle(shared_data):
    """The issue's scene (12k points of bottle.obj): the 16 nearest of the shared query, the same
    spanning-tree signs and labels."""
    from heatfields.geometry.pointcloud import _mst_signs, _mst_signs_scipy, pca_normals

    f = shared_data / "bottle.obj"
    if not f.exists():
        pytest.skip("bottle.obj not in ../shared/data")
    V = np.asarray(hf.geometry.load(f, as_cloud=True, on_duplicates="merge").points)
    P = V[np.random.default_rng(0).choice(V.shape[0], 12000, replace=False)]
    from heatfields.spatial import KDTree

    idx = hf.PointCloud(P).knn[1]
    np.testing.assert_array_equal(idx, KDTree(P).query(P, k=16)[1])  # the shared query's first 16 columns
    n0 = pca_normals(P, idx)
    for a, b in zip(_mst_signs(n0, idx), _mst_signs_scipy(n0, idx)):
        np.testing.assert_array_equal(a, b)


def test_knn_shares_one_query_with_the_neighbour_table():
    """knn (k = 16) comes from one query of SHARED_NEIGHBOURS neighbours that also fills the
    table of neighbours(31): equal to a direct 16-query when distances are distinct, and with
    equidistant neighbours inside the 16 (pykdtree); with the 16th and 17th tied (a regular
    grid) the direct query answers and the table waits for its own query."""
    from heatfields.geometry.pointcloud import SHARED_NEIGHBOURS
    from heatfields.spatial import KDTree

    P = fibonacci_sphere(6000) @ random_rotation(4).T
    c = hf.PointCloud(P)
    d, i = c.knn
    d0, i0 = KDTree(P).query(P, k=16)
    np.testing.assert_array_equal(i, i0)
    np.testing.assert_array_equal(d, d0)
    assert "_neighbour_table" in c.__dict__ and c.neighbours(SHARED_NEIGHBOURS)[0].shape[1] == SHARED_NEIGHBOURS
    np.testing.assert_array_equal(c.neighbours(31)[1], KDTree(P).query(P, k=31)[1])
    # a mirror-symmetric sphere (pykdtree's batch path): points on the mirror plane (in close
    # pairs, so that the 16th and 17th neighbours are not a mirror pair) see the others in
    # equidistant mirror pairs inside their 16 nearest
    x = np.random.default_rng(3).normal(size=(12000, 3))
    x = x[x[:, 0] > 0.02] / np.linalg.norm(x[x[:, 0] > 0.02], axis=1, keepdims=True)
    t = np.linspace(0.0, 6.0, 9)
    pl = np.c_[np.zeros(9), np.cos(t), np.sin(t)]
    M = np.vstack([x, x * [-1.0, 1.0, 1.0], pl, 0.999 * pl])
    dm, im = KDTree(M).query(M, k=31)
    assert np.all(dm[:, 16] > dm[:, 15]) and np.any(dm[:, 1:16] == dm[:, :15])
    cm = hf.PointCloud(M)
    np.testing.assert_array_equal(cm.knn[1], KDTree(M).query(M, k=16)[1])
    assert ("_neighbour_table" in cm.__dict__) == (KDTree(M).backend == "pykdtree")
    g = np.linspace(0.0, 1.0, 25)
    X, Y = np.meshgrid(g, g)
    G = np.c_[X.ravel(), Y.ravel(), 0.1 * X.ravel() ** 2]
    cg = hf.PointCloud(G)
    dg, ig = cg.knn
    assert "_neighbour_table" not in cg.__dict__  # ties among the first 17: no shared table
    np.testing.assert_array_equal(ig, KDTree(G).query(G, k=16)[1])


def test_components_from_the_normals_equal_the_graph_components():
    """The orientation's spanning forest hands its pieces to PointCloud.components: the same
    count and labels as the connected components of the k-NN graph."""
    import scipy.sparse as sp

    P = np.vstack([fibonacci_sphere(1200), 0.5 * fibonacci_sphere(700) + [4.0, 0.0, 0.0], jittered_square(20) + 9.0])
    c = hf.PointCloud(P)
    _ = c.normals
    n, lab = c.components
    idx = c.knn[1]
    G = sp.coo_matrix((np.ones(idx.size), (np.repeat(np.arange(len(P)), idx.shape[1]), idx.ravel())),
                      shape=(len(P), len(P)))
    n0, lab0 = sp.csgraph.connected_components(G.tocsr(), directed=False)
    assert n == n0 == 3
    np.testing.assert_array_equal(lab, lab0)


def test_boundary_from_the_orientation_rule_equals_the_oriented_frames_boundary():
    """The automatic rule's boundary mask (unoriented PCA normals) is kept as PointCloud.boundary:
    the same mask as the boundary test on the oriented frames (an open square, a sphere)."""
    from heatfields.geometry.pointcloud import boundary_mask

    for P in (jittered_square(40), fibonacci_sphere(2000)):
        c = hf.PointCloud(P)
        _ = c.normals
        assert "boundary" in c.__dict__
        ref = boundary_mask(c.points, c.frames, c.knn[1])
        np.testing.assert_array_equal(c.boundary, ref)
    assert c.boundary.sum() == 0 and hf.PointCloud(jittered_square(40)).boundary.sum() > 0


@pytest.mark.parametrize("name", list(_orientation_clouds()))
def test_compiled_boundary_test_equals_the_angle_sort(name):
    """The sign-based gap test (pseudo-angle sort, u . v < 0 or u x v < 0) marks the same
    boundary points as the sorted arctan2 angles, on clouds with and without open boundary."""
    from heatfields._numba import HAVE_NUMBA
    from heatfields.geometry.pointcloud import _boundary_mask_angles, boundary_mask

    if not HAVE_NUMBA:
        pytest.skip("numba disabled: the angle version answers")
    P = _orientation_clouds()[name]
    c = hf.PointCloud(P)
    ref = _boundary_mask_angles(c.points, c.frames, c.knn[1])
    np.testing.assert_array_equal(boundary_mask(c.points, c.frames, c.knn[1]), ref)
    if name in ("square", "grid"):
        assert 0 < ref.sum() < 0.5 * len(P)  # the edges of an open square


def test_boundary_test_on_a_rotated_lattice_with_collinear_neighbours():
    """A square lattice in a generic orientation: every interior point has collinear neighbours
    ((1, 0) and (2, 0) steps: the same direction, up to the rounding of the projection) and
    largest angular gap 45 degrees, so it is not a boundary point; the outer ring is (its
    neighbours lie in a half-plane)."""
    from heatfields.geometry.pointcloud import _boundary_mask_angles, boundary_mask

    g = np.arange(30) * 1e-3
    X, Y = np.meshgrid(g, g, indexing="ij")
    flat = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    R = random_rotation(np.random.default_rng(8))
    P = flat @ R.T + [0.3, -0.2, 0.7]
    c = hf.PointCloud(P)
    i, j = np.unravel_index(np.arange(P.shape[0]), X.shape)
    interior = (i >= 2) & (i <= 27) & (j >= 2) & (j <= 27)
    ring = (i == 0) | (i == 29) | (j == 0) | (j == 29)
    for mask in (boundary_mask(c.points, c.frames, c.knn[1]), _boundary_mask_angles(c.points, c.frames, c.knn[1])):
        assert not mask[interior].any()
        assert mask[ring].all()
    np.testing.assert_array_equal(boundary_mask(c.points, c.frames, c.knn[1]),
                                  _boundary_mask_angles(c.points, c.frames, c.knn[1]))


def test_compiled_boundary_test_with_two_neighbours_one_pseudo_angle_apart():
    """Two neighbours in directions that differ by less than the pseudo-angle's rounding (the
    farther one a hair clockwise, listed after the nearer one, as collinear samples of a scan
    line come): the sort cannot order them, and reading the tiny clockwise step as a gap of
    nearly 2 pi marked interior points of a scanned bunny as boundary. Eight more directions
    every 45 degrees: the largest gap is 45 degrees, not a boundary point."""
    from heatfields._numba import HAVE_NUMBA
    from heatfields.geometry._orient import boundary_gap_kernel
    from heatfields.geometry.pointcloud import _boundary_mask_angles

    if not HAVE_NUMBA:
        pytest.skip("numba disabled: the angle version answers")
    near, far = [1.0, 0.0415, 0.0], [2.0, 0.083 - 8 * 2.0**-60, 0.0]
    ring = [[3 * np.cos(a), 3 * np.sin(a), 0.0] for a in np.radians(np.arange(22.5, 360, 45))]
    P = np.array([[0.0, 0.0, 0.0], near, *ring, far])
    # the premise: one pseudo-angle, the farther direction clockwise of the nearer
    q = [1 - p[0] / (abs(p[0]) + abs(p[1])) for p in (near, far)]
    assert q[0] == q[1] and near[0] * far[1] - near[1] * far[0] < 0
    frames = np.repeat(np.eye(3)[None], len(P), axis=0)
    idx = np.array([np.arange(len(P))] + [np.arange(len(P))] * (len(P) - 1))
    mine = boundary_gap_kernel(P, frames, idx, np.pi / 2)[0]
    ref = _boundary_mask_angles(P, frames, idx)[0]
    assert not ref and not mine
