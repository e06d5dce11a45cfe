"""Local Bayesian-optimisation baseline for tactile mapping (thesis Sec. 4.4.1, Q4).

A "matched budget" BO: the same surface agent (dynamics, speed limit, footprint) as PC-HEDAC,
the same heat-kernel GP and the same batch size. Between GP updates the acquisition
(``mu + kappa sigma``, upper confidence bound) is fixed; the agent repeatedly picks the best
not-yet-visited point within ``radius`` of itself (local BO: greedy, with no regard for the
path there), drives to it along the surface and samples continuously on the way. A point is
"visited" once it has been inside the footprint radius since the last update.
"""

from __future__ import annotations

import time

import numpy as np

from .._validation import as_finite_array, check_int, check_nonnegative, check_positive
from ..ergodic.surface import SurfaceAgent, SurfaceIndex, SurfaceRun, _as_cloud, _count_within, _metric, validate_target

__all__ = ["LocalBOController", "ucb_acquisition"]


def ucb_acquisition(mean, variance, kappa: float = 2.0) -> np.ndarray:
    """Upper confidence bound ``mu + kappa sqrt(var)`` ``(N,)``."""
    mu = as_finite_array(mean, "mean")
    var = as_finite_array(variance, "variance", shape=mu.shape)
    return mu + check_nonnegative(kappa, "kappa") * np.sqrt(np.maximum(var, 0.0))


class LocalBOController:
    """Greedy local goal selection on an acquisition, followed by a surface agent.

    Args:
        cloud: the :class:`~heatfields.PointCloud`.
        radius: goals are chosen among points within this distance [m] (default ``10 h``).
        footprint_radius, footprint_neighbors, coverage_rate: the coverage footprint (as
            PC-HEDAC); points inside ``footprint_radius`` count as visited.
        dt, max_speed, damping, gain, n_neighbors, max_offset, start: the agent (as PC-HEDAC;
            ``gain`` defaults to ``2 damping max_speed``).

    ``set_target(acquisition)`` sets the acquisition values ``(N,)`` (any real numbers);
    :meth:`set_metric_target` sets the distribution the ergodic metric compares with.
    """

    def __init__(self, cloud, *, radius: float | None = None, footprint_radius: float | None = None,
                 footprint_neighbors: int | None = None, coverage_rate: float = 1.0, dt: float = 0.1,
                 max_speed: float | None = None, damping: float = 1.0, gain: float | None = None,
                 n_neighbors: int = 32, max_offset: float | None = None, start=None):
        self.cloud = _as_cloud(cloud)
        N = self.cloud.n_points
        self.agent = SurfaceAgent(self.cloud, start, n_neighbors=n_neighbors, dt=dt, max_speed=max_speed,
                                  damping=damping, max_offset=max_offset)
        self.h = self.agent.h
        self.radius = 10.0 * self.h if radius is None else check_positive(radius, "radius")
        self.footprint_radius = 3.0 * self.h if footprint_radius is None else check_positive(footprint_radius, "footprint_radius")
        kf = _count_within(self.cloud, 2.0 * self.footprint_radius) if footprint_neighbors is None else footprint_neighbors
        self.footprint_neighbors = check_int(kf, "footprint_neighbors", minimum=1, maximum=N)
        self.coverage_rate = check_nonnegative(coverage_rate, "coverage_rate")
        self.gain = 2.0 * max(self.agent.damping, 1e-12) * self.agent.max_speed if gain is None else check_positive(gain, "gain")
        self._index = SurfaceIndex(self.cloud.points, self.footprint_neighbors, tree=self.cloud.tree)
        self._mass = np.asarray(self.cloud.laplacian().mass)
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

    @property
    def time(self) -> float:
        return self.n_steps * self.agent.dt

    @property
    def position(self) -> np.ndarray:
        return self.agent.position

    @property
    def coverage(self) -> np.ndarray:
        return self._p.copy()

    def set_target(self, acquisition) -> None:
        """New acquisition values ``(N,)``; forgets the visited set and the current goal."""
        a = as_finite_array(acquisition, "acquisition", shape=(self.cloud.n_points,))
        self._acq[:] = a
        self._visited[:] = False
        self.goal = None

    def set_metric_target(self, target) -> None:
        q = validate_target(target, self.cloud.n_points)
        qm = q * self._mass
        self._qbar[:] = qm / float(np.sum(qm))

    def metric(self) -> float:
        return float(_metric(self._qbar, self._p, self._mass))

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

    def step(self) -> np.ndarray:
        return self.run(1).positions[0]

    def run(self, n_steps: int, metric_every: int = 0) -> SurfaceRun:
        n = check_int(n_steps, "n_steps", minimum=0)
        me = check_int(metric_every, "metric_every", minimum=0)
        traj = np.zeros((n, 3))
        nrm = np.zeros((n, 3))
        grad = np.zeros((n, 3))
        met = np.zeros(n // me if me else 0)
        t0 = time.perf_counter()
        r2 = self.footprint_radius**2
        a = self.agent
        for i in range(n):
            x = a.position
            idx, d = self._index.query(x)
            self._p[idx] += self.coverage_rate * np.exp(-(d * d) / r2)
            self._visited[idx[d <= self.footprint_radius]] = True
            if self.goal is None or self._visited[self.goal]:
                self.goal = self._choose_goal()
            dirn = self._P[self.goal] - x
            n_ = a.normal
            dirn -= np.dot(dirn, n_) * n_
            nd = np.linalg.norm(dirn)
            force = self.gain * dirn / nd if nd > 0 else np.zeros(3)
            traj[i] = x
            nrm[i] = n_
            grad[i] = force
            a.advance(force)
            self.n_steps += 1
            if me and (i + 1) % me == 0:
                met[(i + 1) // me - 1] = self.metric()
        steps = (self.n_steps - n) + me * np.arange(1, met.size + 1) if me else np.zeros(0, dtype=np.int64)
        return SurfaceRun(traj, nrm, grad, met, steps, 0, time.perf_counter() - t0)
