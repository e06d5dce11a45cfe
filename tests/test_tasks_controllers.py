"""Other controllers in local frames (Sec. 6.3.3, Fig. 6.4B-C): teleoperation mapped through
the frames, batch iLQR with field costs and the geodesic-shooting warm start."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.errors import FileFormatError, InputError
from heatfields.experiments.tasks import scripted_operator
from heatfields.fields import OrientationField
from heatfields.geometry import shapes
from heatfields.geometry.primitives import Sphere
from heatfields.tasks import start_position
from heatfields.tasks.ilqr import FieldCost, batch_ilqr, follow_warm_start
from heatfields.tasks.smooth import SmoothedSurface
from heatfields.tasks.teleop import load_twists, map_twist, resample_twists, save_twists, teleoperate

R = 0.05


@pytest.fixture(scope="module")
def sphere_field():
    return OrientationField(shapes.sphere(1000, radius=R), keypoints=(np.array([0, 0, -R]), np.array([0, 0, R])))


@pytest.fixture(scope="module")
def capsule_field():
    return OrientationField(shapes.bent_capsule(1000), keypoints="auto")


# ---------------------------------------------------------------------------- teleoperation
def test_map_twist_is_the_frame_rotation(sphere_field):
    x = np.array([[R + 0.01, 0.0, 0.0], [0.0, R + 0.02, 0.01]])
    tw = np.array([[1.0, 0.0, 0.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.5, 1.0, 0.0, 0.0]])
    F = sphere_field.frames(x, n_walks=128, rng=3)
    out = map_twist(sphere_field, x, tw, rng=3)
    np.testing.assert_allclose(out[:, :3], np.einsum("qij,qj->qi", F, tw[:, :3]), atol=1e-12)
    np.testing.assert_allclose(out[:, 3:], np.einsum("qij,qj->qi", F, tw[:, 3:]), atol=1e-12)
    # norms are preserved, and on the sphere local z is radial (to the WoS accuracy)
    np.testing.assert_allclose(np.linalg.norm(out[:, :3], axis=1), np.linalg.norm(tw[:, :3], axis=1))
    z = F[:, :, 2]
    assert np.all(np.einsum("ij,ij->i", z, x / np.linalg.norm(x, axis=1, keepdims=True)) > 0.98)
    # the distance servo moves along local z by gain (d_cmd - d) / dt
    d = np.linalg.norm(x, axis=1) - R
    held = map_twist(sphere_field, x, np.zeros(6), hold_distance=0.015, gain=0.5, dt=0.1, rng=3)
    corr = np.einsum("qij,qi->qj", F, held[:, :3])  # back in local coordinates
    np.testing.assert_allclose(corr[:, 2], 0.5 * (0.015 - d) / 0.1, rtol=0.05, atol=2e-4)
    with pytest.raises(InputError):
        map_twist(sphere_field, x, np.zeros((2, 5)))


@pytest.mark.parametrize("which", ["sphere", "capsule"])
def test_teleop_keeps_the_commanded_distance(which, sphere_field, capsule_field):
    f = sphere_field if which == "sphere" else capsule_field
    dt = 0.02
    t, V = scripted_operator(speed=0.03, dt=dt, approach_s=0.5, slide_s=1.2, side_s=0.8)
    U = resample_twists(t, V, dt)
    x0 = start_position(f, 0.3, 0.03)
    tr = teleoperate(f, x0, U, dt=dt, rng=0)
    s = tr.summary()
    # z input approached by 0.5 s x 3 cm/s = 1.5 cm: the commanded distance dropped by that
    assert tr.commanded_distance[0] - tr.commanded_distance[tr.mask("x")][0] == pytest.approx(0.015, abs=1e-3)
    # sliding along x and along y holds it (sub-millimetre), x moves the progress, y keeps it
    assert s["x_distance_max_abs_m"] < 1e-3 and s["y_distance_max_abs_m"] < 1e-3
    mx = tr.mask("x")
    assert tr.progress[mx][-1] - tr.progress[mx][0] > 0.1
    assert s["y_progress_drift_max"] < 0.02
    moved_y = np.linalg.norm(tr.positions[-1] - tr.positions[np.flatnonzero(tr.mask("y"))[0]])
    assert moved_y > 0.015
    if which == "sphere":  # closed form: the radius is R + the commanded distance
        r = np.linalg.norm(tr.positions[:-1], axis=1) - R
        m = tr.mask("x") | tr.mask("y")
        assert np.abs(r[m] - tr.commanded_distance[m]).max() < 1.5e-3


def test_twist_files_round_trip(tmp_path):
    t, V = scripted_operator()
    for name in ("in.csv", "in.json"):
        save_twists(tmp_path / name, t, V)
        t2, V2 = load_twists(tmp_path / name)
        np.testing.assert_allclose(t2, t)
        np.testing.assert_allclose(V2, V)
    U = resample_twists(t, V, 0.02)
    assert U.shape == (round((t[-1] + 0.02) / 0.02), 6)
    np.testing.assert_allclose(U[0], V[0])
    np.testing.assert_allclose(U[int(round(t[1] / 0.02))], V[1])
    (tmp_path / "bad.csv").write_text("t,vx\n0,1\n")
    with pytest.raises(FileFormatError):
        load_twists(tmp_path / "bad.csv")
    (tmp_path / "back.csv").write_text("t,vx,vy,vz\n1,0,0,0\n0,0,0,0\n")
    with pytest.raises(FileFormatError, match="increase"):
        load_twists(tmp_path / "back.csv")
    with pytest.raises(InputError):
        load_twists(tmp_path / "missing.csv")


# ---------------------------------------------------------------------------- smoothed costs
def test_smoothed_surface_gradients(sphere_field):
    surf = SmoothedSurface(sphere_field)
    rng = np.random.default_rng(0)
    v = rng.normal(size=(20, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    X = v * (R + rng.uniform(0.002, 0.02, 20))[:, None]
    d, gd, s, gs = surf(X)
    # distance: about |x| - R, gradient radial (local z)
    np.testing.assert_allclose(d, np.linalg.norm(X, axis=1) - R, atol=1.5e-3)
    assert np.all(np.einsum("ij,ij->i", gd, v) > 0.98)
    # exact gradients of the smoothed functions (central differences)
    e = 1e-6
    for j in range(3):
        dp, _, sp_, _ = surf(X + e * np.eye(3)[j])
        dm, _, sm, _ = surf(X - e * np.eye(3)[j])
        np.testing.assert_allclose((dp - dm) / (2 * e), gd[:, j], atol=1e-4)
        np.testing.assert_allclose((sp_ - sm) / (2 * e), gs[:, j], atol=1e-3 * np.abs(gs).max())
    # progress gradient runs along local x (meridians towards the goal pole) with slope ~ 1 / (pi R)
    F = sphere_field.nearest_frames(X)
    away = np.abs(v[:, 2]) < 0.8
    cosx = np.einsum("ij,ij->i", gs, F[:, :, 0]) / np.linalg.norm(gs, axis=1)
    assert np.all(cosx[away] > 0.9)
    slope = np.linalg.norm(gs[away], axis=1) * (R + d[away]) / R
    assert np.median(slope) == pytest.approx(1.0 / (np.pi * R), rel=0.25)


# ---------------------------------------------------------------------------- iLQR
def _starts(field, n, seed):
    rng = np.random.default_rng(seed)
    p = field.progress
    cand = np.flatnonzero((p > 0.05) & (p < 0.3))
    i = rng.choice(cand, n, replace=False)
    return field.cloud.points[i] + field.cloud.normals[i] * rng.uniform(0.005, 0.02, n)[:, None]


def test_ilqr_costs_decrease_and_reach_the_target(capsule_field):
    f = capsule_field
    surf = SmoothedSurface(f)
    B, T, dt = 8, 60, 0.1
    x0 = _starts(f, B, 0)
    cost = FieldCost(d_cmd=0.01, target=0.9)
    Uw = follow_warm_start(f, x0, T, dt=dt, speed=0.03, d_cmd=0.01, target=0.9, rng=1, surface=surf)
    cold = batch_ilqr(surf, x0, np.zeros((B, T, 3)), cost, dt=dt, max_iter=100)
    warm = batch_ilqr(surf, x0, Uw, cost, dt=dt, max_iter=100)
    for r in (cold, warm):
        h = r.cost_history
        assert np.all(np.diff(h, axis=1) <= 1e-12 * h[:, :-1])  # monotone (line search)
        assert np.all(r.converged) and not np.any(r.stalled)
        assert np.all(np.abs(r.progress[:, -1] - 0.9) < 0.01)
        assert np.all(np.sqrt(np.mean((r.distance[:, 1:] - 0.01) ** 2, axis=1)) < 1e-3)
        np.testing.assert_allclose(r.states[:, 1:], x0[:, None] + dt * np.cumsum(r.controls, axis=1))
    # the warm start (following local x) is already close: its cost is < 1% of the cold one
    assert np.all(warm.cost_history[:, 0] < 0.01 * cold.cost_history[:, 0])
    # both end at the same optimum (to 10%)
    np.testing.assert_allclose(warm.cost, cold.cost, rtol=0.1)


def test_ilqr_avoids_an_obstacle(capsule_field):
    f = capsule_field
    surf = SmoothedSurface(f)
    B, T, dt = 4, 60, 0.1
    x0 = _starts(f, B, 2)
    Uw = follow_warm_start(f, x0, T, dt=dt, rng=1, surface=surf)
    # put the obstacle right on the warm-start path
    Xw = x0[:, None] + dt * np.cumsum(Uw, axis=1)
    obst = Sphere(Xw[0, T // 2], 0.008)
    free = FieldCost(d_cmd=0.01, target=0.9)
    assert obst.signed_distance(Xw[0]).min() < 0
    r = batch_ilqr(surf, x0, Uw, FieldCost(d_cmd=0.01, target=0.9, obstacles=[obst], margin=0.004), dt=dt, max_iter=150)
    clear = obst.signed_distance(r.states.reshape(-1, 3)).reshape(B, T + 1).min(axis=1)
    assert np.all(clear > 0.003)  # outside, close to the 4 mm margin
    assert np.all(np.abs(r.progress[:, -1] - 0.9) < 0.02)
    with pytest.raises(InputError):
        batch_ilqr(surf, x0, np.zeros((B + 1, T, 3)), free)
    with pytest.raises(InputError):
        FieldCost(target=1.5)


# ---------------------------------------------------------------------------- multi-object scenes
def test_scoop_lift_carry_pour_reaches_every_phase():
    from heatfields.tasks.scenes import bowl_scene, scoop_lift_carry_pour

    bs = bowl_scene(800, rng=0)
    assert len(bs.scene.fields) == 2 and len(bs.scene.primitives) == 2
    run = scoop_lift_carry_pour(bs, rng=0)
    assert [p for _, p in run.events] == ["scoop", "lift", "carry", "pour"]
    assert run.done and all(run.reached[p] for p in ("scoop", "lift", "carry", "pour"))
    g = run.goals
    assert g["scoop"]["final_progress"] >= 0.85 and g["scoop"]["distance_max_abs_m"] < 1.5e-3
    # the scoop went down into the source bowl (below its rim) before coming up
    sc = run.positions[1:][run.mask("scoop")]
    assert sc[:, 2].min() < 0.01 and sc[:, 0].min() < -0.02 and sc[:, 0].max() > 0.03
    lift = run.positions[1:][run.mask("lift")]
    np.testing.assert_allclose(lift[-5:, :2], np.broadcast_to(bs.lift.start[:2], (5, 2)), atol=1e-4)
    assert lift[-1, 2] >= bs.carry_height
    # carried in the plane, tool horizontal (the plane's frame) away from the lift line
    car = run.mask("carry")
    assert g["carry"]["plane_distance_max_abs_m"] < 1e-3 and g["carry"]["horizontal_distance_to_pour_point_m"] < 2e-3
    Zc = run.orientations[1:][car][10:, :, 2]
    assert np.degrees(np.arccos(np.clip(Zc[:, 2], -1, 1))).max() < 2.0
    # pour: a rotation about the tool's local x by 120 degrees
    R0, Rf = run.orientations[1:][car][-1], run.orientations[-1]
    rel = R0.T @ Rf
    np.testing.assert_allclose(rel[:, 0], [1, 0, 0], atol=1e-12)
    assert np.degrees(np.arccos((np.trace(rel) - 1) / 2)) == pytest.approx(120.0)


def test_scoop_that_cannot_finish_is_reported():
    from heatfields.tasks.scenes import bowl_scene, scoop_lift_carry_pour

    bs = bowl_scene(800, rng=0)
    run = scoop_lift_carry_pour(bs, rng=0, max_steps=10)
    assert not run.done and run.reached == {"scoop": False} and [p for _, p in run.events] == ["scoop"]


def test_piece_report_flags_an_occluder_split():
    from heatfields.errors import HeatfieldsWarning
    from heatfields.geometry import PointCloud
    from heatfields.tasks.scenes import piece_report

    c = shapes.capsule(1000)
    f = OrientationField(c, keypoints="auto")
    keep = np.abs(f.progress - 0.5) > 0.05
    cut = PointCloud(c.points[keep], normals=c.normals[keep])
    remap = np.cumsum(keep) - 1
    kp = (remap[f.keypoints.start], remap[f.keypoints.goal])
    with pytest.warns(HeatfieldsWarning, match="different pieces"):
        rep = piece_report(cut, kp)
    assert rep["n_pieces"] == 2 and rep["split_keypoints"] and sum(rep["sizes"]) == int(keep.sum())
    assert piece_report(c, (f.keypoints.start, f.keypoints.goal))["n_pieces"] == 1
