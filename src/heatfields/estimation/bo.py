"""Local Bayesian-optimisation baseline for tactile mapping (thesis Sec. 4.4.1, Q4).

A "matched budget" BO: the same surface agent (dynamics, speed limit, footprint) as PC-HEDAC,
the same heat-kernel GP and the same batch size. Between GP updates the acquisition
(``mu + kappa sigma``, upper confidence bound) is fixed; the agent repeatedly picks the best
not-yet-visited point within ``radius`` of itself (local BO: greedy, with no regard for the
path there), drives to it along the surface and samples continuously on the way. A point is
"visited" once it has been inside the footprint radius since the last update.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import as_finite_array, check_nonnegative, check_positive
from ..ergodic.surface import SurfaceAgent, SurfaceController, as_cloud, reject_renamed, validate_target
from ..operators import laplacian

__all__ = ["LocalBOController", "ucb_acquisition"]


def ucb_acquisition(mean, variance, kappa: float = 2.0) -> np.ndarray:
    """Upper confidence bound ``mu + kappa sqrt(var)`` ``(N,)``."""
    mu = as_finite_array(mean, "mean")
    var = as_finite_array(variance, "variance", shape=mu.shape)
    return mu + check_nonnegative(kappa, "kappa") * np.sqrt(np.maximum(var, 0.0))


class LocalBOController(SurfaceController):
    """Greedy local goal selection on an acquisition, followed by a surface agent.

    Args:
        cloud: the :class:`~heatfields.PointCloud`.
        radius: goals are chosen among points within this distance [m] (default ``10 h``).
        footprint_sigma, footprint_neighbors, coverage_rate: the coverage footprint (as
            PC-HEDAC; default ``sigma = 3 h / sqrt(2)``); points within ``sqrt(2) sigma`` (where the
            footprint is ``exp(-1)``) count as visited.
        dt, max_speed, damping, gain, n_neighbors, max_offset, start: the agent (as PC-HEDAC;
            ``gain`` defaults to ``2 damping max_speed``).

    ``set_target(acquisition)`` sets the acquisition values ``(N,)`` (any real numbers);
    :meth:`set_metric_target` sets the distribution the ergodic metric compares with.
    """

    def __init__(self, cloud, *, radius: float | None = None, footprint_sigma: float | None = None,
                 footprint_neighbors: int | None = None, coverage_rate: float = 1.0, dt: float = 0.1,
                 max_speed: float | None = None, damping: float = 1.0, gain: float | None = None,
                 n_neighbors: int = 32, max_offset: float | None = None, start=None, **renamed):
        reject_renamed(renamed, "LocalBOController")
        self.cloud = as_cloud(cloud)
        N = self.cloud.n_points
        self.agent = SurfaceAgent(self.cloud, start, n_neighbors=n_neighbors, dt=dt, max_speed=max_speed,
                                  damping=damping, max_offset=max_offset)
        self.h = self.agent.h
        self.radius = 10.0 * self.h if radius is None else check_positive(radius, "radius")
        self._init_footprint(footprint_sigma, footprint_neighbors, coverage_rate, default_sigma=3.0 * self.h / math.sqrt(2.0))
        self.gain = 2.0 * max(self.agent.damping, 1e-12) * self.agent.max_speed if gain is None else check_positive(gain, "gain")
        self._index = self._footprint_index()
        self._mass = np.asarray(laplacian(self.cloud).mass)
        self._P = np.asarray(self.cloud.points)
        self._p = np.zeros(N)
        self._acq = np.zeros(N)
        self._visited = np.zeros(N, dtype=bool)
        self._qbar = np.full(N, 1.0 / N)
        self.goal: int | None = None
        self.n_steps = 0
        self.goals_chosen = 0

    @property
    def dt(self) -> float:
        return self.agent.dt

    def set_target(self, acquisition) -> None:
        """New acquisition values ``(N,)``; forgets the visited set and the current goal."""
        a = as_finite_array(acquisition, "acquisition", shape=(self.cloud.n_points,))
        self._acq[:] = a
        self._visited[:] = False
        self.goal = None

    def set_metric_target(self, target) -> None:
        """The distribution ``(N,)`` the ergodic :meth:`metric` compares the coverage with."""
        self._set_target_masses(validate_target(target, self.cloud.n_points))

    def _choose_goal(self) -> int:
        x = self.agent.position
        d = np.linalg.norm(self._P - x, axis=1)
        cand = (d <= self.radius) & ~self._visited
        if not np.any(cand):
            cand = ~self._visited
        if not np.any(cand):
            cand = np.ones_like(cand)
        i = int(np.flatnonzero(cand)[np.argmax(self._acq[cand])])
        self.goals_chosen += 1
        return i

    def _step(self, traj_row, nrm_row, grad_row) -> int:
        """One step towards the current goal; ``grad_row`` records the force."""
        a = self.agent
        x = a.position
        idx, d = self._deposit(x)
        self._visited[idx[d <= math.sqrt(2.0) * self.footprint_sigma]] = True
        if self.goal is None or self._visited[self.goal]:
            self.goal = self._choose_goal()
        dirn = self._P[self.goal] - x
        n_ = a.normal
        dirn -= np.dot(dirn, n_) * n_
        nd = np.linalg.norm(dirn)
        force = self.gain * dirn / nd if nd > 0 else np.zeros(3)
        traj_row[:] = x
        nrm_row[:] = n_
        grad_row[:] = force
        a.advance(force)
        return 0
