"""Surface control on open single-view scans (Ch. 4): the open-boundary guard, the residual
source, stall detection, and coverage of virtual scans of procedural shapes."""

import json
import math
import warnings

import numpy as np
import pytest

from _scans import scan_case
from _shapes import jittered_square
from heatfields.cli import main
from heatfields.commands.cover import reach_radius, target_reached
from heatfields.diffusion.spectral import SpectralBasis
from heatfields.ergodic.surface import (
    SurfaceErgodicController,
    detect_stall,
    largest_angular_gap,
    open_boundary_guard,
    target_start,
)
from heatfields.errors import HeatfieldsWarning, InputError
from heatfields.geometry import PointCloud
from heatfields.operators import laplacian


# ----------------------------------------------------------------------------- geometry
def test_largest_angular_gap_of_points_on_a_circle_with_a_missing_arc():
    th = np.linspace(0.0, 1.5 * np.pi, 25)  # 24 gaps of pi/16, and the missing quarter
    xi = np.c_[np.cos(th), np.sin(th)] * np.linspace(1.0, 2.0, 25)[:, None]
    gap, i, j = largest_angular_gap(xi)
    assert gap == pytest.approx(0.5 * np.pi, rel=1e-12)
    assert (i, j) == (24, 0)  # counter-clockwise from the last to the first
    # seen from a point outside the points' convex hull, the gap exceeds pi
    gap_out, _, _ = largest_angular_gap(np.c_[np.cos(th[:13]), np.sin(th[:13])] + [0.0, -1.5])
    assert gap_out > np.pi
    # a point at the origin has no direction and is ignored
    gap0, _, _ = largest_angular_gap(np.vstack([xi, [0.0, 0.0]]))
    assert gap0 == pytest.approx(gap, rel=1e-12)
    with pytest.raises(InputError):
        largest_angular_gap(np.zeros((5, 3)))


