"""Peg-in-hole in MuJoCo (thesis Fig. 5.10): the simulated contact model inserts an aligned
peg, stops one that misses the opening, jams a misaligned one, and shares the robot's
safety workspace with the kinematic model. Skipped when MuJoCo is not installed."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from heatfields.imitation import KinematicPegInHole, MujocoPegInHole, mismatched_hole  # noqa: E402
from heatfields.imitation.peg import PegConfig  # noqa: E402

DOWN = np.array([0.0, 0.0, -0.01, 0.0, 0.0, 0.0])


def _push(env, twist, n, dt=0.1):
    X = env.reset()
    for _ in range(n):
        X = env.step(X, twist, dt)
    return X


def test_aligned_peg_inserts_without_touching_the_walls():
    env = MujocoPegInHole()
    X = env.reset()
    max_contacts = 0
    for _ in range(60):  # 6 s at 1 cm/s: 3 cm above the entrance to 3 cm deep (the bottom)
        X = env.step(X, DOWN, 0.1)
        if env.errors(X)["depth"] < env.config.success_depth:  # before it reaches the bottom
            max_contacts = max(max_contacts, int(env.data.ncon))
    e = env.errors(X)
    assert env.inserted(X) and e["depth"] >= env.config.success_depth
    assert e["lateral"] <= env.config.clearance and e["tilt"] < np.deg2rad(1.0)
    assert max_contacts == 0  # centred in a 0.5 mm clearance: it never touches the walls on the way
    np.testing.assert_allclose(X[:3, :3].T @ X[:3, :3], np.eye(3), atol=1e-9)


def test_peg_beside_the_opening_rests_on_the_surface_in_contact():
    env = MujocoPegInHole(mismatched_hole([0.03, 0.0], [0.0, 0.0]))
    X = _push(env, DOWN, 60)
    assert not env.inserted(X)
    assert abs(X[2, 3]) < 0.002  # on the entrance plane, not through it
    assert env.data.ncon > 0


def test_peg_off_the_opening_by_more_than_the_clearance_does_not_go_in():
    # 4 mm off with 0.5 mm clearance, beyond the 2 mm chamfer: the peg lands on the rim and stays out
    env = MujocoPegInHole(mismatched_hole([0.004, 0.0], [0.0, 0.0]))
    X = _push(env, DOWN, 60)
    assert not env.inserted(X) and env.errors(X)["depth"] < 0.005
    assert env.data.ncon > 0


def test_mujoco_and_kinematic_models_share_the_safety_workspace():
    cfg = PegConfig()
    sideways = np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
    for env in (MujocoPegInHole(config=cfg), KinematicPegInHole(config=cfg)):
        X = _push(env, sideways, 20)  # commands 4 cm sideways; the limit is 1.2 cm
        assert np.hypot(X[0, 3], X[1, 3]) <= cfg.workspace_radius + 5e-4


def test_chamfer_guides_a_peg_within_the_capture_radius_and_a_sharp_rim_jams_it():
    """1.5 mm off the axis with 0.5 mm clearance: the 45-degree bevel (capture radius 2 mm) slides the
    peg in; the sharp opening (chamfer=False) catches its edge and the compliant peg tilts and jams."""
    cfg = PegConfig()  # capture_radius 2 mm
    hole = mismatched_hole([0.0015, 0.0], [0.0, 0.0])
    env = MujocoPegInHole(hole, cfg)
    X = _push(env, DOWN, 60)
    e = env.errors(X)
    assert env.inserted(X) and e["lateral"] <= cfg.clearance + 1e-4 and e["tilt"] < np.deg2rad(1.0)
    sharp = MujocoPegInHole(hole, cfg, chamfer=False)
    X = _push(sharp, DOWN, 60)
    e = sharp.errors(X)
    assert not sharp.inserted(X) and e["depth"] < 0.005 and e["tilt"] > np.deg2rad(5.0)
