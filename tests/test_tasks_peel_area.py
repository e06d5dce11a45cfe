"""Kinematic peeling benchmark (Fig. B.4): coverage against the closed form on a cylinder,
ours = axis-symmetric baseline on a straight capsule, and the baseline's drop on a bent one."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.errors import InputError
from heatfields.fields import OrientationField
from heatfields.geometry import shapes
from heatfields.spatial import KDTree
from heatfields.tasks.peel_area import axis_symmetric_peel_paths, field_peel_paths, peel_coverage


def _cylinder(r=0.02, h=0.1, n_phi=720, n_z=100):
    phi, z = np.meshgrid(np.linspace(0, 2 * np.pi, n_phi, endpoint=False), np.linspace(0, h, n_z), indexing="ij")
    return np.stack([r * np.cos(phi.ravel()), r * np.sin(phi.ravel()), z.ravel()], axis=1)


def test_coverage_matches_closed_form_on_a_cylinder():
    r, w = 0.02, 0.012
    X = _cylinder(r)
    ang = 4.0 * np.arcsin(w / (4.0 * r))  # angular width of a Euclidean band of half-width w/2
    for n in (3, 6, 12):
        paths = []
        for i in range(n):
            p = 2 * np.pi * i / n + 0.01
            z = np.linspace(0, 0.1, 50)
            paths.append(np.stack([r * np.cos(p) * np.ones(50), r * np.sin(p) * np.ones(50), z], axis=1))
        cov = peel_coverage(paths, X, w)
        expected = min(1.0, n * ang / (2 * np.pi))
        over = max(0.0, n * ang / (2 * np.pi) - 1.0) if n * ang < 4 * np.pi else None
        assert cov.peeled == pytest.approx(expected, abs=0.01)
        assert cov.overpeeled == pytest.approx(over, abs=0.01)
    with pytest.raises(InputError):
        peel_coverage(paths, X, w, region=np.zeros(X.shape[0], dtype=bool))


def test_plane_intersection_peels_are_meridians_on_a_cylinder():
    r = 0.02
    X = _cylinder(r)
    paths = axis_symmetric_peel_paths(X, [0, 0, -0.01], [0, 0, 0.11], 4, theta0=0.0, reference=[1.0, 0, 0])
    for i, T in enumerate(paths):
        phi = np.arctan2(T[:, 1], T[:, 0])
        np.testing.assert_allclose(np.angle(np.exp(1j * (phi - np.pi / 2 * i))), 0.0, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(T[:, :2], axis=1), r, rtol=1e-3)


def _region(dense):
    cl = dense.landmarks["centerline"]
    _, j = KDTree(cl).query(dense.points, k=1)
    return (np.asarray(j) >= 5) & (np.asarray(j) <= cl.shape[0] - 6)


@pytest.mark.parametrize("curvature", [0.0, 30.0])
def test_ours_keeps_its_area_when_bent_while_the_baseline_drops(curvature):
    r, w, n = 0.02, 2 * np.pi * 0.02 / 8, 6
    c = shapes.bent_capsule(2500, radius=r, curvature=curvature, rng=3)
    dense = shapes.bent_capsule(12000, radius=r, curvature=curvature, rng=4)
    reg = _region(dense)
    f = OrientationField(c, keypoints=(c.ends[0], c.ends[1]), beta=1000.0)
    ours = peel_coverage(field_peel_paths(f, n, theta0=0.2, step=0.001), dense.points, w, region=reg)
    base = peel_coverage(axis_symmetric_peel_paths(dense.points, c.ends[0], c.ends[1], n, theta0=0.2),
                         dense.points, w, region=reg, polyline=False)
    straight = n * 4 * np.arcsin(w / (4 * r)) / (2 * np.pi)  # closed form for non-overlapping meridian peels
    assert ours.peeled == pytest.approx(straight, rel=0.05)
    assert ours.overpeeled < 0.02
    if curvature == 0.0:
        assert base.peeled == pytest.approx(straight, rel=0.03)
    else:
        assert base.peeled < 0.6 * straight


@pytest.mark.slow
def test_quick_figB4_reproduces_the_thesis_comparison(tmp_path):
    """Fig. B.4 (``heatfields reproduce figB.4 --quick``, about a minute): equal areas within 2 %
    on the straight capsule, ours within 5 % of straight at the highest curvature, baseline drops."""
    from heatfields.experiments import run_experiment

    s = run_experiment("figB.4", tmp_path, quick=True)
    assert s["straight_equal_within_2pct"], s["straight_max_relative_gap_ours_vs_baseline"]
    assert s["ours_within_5pct_of_straight"], s["ours_max_relative_drop_at_highest_curvature"]
    assert s["baseline_max_relative_drop_at_highest_curvature"] > 0.3
