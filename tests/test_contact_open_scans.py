"""Contact that survives open edges (issue 9, Ch. 6): on single-view scans the signed distance
keeps its sign past the rim, the progress moves on there, the primitives complete on partial
elongated scans, and a run whose tool must leave the surface says so (done=False, exit 1)."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.fields import OrientationField
from heatfields.fields.openscan import rim_directions
from heatfields.geometry import PointCloud, save, shape_mesh, virtual_scan
from heatfields.tasks import Follow, Peel, Slice, rollout, start_position, trajectory_stats

NOISE = 0.0008  # [m] range noise of the virtual scans (0.5-1 mm, a structured-light sensor)


def _patch(halfwidth=lambda x: 0.02 + 0 * x, a=0.05, spacing=0.001):
    """A flat open patch z = 0, |x| <= a, |y| <= halfwidth(x), normals +z."""
    g = np.arange(-a, a + spacing / 2, spacing)
    X, Y = np.meshgrid(g, np.arange(-0.05, 0.05 + spacing / 2, spacing), indexing="ij")
    keep = np.abs(Y) <= halfwidth(X) + 1e-12
    P = np.stack([X[keep], Y[keep], np.zeros(keep.sum())], axis=1)
    return PointCloud(P, normals=np.tile([0.0, 0.0, 1.0], (P.shape[0], 1)), name="patch")


def test_signed_distance_keeps_its_sign_past_the_rim():
    """Beyond the long edge y = 0.02 of a flat patch, at heights from 1 mm below to 1 mm above
    the plane, the distance is positive and grows with the distance from the rim (it used to
    take the sign of the height, flipping as the tool crossed the plane); on the patch the
    sign is that of the height, as before."""
    cl = _patch()
    scene = OrientationField(cl, keypoints="auto").scene
    h = cl.h
    ts = np.linspace(3 * h, 0.02, 12)
    for z in (-0.001, -1e-5, 0.0, 1e-5, 0.001):
        Q = np.stack([np.full(ts.size, 0.003), 0.02 + ts, np.full(ts.size, z)], axis=1)
        d, _ = scene.signed_distance(Q)
        assert np.all(d > 0), z
        assert np.all(np.diff(d) > 0), z
        # the distance to the rim line, less the one-spacing allowance of the sample distance
        np.testing.assert_allclose(d, np.sqrt(z * z + (ts - h) ** 2), atol=1e-9)
    inside = np.array([[0.0, 0.0, 0.004], [0.01, 0.015, -0.003]])
    d, _ = scene.signed_distance(inside)
    np.testing.assert_allclose(d, [0.004, -0.003], atol=1e-12)
    q = scene.query(np.array([[0.0, 0.03, 0.0], [0.0, 0.0, 0.003]]), n_walks=64, rng=0)
    np.testing.assert_array_equal(q.past_rim, [True, False])
    # outward, within the tie-breaking of the k-NN set on a regular grid (measured 11 degrees)
    assert q.rim_direction[0] @ [0.0, 1.0, 0.0] > 0.95
    np.testing.assert_array_equal(q.rim_direction[1], 0.0)


@pytest.mark.parametrize("name,view", [("banana", "oblique"), ("bowl", "+z")])
def test_sign_is_stable_past_the_rim_of_virtual_scans(name, view):
    cl = virtual_scan(name, view=view, n_points=4000, noise=NOISE, rng=3)
    scene = OrientationField(cl, keypoints="auto" if name == "banana" else "boundary").scene
    b = rim_directions(cl)
    rim = np.flatnonzero(cl.boundary & (np.linalg.norm(b, axis=1) > 0))
    assert rim.size > 50
    rim = rim[:: max(1, rim.size // 40)]
    p, n, b = cl.points[rim], cl.normals[rim], b[rim]
    for t in (3 * cl.h, 6 * cl.h):
        for s in (-0.001, 0.0, 0.001):
            Q = p + t * b + s * n
            # keep the queries that are off the scan (where the rim is concave or the boundary
            # mask flagged a sample inside, p + t b can lie over the surface again)
            off = cl.nearest(Q)[0] > 0.6 * t
            assert off.sum() >= 0.7 * Q.shape[0]
            d, _ = scene.signed_distance(Q[off])
            assert np.all(d > 0), (t, s, np.sort(d)[:3])


def test_progress_moves_on_past_a_rim_corner():
    """Past the convex side corner (0, 0.02) of a rhombus patch every query in the corner's
    normal cone has the corner as its nearest sample, so the nearest-sample progress froze
    there; extrapolated along its gradient it keeps increasing with x."""
    cl = _patch(lambda x: 0.02 * (1 - np.abs(x) / 0.05))
    P = cl.points
    i0, i1 = int(np.argmin(P[:, 0])), int(np.argmax(P[:, 0]))
    f = OrientationField(cl, keypoints=(np.int64(i0), np.int64(i1)))
    corner = int(np.argmin(np.linalg.norm(P - [0.0, 0.02, 0.0], axis=1)))
    u = np.array([0.25, 1.0, 0.0]) / np.linalg.norm([0.25, 1.0, 0.0])
    ts = np.linspace(0.003, 0.02, 8)
    Q = P[corner] + ts[:, None] * u
    _, i = cl.nearest(Q)
    assert np.all(i == corner)  # the frozen case
    q = f.query(Q, n_walks=32, rng=0)
    sp = q.surface_progress
    assert np.all(np.diff(sp) > 0)
    g = 1.0 / 0.1  # progress runs 0 -> 1 over the 0.1 m long diagonal
    np.testing.assert_allclose(sp[-1] - sp[0], g * (ts[-1] - ts[0]) * u[0], rtol=0.25)


def _true_rmse(mesh, tr, pol) -> float:
    m = tr.mask(pol.tracking_phases[0]) if len(pol.tracking_phases) == 1 else np.isin(
        np.asarray(tr.phases, dtype=object), list(pol.tracking_phases))
    _, d, _ = mesh.closest_point(tr.positions[:-1][m])
    return float(np.sqrt(np.mean((d - pol.commanded_distance) ** 2)))


SCANS = [("banana", "-x"), ("banana", "oblique"), ("bent_capsule", "+y"), ("bent_capsule", "-x")]


@pytest.fixture(scope="module", params=SCANS, ids=[f"{a}-{b}" for a, b in SCANS])
def elongated_scan(request):
    name, view = request.param
    cl = virtual_scan(name, view=view, n_points=6000, noise=NOISE, rng=11)
    return name, cl, OrientationField(cl, keypoints="auto", beta=1000.0)


def test_peel_and_slice_complete_on_partial_elongated_scans(elongated_scan):
    name, cl, f = elongated_scan
    mesh = shape_mesh(name)
    D = cl.bbox_diagonal
    step = D / 150
    peel = Peel(3, start=0.15, end=0.85, distance=0.0, lift_height=D / 20, side_step=D / 40, centred=True)
    tr = rollout(f, peel, start_position(f, 0.15, D / 20), step=step, max_steps=3000, rng=0)
    st = trajectory_stats(tr, policy=peel)
    assert tr.done and tr.status == "done" and tr.message == "", tr.message
    assert st["contact_distance_rmse_m"] < 2e-3
    assert _true_rmse(mesh, tr, peel) < 2e-3  # against the exact surface the camera saw
    assert [p for _, p in tr.events].count("peel") == 3
    sl = Slice(3, start=0.25, end=0.75, hover=D / 20, depth=D / 40)
    tr = rollout(f, sl, start_position(f, 0.2, D / 20), step=step, max_steps=3000, rng=0)
    st = trajectory_stats(tr, policy=sl)
    assert tr.done and tr.status == "done", tr.message
    assert st["contact_distance_rmse_m"] < 2e-3
    assert _true_rmse(mesh, tr, sl) < 2.5e-3  # hover 1 cm: the nearest noisy sample sits ~1 sigma high


@pytest.fixture(scope="module")
def narrow_scan():
    cl = virtual_scan("banana", view="-x", n_points=5000, noise=NOISE, rng=5)
    return cl, OrientationField(cl, keypoints="auto", beta=1000.0)


def test_peel_wider_than_the_scan_loses_contact(narrow_scan):
    """Strokes 3 cm apart on a banana scan about 3 cm wide: the second stroke lies off the
    scanned surface, so the run ends with done=False and says why (it used to descend past
    the rim until max_steps, or 'peel' in mid-air where the distance sign flipped)."""
    cl, f = narrow_scan
    D = cl.bbox_diagonal
    pol = Peel(3, start=0.15, end=0.85, lift_height=D / 20, side_step=0.03, centred=True)
    tr = rollout(f, pol, start_position(f, 0.15, D / 20), step=D / 150, max_steps=3000, rng=0)
    assert not tr.done and tr.status == "lost_contact"
    assert "lost contact" in tr.message and "descend" in tr.message
    assert tr.n_steps < 1000  # stopped soon after leaving the scan, not at max_steps
    st = trajectory_stats(tr, policy=pol)
    assert st["status"] == "lost_contact" and not st["done"]
    # a start beside the scan: the approach can never reach the surface
    b = rim_directions(cl)
    r = int(np.flatnonzero(np.linalg.norm(b, axis=1) > 0)[0])
    x0 = cl.points[r] + 0.02 * b[r] - 0.01 * cl.normals[r]
    tr = rollout(f, Follow(end=0.9), x0, step=D / 150, max_steps=3000, rng=0)
    assert tr.status == "lost_contact" and "approach" in tr.message


def test_max_steps_status(narrow_scan):
    cl, f = narrow_scan
    tr = rollout(f, Follow(end=0.9), start_position(f, 0.1, 0.01), step=0.002, max_steps=5, rng=0)
    assert not tr.done and tr.status == "max_steps" and "5 steps" in tr.message


def test_cli_exits_1_with_the_lost_contact_message(narrow_scan, tmp_path, capsys):
    from heatfields.cli import main

    cl, _ = narrow_scan
    path = save(tmp_path / "banana_scan.ply", cl)
    rc = main(["peel", "--cloud", str(path), "--side-step", "0.03", "--walks", "64", "--out", str(tmp_path / "p")])
    err = capsys.readouterr().err
    assert rc == 1
    assert "failed:" in err and "FAILED (lost_contact)" in err and "lost contact" in err
    import json

    s = json.loads((tmp_path / "p" / "banana_scan" / "summary.json").read_text())
    assert s["trajectory"]["status"] == "lost_contact" and not s["trajectory"]["done"]
    # the same scan with strokes that fit on it succeeds
    rc = main(["peel", "--cloud", str(path), "--side-step", "0.005", "--walks", "64", "--out", str(tmp_path / "q")])
    assert rc == 0, capsys.readouterr().err


def test_stall_guard_stops_a_tool_that_oscillates_in_place(narrow_scan):
    """A policy that dithers along local x (+1, -1, ...) forever: the rollout stops it after
    ``stall_steps`` with status 'stalled' instead of running to max_steps."""
    from heatfields.tasks import LocalPrimitive

    class Dither(LocalPrimitive):
        name = "dither"
        phases = ("dither",)

        def _begin(self, obs):
            self._enter("dither", obs)

        def _act(self, obs):
            return np.array([1.0 if obs.t % 2 == 0 else -1.0, 0.0, 0.0])

    cl, f = narrow_scan
    tr = rollout(f, Dither(), start_position(f, 0.5, 0.01), step=0.002, max_steps=2000, stall_steps=40, rng=0)
    assert tr.status == "stalled" and not tr.done and tr.n_steps == 40
    assert "stalled at step 40" in tr.message
    # a bidirectional peel passes its earlier positions again: not a stall
    pol = Peel(2, start=0.3, end=0.7, lift_height=0.005, side_step=0.001, centred=True)
    tr = rollout(f, pol, start_position(f, 0.3, 0.005), step=0.002, max_steps=2000, stall_steps=20, rng=0)
    assert tr.status == "done", tr.message


def test_surface_anchors_remove_curvature_bias_and_average_noise():
    """Noise-free sphere: the quadric anchors lie on the sphere (a centroid plane would sink
    ~kappa r_k^2 / 4 inside); noisy plane: they average the noise of the neighbourhood."""
    from heatfields.fields.openscan import surface_anchors
    from heatfields.geometry import shapes

    R = 0.02
    sph = shapes.sphere(1500, radius=R)
    a = surface_anchors(sph)
    r_plane = np.linalg.norm(sph.points[sph.knn[1]].mean(axis=1), axis=1)
    assert np.abs(np.linalg.norm(a, axis=1) - R).max() < 2e-6
    assert np.median(R - r_plane) > 5e-5  # what the centroid plane would have done
    rng = np.random.default_rng(0)
    g = np.arange(0.0, 0.1, 0.002)
    X, Y = np.meshgrid(g, g, indexing="ij")
    sigma = 0.001
    P = np.stack([X.ravel(), Y.ravel(), sigma * rng.standard_normal(X.size)], axis=1)
    cl = PointCloud(P, normals=np.tile([0.0, 0.0, 1.0], (P.shape[0], 1)))
    z = surface_anchors(cl)[:, 2]
    assert abs(z.mean()) < 0.1 * sigma
    assert z.std() < 0.6 * sigma  # 16 neighbours, 6 quadric coefficients (measured 0.43)
