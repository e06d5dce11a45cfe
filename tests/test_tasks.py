"""Local action primitives (Sec. 6.2.4, Eq. 6.7): closed-loop slicing, peeling and coverage in
local frames, with phase changes and a commanded surface distance."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.errors import InputError
from heatfields.fields import OrientationField, orthonormal_check
from heatfields.geometry import shapes
from heatfields.tasks import Cover, Follow, Peel, Slice, express_in_frames, rollout, start_position, trajectory_stats


@pytest.fixture(scope="module")
def banana_field():
    return OrientationField(shapes.banana(1500), keypoints="auto", beta=1000)


@pytest.fixture(scope="module")
def capsule_field():
    return OrientationField(shapes.bent_capsule(1500), keypoints="auto", beta=1000)


def _phases(tr):
    return [p for _, p in tr.events]


def test_bidirectional_peel(banana_field):
    f = banana_field
    pol = Peel(3, bidirectional=True, start=0.12, end=0.88, distance=0.0, lift_height=0.008, side_step=0.008)
    tr = rollout(f, pol, start_position(f, 0.12, 0.015), step=0.002, max_steps=3000, rng=0)
    assert tr.done
    ph = _phases(tr)
    assert ph.count("peel") == 3 and ph.count("lift") == 2 and ph.count("side_step") == 2 and "return" not in ph
    assert ph[0] == "approach" and ph[-1] == "done"
    # strokes alternate direction: progress goes up, down, up
    m = tr.mask("peel")
    strokes = np.split(np.flatnonzero(m), np.flatnonzero(np.diff(np.flatnonzero(m)) > 1) + 1)
    slopes = [np.sign(tr.progress[s[-1]] - tr.progress[s[0]]) for s in strokes]
    assert slopes == [1, -1, 1]
    # the commanded surface distance is held during the strokes
    st = trajectory_stats(tr, policy=pol)
    assert st["contact_distance_rmse_m"] < 0.5e-3 and st["contact_distance_max_abs_m"] < 2e-3
    assert st["progress_max"] >= 0.88 and st["progress_min"] <= 0.13
    # the actions in contact are pure local-x motion plus a small z correction (Eq. 6.7)
    a = tr.actions[m]
    np.testing.assert_allclose(np.abs(a[:, 0]), 1.0)
    assert np.all(a[:, 1] == 0)
    err, det = orthonormal_check(tr.frames)
    assert err < 1e-10 and abs(det - 1) < 1e-10
    # velocities re-expressed in the frames used give back the actions
    np.testing.assert_allclose(express_in_frames(tr.velocities, tr.frames), tr.actions, atol=1e-12)


def test_one_way_peel_returns_in_the_air(banana_field):
    f = banana_field
    pol = Peel(2, bidirectional=False, start=0.12, end=0.88, lift_height=0.008, side_step=0.008)
    tr = rollout(f, pol, start_position(f, 0.12, 0.015), step=0.002, max_steps=3000, rng=1)
    assert tr.done
    ph = _phases(tr)
    assert ph.count("peel") == 2 and ph.count("return") == 1
    ret = tr.mask("return")
    assert np.all(tr.distance[ret] > 0.004)  # at the lift height, off the surface
    m = tr.mask("peel")
    strokes = np.split(np.flatnonzero(m), np.flatnonzero(np.diff(np.flatnonzero(m)) > 1) + 1)
    assert all(tr.progress[s[-1]] > tr.progress[s[0]] for s in strokes)


def test_slice_cuts_through_and_lifts(capsule_field):
    f = capsule_field
    pol = Slice(3, start=0.25, end=0.75, hover=0.01, depth=0.012)
    tr = rollout(f, pol, start_position(f, 0.15, 0.02), step=0.002, max_steps=3000, rng=2)
    assert tr.done
    ph = _phases(tr)
    assert ph.count("cut") == 3 and ph.count("lift") == 3
    # each cut goes straight (latched frame) and reaches the depth below the surface
    cut = np.flatnonzero(tr.mask("cut"))
    groups = np.split(cut, np.flatnonzero(np.diff(cut) > 1) + 1)
    for g in groups:
        F = tr.frames[g]
        assert np.abs(F - F[0]).max() == 0.0
        assert tr.distance[g[-1]] < -0.008
    # slices at the requested progress values
    starts = [g[0] for g in groups]
    np.testing.assert_allclose(tr.progress[starts], pol.targets, atol=0.05)
    st = trajectory_stats(tr, policy=pol)
    assert st["contact_distance_rmse_m"] < 1e-3  # hover height held while sliding


def test_cover_loops_inward_on_a_bowl():
    bowl = shapes.bowl(1500)
    f = OrientationField(bowl, keypoints="boundary", beta=10)
    pol = Cover(spacing=0.01, start=0.08, end=0.8, max_loops=6)
    tr = rollout(f, pol, start_position(f, 0.08, 0.01), step=0.002, max_steps=3000, rng=3)
    assert tr.done
    ph = _phases(tr)
    assert ph.count("loop") >= 3 and ph.count("inward") >= 2
    # loops go around the axis of the bowl: the azimuth covers the full circle in each loop
    loop = np.flatnonzero(tr.mask("loop"))
    first = np.split(loop, np.flatnonzero(np.diff(loop) > 1) + 1)[0]
    az = np.unwrap(np.arctan2(tr.positions[first, 1], tr.positions[first, 0]))
    assert abs(az[-1] - az[0]) > 1.8 * np.pi
    # and each later loop is further inward (higher progress)
    starts = [g[0] for g in np.split(loop, np.flatnonzero(np.diff(loop) > 1) + 1)]
    assert np.all(np.diff(tr.progress[starts]) > 0)


def test_the_same_primitive_transfers_across_shapes(banana_field, capsule_field):
    """The local actions are the same program on different objects: the same phase sequence."""
    runs = []
    for f in (banana_field, capsule_field):
        pol = Peel(2, start=0.15, end=0.85, lift_height=0.008, side_step=0.008)
        runs.append(rollout(f, pol, start_position(f, 0.15, 0.015), step=0.002, max_steps=3000, rng=4))
    assert all(r.done for r in runs)
    assert _phases(runs[0]) == _phases(runs[1])


def test_follow_streamline(banana_field):
    f = banana_field
    tr = rollout(f, Follow(end=0.9, distance=0.01), start_position(f, 0.1, 0.01), step=0.003, rng=5, n_walks=128)
    assert tr.done and tr.progress[-1] >= 0.85
    assert np.abs(tr.distance[tr.mask("follow")] - 0.01).max() < 2e-3


def test_bad_parameters(banana_field):
    with pytest.raises(InputError):
        Peel(0)
    with pytest.raises(InputError):
        Peel(2, start=0.9, end=0.1)
    with pytest.raises(InputError):
        Peel(2, distance=0.02, lift_height=0.01)
    with pytest.raises(InputError):
        Slice(2, hover=-0.01)
    with pytest.raises(InputError):
        Cover(spacing=0.0)
    with pytest.raises(InputError):
        rollout(banana_field, "peel", [0.0, 0.0, 0.1])
    with pytest.raises(InputError):
        rollout(banana_field, Peel(1), [0.0, 0.0])
    with pytest.raises(InputError):
        rollout(banana_field, Peel(1), [0.0, 0.0, 0.1], progress="geodesic")


def test_max_steps_stops_unfinished(banana_field):
    f = banana_field
    tr = rollout(f, Peel(3), start_position(f, 0.1, 0.015), step=0.002, max_steps=20, rng=0)
    assert not tr.done and tr.n_steps == 20 and tr.positions.shape == (21, 3)