def test_open_boundary_guard_moves_an_outside_agent_onto_the_rim():
    """Half-plane x <= 0 sampled on a grid: an agent 0.7 spacings outside is moved back onto the
    chord of the two rim points that bound its gap (x = 0), with outward direction +x; an
    agent inside, even in a sparse spot, is left alone."""
    g = np.arange(-6, 1) * 1.0
    X, Y = np.meshgrid(g, np.arange(-6, 7) * 1.0, indexing="ij")
    P = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    T = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    x = np.array([0.7, 0.3, 0.0])
    nb = P[np.argsort(np.linalg.norm(P - x, axis=1))[:32]]
    x2, u = open_boundary_guard(x, nb, T)
    np.testing.assert_allclose(x2, [0.0, 0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(u, [1.0, 0.0, 0.0], atol=1e-12)
    inside = np.array([-2.5, 0.5, 0.0])  # half a spacing from four points
    sparse = P[np.linalg.norm(P[:, :2] - inside[:2], axis=1) > 1.0]  # a hole of radius 1 around it
    nb = sparse[np.argsort(np.linalg.norm(sparse - inside, axis=1))[:32]]
    x3, u3 = open_boundary_guard(inside, nb, T)
    assert u3 is None and np.array_equal(x3, inside)


@pytest.fixture(scope="module")
def half_disc():
    """An open, bumpy half-disc patch (a straight and a curved rim) with its basis."""
    P = jittered_square(30, size=0.1, jitter=0.3, seed=11)
    P = P[(P[:, 0] < 0.01) & (np.hypot(P[:, 0], P[:, 1]) < 0.05)]
    P[:, 2] = 0.004 * np.sin(50 * P[:, 0]) * np.cos(30 * P[:, 1])
    cloud = PointCloud(P)
    basis = SpectralBasis(laplacian(cloud), 60)
    q = np.exp(-np.sum((P[:, :2] - [0.0, 0.02]) ** 2, axis=1) / (2 * 0.01**2))  # at the straight rim
    return cloud, basis, q


@pytest.mark.parametrize("source", ["exp", "residual"])
def test_compiled_boundary_guard_matches_numpy_reference(half_disc, source):
    """Started on the straight rim moving outwards at three times the speed limit: the compiled
    loop and the pure-numpy step give the same path and guard count, and the guard acted."""
    cloud, basis, q = half_disc
    start = int(np.argmax(cloud.points[:, 0] - 0.1 * np.abs(cloud.points[:, 1])))
    runs = []
    for method in ("incremental", "numpy"):
        c = SurfaceErgodicController(cloud, q, basis=basis, start=start, source=source, method=method)
        c.agent.v[:] = [3 * c.agent.max_speed, 0.0, 0.0]
        runs.append((c, c.run(80, metric_every=20)))
    (a, ra), (b, rb) = runs
    assert ra.guard_count == rb.guard_count > 0
    # Cholesky of the normal equations vs lstsq, amplified by the closed loop
    np.testing.assert_allclose(ra.positions, rb.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.coverage, b.coverage, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(ra.metric, rb.metric, rtol=1e-7)


# ----------------------------------------------------------------------------- residual source
def test_residual_source_is_the_normalised_deficit_and_incremental_equals_naive(half_disc):
    """source="residual": s = q / Q - p / P (both normalised to unit mass), its field is the
    diffused residual, and the incremental, naive and numpy steps agree."""
    cloud, basis, q = half_disc
    kw = dict(basis=basis, start=40, source="residual")
    inc = SurfaceErgodicController(cloud, q, **kw)
    nai = SurfaceErgodicController(cloud, q, method="naive", **kw)
    ref = SurfaceErgodicController(cloud, q, method="numpy", **kw)
    m = basis.mass
    np.testing.assert_allclose(inc.source, q / np.sum(m * q), rtol=1e-12)  # no coverage yet
    r1, r2, r3 = inc.run(300), nai.run(300), ref.run(300)
    np.testing.assert_allclose(r1.positions, r2.positions, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r1.positions, r3.positions, rtol=0, atol=1e-9)
    p = inc.coverage
    s = q / np.sum(m * q) - p / np.sum(m * p)
    np.testing.assert_allclose(inc.source, s, rtol=1e-12, atol=1e-12 * np.abs(s).max())
    assert abs(np.sum(m * s)) < 1e-12 * np.sum(m * np.abs(s))  # a residual of two unit masses
    np.testing.assert_allclose(inc.field(), basis.diffuse(s, inc.tau), rtol=0, atol=1e-9 * np.abs(inc.field()).max())
    # invariant to the coverage's scale: doubling p leaves the source unchanged
    inc.set_coverage(2 * p)
    np.testing.assert_allclose(inc.source, s, rtol=1e-12, atol=1e-12 * np.abs(s).max())


def test_residual_source_keeps_the_long_plate_run_at_its_best():
    """The procedural plate with its X, 6,000 steps: with q exp(-p) (Eq. 2.27) the source
    underflows and the metric drifts up from its minimum; with the residual it stays within 5%
    of its minimum (the full 12,000-step run on the real plate is in the report)."""
    from heatfields.geometry import shapes

    plate = shapes.plate(2500, target="x")
    basis = SpectralBasis(laplacian(plate), 100)
    out = {}
    for src in ("exp", "residual"):
        c = SurfaceErgodicController(plate, plate.target, basis=basis, source=src)
        r = c.run(6000, metric_every=100)
        out[src] = r.metric
    res, ex = out["residual"], out["exp"]
    assert res[-1] <= 1.05 * res.min(), (res[-1], res.min())
    assert res.min() < ex.min()
    assert ex[-1] > 1.2 * ex.min(), (ex[-1], ex.min())  # the saturation the residual removes


# ----------------------------------------------------------------------------- stalls
def test_detect_stall_on_synthetic_paths():
    L = 0.001
    t = np.arange(1000.0)
    line = np.c_[L * t, np.zeros((1000, 2))]
    assert detect_stall(line, L, 200) == (-1, pytest.approx(1.0))
    stop = line.copy()
    stop[500:] = stop[500]  # stops after 500 steps
    # path over positions [i, i + 200] is L (500 - i): below 0.2975 * 200 L = 59.5 L from i = 441
    i, ratio = detect_stall(stop, L, 200, 0.2975)
    assert i == 441 + 200 and ratio == 0.0
    circle = 0.01 * np.c_[np.cos(t * L / 0.01), np.sin(t * L / 0.01), np.zeros(1000)]  # full speed, radius 1 cm
    assert detect_stall(circle, L, 200, 0.25)[0] == -1
    assert detect_stall(circle, L, 200, 0.25, confine_radius=0.011)[0] == 200  # circling on one spot
    assert detect_stall(line[:150], L, 200) == (-1, pytest.approx(float("nan"), nan_ok=True))


def _two_pieces():
    A = jittered_square(20, size=0.05, jitter=0.3, seed=1)
    B = jittered_square(12, size=0.03, jitter=0.3, seed=2) + [0.2, 0.0, 0.0]
    cloud = PointCloud(np.vstack([A, B]))
    with pytest.warns(HeatfieldsWarning, match="disconnected"):
        laplacian(cloud)
    q = np.zeros(cloud.n_points)
    q[: len(A) // 3] = 1.0  # target on piece A only
    return cloud, q, len(A)


def test_a_stalled_agent_is_reported():
    """On a piece without target the field is flat: with the raw gradient (normalize=False)
    the agent does not move, and the run says so."""
    cloud, q, nA = _two_pieces()
    c = SurfaceErgodicController(cloud, q, n_eigs=40, start=nA + 5, normalize=False)
    r = c.run(600)
    assert r.stalled is True and r.stall_step == 200 and r.min_window_path < 1e-3
    assert c.run(100).stalled is None  # shorter than the window: not checked


def test_default_start_is_on_the_piece_holding_the_target():
    cloud, q, nA = _two_pieces()
    q2 = np.zeros_like(q)
    q2[nA:] = 1.0  # target on the small piece B only
    with warnings.catch_warnings():
        warnings.simplefilter("error", HeatfieldsWarning)
        assert target_start(cloud, q2) >= nA
        assert target_start(cloud, q) < nA
    q3 = q.copy()
    q3[nA:] = 1.0
    with pytest.warns(HeatfieldsWarning, match="cannot reach"):
        target_start(cloud, q3)


# ----------------------------------------------------------------------------- virtual scans
def _check_scan_coverage(name, scale=1.0, n_eigs=120, steps=2000):
    """The acceptance figures of a 2,000-step run with the residual source (cover's default)."""
    cloud, q, _ = scan_case(name, scale=scale)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeatfieldsWarning)  # pieces of the scan (the cup) without target
        basis = SpectralBasis(laplacian(cloud), n_eigs)
        c = SurfaceErgodicController(cloud, q, basis=basis, source="residual")
    m0 = c.metric()
    r = c.run(steps, metric_every=100)
    reached = target_reached(cloud.points, q, r.positions, reach_radius(c))
    seg = np.linalg.norm(np.diff(r.positions, axis=0), axis=1)
    windows = np.convolve(seg, np.ones(200), "valid") / (c.agent.max_speed * c.dt * 200)
    info = dict(n=cloud.n_points, reached=reached, guard=r.guard_count / steps, min_window=windows.min(),
                m0=m0, m=r.metric[-1])
    assert reached >= 0.9, info
    assert windows.min() >= 0.5, info  # every 200-step window moves >= 0.5 v_max * 200 steps
    assert r.guard_count < 0.2 * steps, info
    assert r.metric[-1] <= 0.7 * m0, info
    assert r.stalled is False, info


def test_virtual_bumpy_scan_is_covered():
    """Fast variant: a bumpy sphere seen from one side (about 4k points, 0.7 mm depth noise)."""
    _check_scan_coverage("bumpy", scale=0.75, n_eigs=100)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["banana", "cup", "bowl", "pear", "bumpy"])
def test_virtual_single_view_scans_are_covered(name):
    """Elongated (banana), concave (cup: open rim, two pieces; bowl), pear and bumpy scans of
    5-6k points with 0.7 mm depth noise along the rays."""
    _check_scan_coverage(name)


# ----------------------------------------------------------------------------- the command
def test_cover_command_on_a_virtual_scan(tmp_path, capsys):
    cloud, q, _ = scan_case("bumpy", scale=0.75)
    np.save(tmp_path / "scan.npy", np.asarray(cloud.points))
    np.save(tmp_path / "q.npy", q)
    out = tmp_path / "run"
    rc = main(["cover", "--cloud", str(tmp_path / "scan.npy"), "--target", str(tmp_path / "q.npy"), "--steps", "2000",
               "--eigs", "100", "--out", str(out)])
    s = json.loads((out / "scan" / "summary.json").read_text())
    assert rc == 0 and s["status"] == "ok" and s["stalled"] is False and s["stall_step"] == -1, s
    assert s["source"] == "residual" and s["target_reached"] >= 0.9 and s["guard_fraction"] < 0.2
    assert s["min_window_path"] >= 0.5 and s["metric_final"] <= 0.7 * s["metric_initial"]
    assert "target reached" in capsys.readouterr().out


def test_cover_command_reports_a_stall_and_exits_1(tmp_path, capsys):
    """The agent starts at rest: over a one-step window it has not yet reached a quarter of its
    speed limit (the first step accelerates it to 0.2 v_max), which the stall rule flags."""
    cloud, q, _ = scan_case("bumpy", scale=0.5)
    np.save(tmp_path / "scan.npy", np.asarray(cloud.points))
    np.save(tmp_path / "q.npy", q)
    out = tmp_path / "run"
    rc = main(["cover", "--cloud", str(tmp_path / "scan.npy"), "--target", str(tmp_path / "q.npy"), "--steps", "50",
               "--eigs", "40", "--stall-window", "1", "--out", str(out)])
    s = json.loads((out / "scan" / "summary.json").read_text())
    assert rc == 1 and s["status"] == "stalled" and s["stall_step"] == 1
    assert math.isclose(s["min_window_path"], 0.2, rel_tol=1e-6)
    assert "failed: STALLED" in capsys.readouterr().err
    run = json.loads((out / "scan" / "run.json").read_text())  # the failed run is kept, with its reason
    assert run["status"] == "failed" and run["exit_code"] == 1 and "STALLED" in run["reason"]


_KNOWN_SLOW = "narrow tube: slow windows (0.31-0.34 of full speed: the agent hovers on field maxima it digs out " \
              "slowly) and the metric falls by only 25% (the X is barely wider than the footprint); see the report"


@pytest.mark.slow
@pytest.mark.parametrize("name", [
    pytest.param("banana", marks=pytest.mark.xfail(strict=True, reason="the metric falls by 29.7%, just short of 30%")),
    "cup", "bowl", "bumpy", "pear",
    pytest.param("bent_capsule", marks=pytest.mark.xfail(strict=True, reason=_KNOWN_SLOW)),
    pytest.param("torus", marks=pytest.mark.xfail(strict=True, reason=_KNOWN_SLOW)),
])
def test_depth_camera_scans_are_covered(name):
    """The same acceptance figures on scans of the virtual depth camera
    (:func:`heatfields.geometry.camera.virtual_scan`, about 5k points, 0.7 mm range noise,
    oblique view), a scanner the controller was not developed on."""
    from heatfields.geometry import shapes
    from heatfields.geometry.camera import virtual_scan

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeatfieldsWarning)
        cloud = virtual_scan(name, view="side" if name == "pear" else "oblique", n_points=5000, rng=1)
        P = np.asarray(cloud.points)
        v = cloud.viewpoint - P.mean(axis=0)
        q = shapes.x_target(P, view=v / np.linalg.norm(v))
        n, lab = cloud.components
        q[lab != np.argmax(np.bincount(lab, weights=q, minlength=n))] = 0.0
        basis = SpectralBasis(laplacian(cloud), 120)
        c = SurfaceErgodicController(cloud, q, basis=basis, source="residual")
    m0 = c.metric()
    r = c.run(2000, metric_every=100)
    seg = np.linalg.norm(np.diff(r.positions, axis=0), axis=1)
    windows = np.convolve(seg, np.ones(200), "valid") / (c.agent.max_speed * c.dt * 200)
    info = dict(reached=target_reached(P, q, r.positions, reach_radius(c)), guard=r.guard_count / 2000,
                min_window=windows.min(), fall=1 - r.metric[-1] / m0)
    assert info["reached"] >= 0.9 and info["guard"] < 0.2, info
    assert info["min_window"] >= 0.5 and info["fall"] >= 0.3, info
