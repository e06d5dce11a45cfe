"""Robustness to sensing noise versus diffusion time (Fig. 6.5), at a small scale.

Trajectories follow the local x-axis over the surface from the start end (a surface
streamline); the RMSE is measured against the noise-free reference (beta = 1000), as in the
thesis. Measured here (banana, 3000 points, 6 trials, beta 1 / 10 / 100 / 1000): keypoint
noise (sigma 20 mm) 30 / 29 / 28 / 11 mm; holes (10 x 5 mm) 6.1 / 4.0 / 2.3 / 2.0 mm. For
Gaussian position noise (sigma 3 mm) the trajectory RMSE is flat (10.2 / 9.7 / 8.7 / 9.8 mm,
dominated by the noise of the sampled positions themselves), but the frames' x-axes get
closer to the clean ones (mean angle 29 / 24 / 23 / 23 deg), which is tested instead. Removing
half of the cloud as well (the thesis' topological noise) did *not* reproduce the trend with
this streamline metric (5.5 / 7.9 / 12.2 / 13.8 mm): see the fig6.5 experiment.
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


def test_reference_reaches_the_goal(setup):
    base, e, x0, ref = setup
    assert np.linalg.norm(ref[-1] - e[1]) < 0.03 and ref.shape[0] > 30
    assert trajectory_rmse(ref, ref) == 0.0


@pytest.mark.parametrize("noise", ["keypoints", "holes"])
def test_trajectory_rmse_falls_with_diffusion_time(setup, noise):
    base, e, x0, ref = setup
    err = {10: [], 1000: []}
    for trial in range(3):
        rng = np.random.default_rng(100 + trial)
        if noise == "keypoints":
            idx = perturb_keypoints(base, e, 0.02, rng)
            cloud, kp = base, (int(idx[0]), int(idx[1]))
        else:
            cloud, kp = random_holes(base, 10, 0.005, rng), (e[0], e[1])
        for beta in err:
            err[beta].append(_rmse(cloud, kp, x0, ref, beta))
    short, long = np.mean(err[10]), np.mean(err[1000])
    assert long < short, (noise, err)


def test_geometric_noise_frames_closer_with_longer_diffusion(setup):
    base, e, _, _ = setup
    ref = OrientationField(base, keypoints=(e[0], e[1]), beta=1000).surface_frames[:, :, 0]
    ang = {}
    for beta in (1, 1000):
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
