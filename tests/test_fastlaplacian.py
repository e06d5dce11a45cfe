"""The parallel local-Delaunay Laplacian (operators.fastlaplacian) against scipy's Delaunay,
robust_laplacian and the sphere's closed-form spectrum."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

import heatfields as hf
from _shapes import fibonacci_sphere, jittered_square
from heatfields.diffusion import SpectralBasis
from heatfields.errors import InputError
from heatfields.operators.fastlaplacian import fan_triangles, local_delaunay_fans, triangle_soup_laplacian
from heatfields.operators.pointcloud import pointcloud_laplacian

SPHERE_EIGS = np.array([2.0] * 3 + [6.0] * 5 + [12.0] * 7 + [20.0])  # l(l+1), l = 1..4 (first 16 nonzero)


def _random_sphere(n, seed=0):
    x = np.random.default_rng(seed).standard_normal((n, 3))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_fans_equal_scipy_delaunay_of_each_projected_neighbourhood():
    P = jittered_square(20, jitter=0.35, seed=3)  # planar: the tangent plane is exact
    cloud = hf.PointCloud(P)
    idx = cloud.query(P, 25)[1]
    fan, count = local_delaunay_fans(P, cloud.normals, idx)
    for i in range(0, P.shape[0], 7):
        nb = idx[i]
        tri = Delaunay(P[nb][:, :2]).simplices
        ref = {frozenset(nb[t]) for t in tri if 0 in t}  # nb[0] == i (self first)
        ours = {frozenset((i, int(a), int(b))) for a, b in fan[i, : count[i]]}
        assert ours == ref, i


def test_compiled_fans_equal_python_twin():
    P = fibonacci_sphere(300)
    cloud = hf.PointCloud(P)
    idx = cloud.query(P, 20)[1]
    from heatfields.operators.fastlaplacian import fans_kernel

    py = getattr(fans_kernel, "py_func", fans_kernel)
    f1, c1 = local_delaunay_fans(P, cloud.normals, idx)
    f2, c2 = py(P, cloud.normals, idx, np.arange(P.shape[0]))
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_array_equal(f1, f2)


def test_flat_grid_soup_gives_exact_planar_laplacian():
    # on a regular planar grid every fan is found by all 3 vertices: C is the cotan Laplacian
    # of a planar triangulation, so C x = 0 for linear x away from the border, M sums to the area
    g = np.arange(12) * 1.0
    x, y = np.meshgrid(g, g, indexing="ij")
    P = np.c_[x.ravel() + 0.01 * (y.ravel() % 2), y.ravel(), np.zeros(x.size)]
    cloud = hf.PointCloud(P)
    T = fan_triangles(P, cloud.normals, cloud.query(P, 12)[1])
    C, m = triangle_soup_laplacian(P, T, mollify_factor=0.0)
    assert abs(C - C.T).max() < 1e-12
    np.testing.assert_allclose(np.asarray(C.sum(axis=1)).ravel(), 0.0, atol=1e-12)
    inner = (x.ravel() > 1) & (x.ravel() < 10) & (y.ravel() > 1) & (y.ravel() < 10)
    for f in (P[:, 0], P[:, 1]):
        np.testing.assert_allclose((C @ f)[inner], 0.0, atol=1e-9)
    # the grid's convex hull has area (11.01 - 0) * 11 up to the one sheared border column
    assert m.sum() == pytest.approx(11.0 * 11.0, rel=0.01)


def test_fast_matches_robust_spectrum_on_sphere_within_1_percent():
    cloud = hf.PointCloud(fibonacci_sphere(3000))
    er = SpectralBasis(pointcloud_laplacian(cloud, method="robust"), 17).eigenvalues[1:]
    ef = SpectralBasis(pointcloud_laplacian(cloud, method="fast"), 17).eigenvalues[1:]
    assert np.max(np.abs(ef / er - 1)) < 0.01
    assert np.max(np.abs(ef / SPHERE_EIGS - 1)) < 0.01
    Lr = pointcloud_laplacian(cloud, method="robust")
    Lf = pointcloud_laplacian(cloud, method="fast")
    assert Lf.mass.sum() == pytest.approx(4 * np.pi, rel=2e-3)
    rel = np.sqrt(((Lr.C - Lf.C).power(2)).sum() / Lr.C.power(2).sum())
    assert rel < 0.02


def test_fast_spectrum_on_randomly_sampled_sphere():
    # measured: fast 0.4% mean / 1.4% max off l(l+1); robust_laplacian 5.3% / 6.4% (4k points)
    cloud = hf.PointCloud(_random_sphere(3000))
    ef = SpectralBasis(pointcloud_laplacian(cloud, method="fast"), 17).eigenvalues[1:]
    assert np.mean(np.abs(ef / SPHERE_EIGS - 1)) < 0.01
    assert np.max(np.abs(ef / SPHERE_EIGS - 1)) < 0.025


@pytest.mark.parametrize("method, other", [("fast", None), ("fast_idt", "fast")])
def test_fast_laplacian_is_psd_symmetric_and_cached(method, other):
    """``fast`` and ``fast_idt``: symmetric, rows summing to 0, positive masses, PSD, each cached
    under its own method (not shared with the default or the other fast method)."""
    cloud = hf.PointCloud(_random_sphere(800, seed=2))
    L = hf.laplacian(cloud, method=method)
    assert L is hf.laplacian(cloud, method=method)
    assert L is not (hf.laplacian(cloud) if other is None else hf.laplacian(cloud, method=other))
    assert abs(L.C - L.C.T).max() < 1e-12
    np.testing.assert_allclose(np.asarray(L.C.sum(axis=1)).ravel(), 0.0, atol=1e-10)
    assert np.all(L.mass > 0)
    lam = np.linalg.eigvalsh(L.C.toarray())
    assert lam[0] > -1e-9 * lam[-1]


def test_fast_laplacian_is_translation_and_rotation_invariant():
    from _shapes import random_rotation

    P = _random_sphere(600, seed=4)
    R = random_rotation(1)
    L1 = hf.laplacian(hf.PointCloud(P), method="fast")
    L2 = hf.laplacian(hf.PointCloud(P @ R.T + [3.0, -2.0, 5.0]), method="fast")
    assert abs(L1.C - L2.C).max() < 1e-8 * abs(L1.C).max()
    np.testing.assert_allclose(L1.mass, L2.mass, rtol=1e-8)


def test_unknown_method_raises():
    with pytest.raises(InputError, match="method"):
        hf.laplacian(hf.PointCloud(fibonacci_sphere(100)), method="fastest")


def test_face_gradient_divergence_is_adjoint_of_the_fast_laplacian():
    from heatfields.operators.fastlaplacian import FaceGradient

    cloud = hf.PointCloud(_random_sphere(1500, seed=5))
    T = fan_triangles(cloud.points, cloud.normals, cloud.query(cloud.points, 31)[1])
    C, m = triangle_soup_laplacian(cloud.points, T, mollify_factor=0.0)
    fg = FaceGradient(cloud.points, T)
    GtWG = fg.G.T @ (fg.G.multiply(np.tile(fg.weight, 3)[:, None])).tocsr()
    assert abs(GtWG - C).max() < 1e-10 * abs(C).max()
    # gradients of linear functions are exact on every face: grad x = e_x minus its normal part
    g = fg.apply(cloud.points[:, 0])
    nrm = np.cross(cloud.points[T[:, 1]] - cloud.points[T[:, 0]], cloud.points[T[:, 2]] - cloud.points[T[:, 0]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    expect = np.array([1.0, 0.0, 0.0]) - nrm[:, :1] * nrm
    np.testing.assert_allclose(g, expect, atol=1e-9)


@pytest.mark.parametrize("mollify", [1e-5, 0.0, 1e-2])
def test_compiled_soup_assembly_equals_the_scipy_assembly(mollify):
    """The compiled assembly of the triangle soup (direct CSR) against the numpy/scipy twin:
    the same canonical pattern, mass and entries equal up to rounding (the order of summing
    duplicates, the mean edge length of the mollification); with repeated faces, a zero-area face and an unused point."""
    from heatfields._numba import HAVE_NUMBA
    from heatfields.operators.fastlaplacian import _triangle_soup_laplacian_numpy

    if not HAVE_NUMBA:
        pytest.skip("numba disabled: the compiled path is the numpy one")
    P = _random_sphere(500, seed=4)
    cloud = hf.PointCloud(P)
    T = fan_triangles(P, cloud.normals, cloud.query(P, 31)[1])
    T = np.vstack([T, T[:7], [[2, 3, 4]]])  # duplicate faces
    if mollify == 0.0:  # a zero-area face (mollified, it would get cotangents ~1/delta: rounding x 1e6)
        T = np.vstack([T, [[0, 1, 1]]])
    Pu = np.vstack([P, [[3.0, 3.0, 3.0]]])  # a point in no face: its diagonal entry is stored (0)
    C1, m1 = triangle_soup_laplacian(Pu, T, mollify)
    C0, m0 = _triangle_soup_laplacian_numpy(Pu, T, mollify)
    C0.sort_indices()
    np.testing.assert_array_equal(C1.indptr, C0.indptr)
    np.testing.assert_array_equal(C1.indices, C0.indices)
    np.testing.assert_allclose(C1.data, C0.data, rtol=1e-12, atol=1e-12 * np.abs(C0.data).max())
    np.testing.assert_allclose(m1, m0, rtol=1e-13)
    np.testing.assert_allclose(C1 @ np.ones(Pu.shape[0]), 0.0, atol=1e-12 * np.abs(C0.data).max())


# --- fast_idt: the intrinsic Delaunay flips of the tufted cover -------------------------------------


def _rel_diff(A, B):
    return (float(np.sqrt((A.C - B.C).power(2).sum() / B.C.power(2).sum())),
            float(np.linalg.norm(A.mass - B.mass) / np.linalg.norm(B.mass)))


def _positive_off_diagonals(C):
    A = C.tocoo()
    return int(np.sum((A.row != A.col) & (A.data > 0)))


@pytest.mark.parametrize("shape, tol_C, tol_m", [("random", 0.06, 0.03), ("fibonacci", 0.01, 0.01)])
def test_fast_idt_matches_robust_operator_on_spheres(shape, tol_C, tol_m):
    # measured at 3k: random 4.9% (C) / 2.1% (mass), fast without flips 89% / 11%;
    # Fibonacci 0.47% / 0.44% (fast 0.54% / 2.3%)
    P = _random_sphere(3000, seed=1) if shape == "random" else fibonacci_sphere(3000)
    cloud = hf.PointCloud(P)
    Lr = pointcloud_laplacian(cloud, method="robust")
    Li = pointcloud_laplacian(cloud, method="fast_idt")
    dC, dm = _rel_diff(Li, Lr)
    assert dC < tol_C and dm < tol_m
    assert _positive_off_diagonals(Li.C) == 0 == _positive_off_diagonals(Lr.C)
    if shape == "random":  # the flips are what closes the gap: without them C is far off
        assert _rel_diff(pointcloud_laplacian(cloud, method="fast"), Lr)[0] > 0.3
    assert Li.mass.sum() == pytest.approx(4 * np.pi, rel=2e-3)


def test_fast_idt_spectrum_on_randomly_sampled_sphere():
    # measured (3k): fast_idt 5.4% mean / 6.8% max off l(l+1), robust_laplacian 5.4% / 6.9%
    # (fast without flips: 0.6% / 1.8%): the flips reproduce robust_laplacian, bias included
    cloud = hf.PointCloud(_random_sphere(3000))
    ei = SpectralBasis(pointcloud_laplacian(cloud, method="fast_idt"), 17).eigenvalues[1:]
    er = SpectralBasis(pointcloud_laplacian(cloud, method="robust"), 17).eigenvalues[1:]
    assert np.max(np.abs(ei / er - 1)) < 0.01
    assert np.max(np.abs(ei / SPHERE_EIGS - 1)) < 0.08


def test_flipped_cover_is_intrinsic_delaunay_and_keeps_area():
    from heatfields.operators.fastlaplacian import intrinsic_delaunay_cover, tufted_cover_kernel

    P = _random_sphere(1500, seed=5)
    cloud = hf.PointCloud(P)
    T = fan_triangles(P, cloud.normals, cloud.query(P, 31)[1])
    V0, tw0, L0, _ = tufted_cover_kernel(P, T)
    # the cover before flipping: every halfedge glued to an opposite one on the same edge
    h = np.arange(tw0.size)
    assert np.all(tw0 >= 0) and np.all(tw0[tw0] == h)
    src = V0.reshape(-1)
    dst = V0[:, [1, 2, 0]].reshape(-1)
    assert np.all(src[tw0] == dst) and np.all(dst[tw0] == src)
    V, tw, L, flips = intrinsic_delaunay_cover(P, T, mollify_factor=0.0)
    assert flips > 100
    assert np.all(tw[tw] == h) and np.array_equal(L, L[tw])
    src, dst = V.reshape(-1), V[:, [1, 2, 0]].reshape(-1)
    assert np.all(src[tw] == dst)

    def cot_opposite(L):  # cotangent opposite each halfedge 3g + c (the angle at corner c + 2)
        lc, la, lb = L[0::3], L[1::3], L[2::3]
        a2, b2 = la * la, lb * lb
        out = []
        for x2, y2, z2 in ((a2, b2, lc * lc), (b2, lc * lc, a2), (lc * lc, a2, b2)):
            area4 = np.sqrt(2 * (x2 * y2 + y2 * z2 + z2 * x2) - (x2 * x2 + y2 * y2 + z2 * z2))
            out.append((x2 + y2 - z2) / area4)
        return np.stack(out, axis=1).reshape(-1)

    cot = cot_opposite(L)
    interior = (h // 3) != (tw // 3)
    assert np.min((cot + cot[tw])[interior]) >= -1e-10
    # flips keep the total area (Heron on the lengths) and the triangle inequalities
    def area(L):
        a, b, c = L[0::3], L[1::3], L[2::3]
        s = (a + b + c) / 2
        return np.sqrt(np.maximum(s * (s - a) * (s - b) * (s - c), 0)).sum()

    assert area(L) == pytest.approx(area(L0), rel=1e-10)
    a, b, c = L[0::3], L[1::3], L[2::3]
    assert np.all(a + b >= c) and np.all(b + c >= a) and np.all(c + a >= b)
    # before flipping the same test fails: the soup's cover has non-Delaunay edges
    cot0 = cot_opposite(L0)
    assert np.min(cot0 + cot0[tw0]) < -0.1


def test_flips_of_a_flat_manifold_mesh_give_its_planar_delaunay_laplacian():
    # a planar grid triangulation with one fixed diagonal per (jittered) cell is not Delaunay;
    # its tufted cover (cover=1: each triangle once) is flat, so the intrinsic flips end at the
    # planar Delaunay triangulation: away from the border the rows of C and the masses equal
    # those of scipy's Delaunay triangulation, and C x = 0 for linear x
    n = 24
    P = jittered_square(n, jitter=0.2, seed=7)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    T = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    C, m, flips = triangle_soup_laplacian(P, T, mollify_factor=0.0, cover=1.0, flips=True, return_flips=True)
    Cd, md = triangle_soup_laplacian(P, Delaunay(P[:, :2]).simplices, mollify_factor=0.0, cover=1.0)
    C0, _ = triangle_soup_laplacian(P, T, mollify_factor=0.0, cover=1.0)
    inner = np.all(np.abs(P[:, :2]) < 0.5 - 3.0 / n, axis=1)
    assert flips > 100
    assert abs((C0 - Cd).tocsr()[inner]).max() > 0.1  # the grid triangulation differs
    assert abs((C - Cd).tocsr()[inner]).max() < 1e-12 * abs(Cd).max()
    np.testing.assert_allclose(m[inner], md[inner], rtol=1e-12)
    for f in (P[:, 0], P[:, 1]):
        np.testing.assert_allclose((C @ f)[inner], 0.0, atol=1e-12)
    assert abs(C - C.T).max() < 1e-12 and _positive_off_diagonals(C) == 0


def test_fast_idt_on_a_jittered_plane_is_close_to_robust():
    # the fans' triple cover glues copies of one triangle to each other; robust_laplacian flips
    # those folds too, so neither operator is exact on linear functions here (measured max
    # |C x| 0.0095 for both); the operators agree to 1.6% (stiffness)
    import robust_laplacian

    P = jittered_square(24, jitter=0.2, seed=7)
    cloud = hf.PointCloud(P)
    C, m = triangle_soup_laplacian(P, fan_triangles(P, cloud.normals, cloud.query(P, 31)[1]), flips=True)
    Cr, Mr = robust_laplacian.point_cloud_laplacian(P - P.mean(axis=0), mollify_factor=1e-5, n_neighbors=30)
    assert np.sqrt((C - Cr).power(2).sum() / Cr.power(2).sum()) < 0.03
    assert m.sum() == pytest.approx(Mr.diagonal().sum(), rel=0.01)
    assert _positive_off_diagonals(C) == 0


def test_fast_path_is_unchanged_by_the_flip_option():
    P = _random_sphere(700, seed=9)
    cloud = hf.PointCloud(P)
    T = fan_triangles(P, cloud.normals, cloud.query(P, 31)[1])
    C0, m0 = triangle_soup_laplacian(P, T)
    C1, m1 = triangle_soup_laplacian(P, T, flips=False)
    assert np.array_equal(C0.data, C1.data) and np.array_equal(m0, m1)
    C2, _ = triangle_soup_laplacian(P, T, flips=True)
    assert abs(C2 - C0).max() > 1e-3 * abs(C0).max()
