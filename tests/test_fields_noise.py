"""Robustness to sensing noise versus diffusion time (Fig. 6.5), at a small scale.

Trajectories follow the local x-axis over the surface from the start end (a surface
streamline); the RMSE is measured against the noise-free field **at the same beta** (a
beta = 1000 reference alone scores 3.3 / 2.2 / 0.5 / 0 mm at beta 1 / 10 / 100 / 1000 without
any noise, which penalised short diffusion). ``heatfields reproduce fig6.5`` (banana, 3000
points, 50 trials, Theil-Sen slope over all betas with 95 % CI) gives: keypoint noise falls
(49.9 / 43.6 / 30.4 / 17.6 mm), holes fall (3.4 / 2.5 / 1.8 / 1.5 mm), half removed plus
holes falls (25.9 / 19.8 / 14.8 / 13.5 mm), Gaussian position noise is flat
(10.7 / 9.0 / 10.4 / 10.7 mm, slope CI [-0.71, +0.21] mm/decade) while its frames' x-axes do
get closer to the clean ones (28.3 / 23.7 / 22.9 / 22.8 deg), which is tested here instead.
"""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.fields import OrientationField
from heatfields.fields.streamline import resample_by_arclength, surface_streamline, trajectory_rmse
from heatfields.geometry import shapes
from heatfields.geometry.noise import gaussian_noise, perturb_keypoints, random_holes


@pytest.fixture(scope="module")
def setup():
    base = shapes.banana(2000)
    e = base.ends
    ref_field = OrientationField(base, keypoints=(e[0], e[1]), beta=1000)
    x0 = base.points[int(np.argmin(np.abs(ref_field.progress - 0.05)))]
    ref = surface_streamline(ref_field, x0, end=0.95, step=0.003)
    return base, e, x0, ref


def _rmse(cloud, kp, x0, ref, beta):
    f = OrientationField(cloud, keypoints=kp, beta=beta)
    return trajectory_rmse(surface_streamline(f, x0, end=0.95, step=0.003), ref)


def _reference(base, e, x0, beta):
    """The noise-free streamline at the same beta (the corrected Fig. 6.5 reference)."""
    f = OrientationField(base, keypoints=(e[0], e[1]), beta=beta)
    return surface_streamline(f, x0, end=0.95, step=0.003)


def test_reference_reaches_the_goal(setup):
    base, e, x0, ref = setup
    assert np.linalg.norm(ref[-1] - e[1]) < 0.03 and ref.shape[0] > 30
    assert trajectory_rmse(ref, ref) == 0.0


@pytest.mark.parametrize("noise", ["keypoints", "holes"])
def test_trajectory_rmse_falls_with_diffusion_time(setup, noise):
    base, e, x0, _ = setup
    err = {10: [], 1000: []}
    refs = {beta: _reference(base, e, x0, beta) for beta in err}
    for trial in range(3):
        rng = np.random.default_rng(100 + trial)
        if noise == "keypoints":
            idx = perturb_keypoints(base, e, 0.02, rng)
            cloud, kp = base, (int(idx[0]), int(idx[1]))
        else:
            cloud, kp = random_holes(base, 10, 0.005, rng), (e[0], e[1])
        for beta in err:
            err[beta].append(_rmse(cloud, kp, x0, refs[beta], beta))
    short, long = np.mean(err[10]), np.mean(err[1000])
    assert long < short, (noise, err)


def test_geometric_noise_frames_closer_with_longer_diffusion(setup):
    base, e, _, _ = setup
    ang = {}
    import warnings

    from heatfields.errors import DegenerateResultWarning

    for beta in (1, 1000):
        with warnings.catch_warnings():
            # beta = 1 is the deliberately short diffusion: most of this cloud is out of its reach
            # (singular), which the field says with a DegenerateResultWarning
            warnings.simplefilter("ignore" if beta == 1 else "error", DegenerateResultWarning)
            ref = OrientationField(base, keypoints=(e[0], e[1]), beta=beta).surface_frames[:, :, 0]  # same beta
            vals = []
            for trial in range(2):
                c = gaussian_noise(base, 0.003, np.random.default_rng(trial))
                x = OrientationField(c, keypoints=(e[0], e[1]), beta=beta).surface_frames[:, :, 0]
                vals.append(np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", x, ref), -1, 1))).mean())
        ang[beta] = np.mean(vals)
    assert ang[1000] < ang[1] - 2.0, ang


def test_resample_by_arclength():
    T = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0]])
    R = resample_by_arclength(T, 5)
    np.testing.assert_allclose(R, [[0, 0, 0], [0.5, 0, 0], [1, 0, 0], [1, 0.5, 0], [1, 1, 0]])
