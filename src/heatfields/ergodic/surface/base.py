"""What every controller that drives one agent over a point cloud shares.

:class:`SurfaceController` holds the ``run()`` loop, its record (:class:`SurfaceRun`) and the
read-outs (``time``, ``position``, ``coverage``, ``metric()``) of PC-HEDAC
(:class:`~heatfields.ergodic.surface.SurfaceErgodicController`), the surface baselines
(:mod:`heatfields.ergodic.surface_baselines`) and the local-BO baseline
(:class:`~heatfields.estimation.bo.LocalBOController`), so that all of them record and score
a run the same way. The module-level helpers are the pieces those controllers (and the
estimation layer) build on: :func:`as_cloud`, :func:`validate_target`,
:func:`typical_neighbor_count` and :func:`coverage_ergodicity`.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..._validation import as_finite_array, as_points, check_int, check_nonnegative, check_positive
from ...errors import HeatfieldsWarning, InputError, RenamedArgumentError

__all__ = [
    "SurfaceController",
    "SurfaceRun",
    "as_cloud",
    "validate_target",
    "typical_neighbor_count",
    "coverage_ergodicity",
    "array_readout",
    "gaussian_footprint",
    "reject_renamed",
    "detect_stall",
    "target_start",
]

#: renamed keyword arguments of the surface controllers: old name -> what to pass instead
RENAMED_ARGUMENTS = {
    "footprint_radius": (
        "footprint_sigma", "footprint_sigma is the Gaussian's standard deviation, k = exp(-d^2 / (2 sigma^2)), as "
        "on grids (HEDAC, SMCAgents, GridCoverage); the old radius r (k = exp(-d^2 / r^2)) is sigma = r / sqrt(2)"),
}


def reject_renamed(options: dict, owner: str) -> None:
    """Raise :class:`~heatfields.errors.RenamedArgumentError` naming the new argument for any
    renamed one in ``options`` (see :data:`RENAMED_ARGUMENTS`), ``TypeError`` for any other."""
    for name in options:
        if name in RENAMED_ARGUMENTS:
            new, how = RENAMED_ARGUMENTS[name]
            raise RenamedArgumentError(f"{owner}: {name!r} was renamed {new!r}; {how}")
    if options:
        raise TypeError(f"{owner}() got unexpected keyword argument(s) {sorted(options)}")


def gaussian_footprint(distance, footprint_sigma: float) -> np.ndarray:
    """Coverage footprint ``k = exp(-d^2 / (2 sigma^2))`` (Eq. 4.20 with ``r_a = 2 sigma^2``).

    Args:
        distance: Euclidean distances ``d`` [m] (any shape), not squared.
        footprint_sigma: the Gaussian's standard deviation ``sigma`` [m] (the same
            parameterisation as the grids' ``footprint_sigma``); ``k = exp(-1/2)`` at
            ``d = sigma``, ``exp(-1)`` at ``sqrt(2) sigma``.
    """
    d = as_finite_array(distance, "distance")
    s = check_positive(footprint_sigma, "footprint_sigma")
    return np.exp(-(d * d) / (2.0 * s * s))


def array_readout(attr: str, doc: str) -> property:
    """A read-only property that returns a copy of the array attribute ``attr`` (so that a
    caller cannot change a controller's state through a read-out)."""
    return property(lambda self: getattr(self, attr).copy(), doc=doc)


def as_cloud(cloud):
    """``cloud`` as a :class:`~heatfields.PointCloud` (``(N, 3)`` points [m] are wrapped)."""
    from ...geometry.pointcloud import PointCloud

    if isinstance(cloud, PointCloud):
        return cloud
    return PointCloud(as_points(cloud, "cloud"))


def validate_target(target, n: int | None = None, name: str = "target") -> np.ndarray:
    """Check a target distribution ``q``: finite, ``>= 0``, not all zero; returns float64 copy."""
    q = np.array(as_finite_array(target, name), dtype=np.float64, copy=True)
    if q.ndim != 1 or (n is not None and q.shape[0] != n):
        want = f"({n},)" if n is not None else "(N,)"
        raise InputError(f"{name} must have shape {want} (one value per cloud point), got {q.shape}")
    if np.any(q < 0):
        raise InputError(
            f"{name} has {int(np.sum(q < 0))} negative value(s) (min {q.min():.3g}); a coverage target is a "
            "non-negative density: clip or shift it"
        )
    if not np.any(q > 0):
        raise InputError(f"{name} is zero everywhere: there is nothing to cover; give a target with positive values")
    return q


def typical_neighbor_count(cloud, radius: float, n_sample: int = 256) -> int:
    """Typical (90th percentile) number of cloud points within ``radius`` [m] of a cloud point
    (sampled at about ``n_sample`` points; at least 1, at most N)."""
    P = cloud.points
    sample = P[:: max(1, P.shape[0] // n_sample)]
    counts = np.array([len(l) for l in cloud.tree.query_ball(sample, radius)])
    return int(max(1, min(P.shape[0], np.percentile(counts, 90))))


def coverage_ergodicity(target_masses: np.ndarray, coverage: np.ndarray, mass: np.ndarray) -> float:
    """Normalised ergodicity (Eq. 3.14) as :func:`heatfields.ergodic.metrics.normalized_ergodicity`
    with the target probability masses ``target_masses`` (sum 1) precomputed and the coverage
    turned into probability masses ``coverage * mass / sum(coverage * mass)``."""
    cm = coverage * mass
    tot = float(np.sum(cm))
    if tot <= 0:
        return float(np.linalg.norm(target_masses))
    return float(np.linalg.norm(np.maximum(target_masses - cm / tot, 0.0)))


@dataclass
class SurfaceRun:
    """Record of :meth:`SurfaceController.run`.

    Attributes:
        positions: ``(n, 3)`` projected agent positions [m], one per step (before moving).
        normals: ``(n, 3)`` surface normals (orientation targets).
        gradients: ``(n, 3)`` the command of each step (PC-HEDAC: tangent gradients of the
            diffused field; the baselines: their own command, see each class).
        metric: ``(m,)`` ergodic metric after every ``metric_every`` steps (empty if 0).
        metric_steps: ``(m,)`` step counts (since the controller's start) of ``metric``.
        guard_count: boundary-guard activations during the run.
        wall_time: seconds spent in the run.
        stalled: True when the agent made no progress over some window of the run (see
            :func:`detect_stall`); None when not checked (a run no longer than the window).
        stall_step: step count (since the controller's start) at the end of the first stalled
            window, -1 if none.
        min_window_path: smallest path length over a window, relative to ``max_speed dt window``
            (1 = full speed throughout; nan when not checked).
    """

    positions: np.ndarray
    normals: np.ndarray
    gradients: np.ndarray
    metric: np.ndarray
    metric_steps: np.ndarray
    guard_count: int
    wall_time: float
    stalled: bool | None = None
    stall_step: int = -1
    min_window_path: float = float("nan")


def detect_stall(positions, step_length: float, window: int = 200, fraction: float = 0.25,
                 confine_radius: float = 0.0) -> tuple[int, float]:
    """First window of ``window`` steps without progress.

    A window makes no progress when the path length along it is below
    ``fraction * step_length * window`` (``step_length = max_speed dt`` [m], the path at full
    speed), or when all its positions lie within ``confine_radius`` [m] of their mean (an
    agent circling on one spot; 0 disables this test). A constant-speed HEDAC agent moves at
    about full speed while the field guides it; pinned at a guard or oscillating about a
    spurious maximum it does not.

    Args:
        positions: ``(n, 3)`` positions [m], one per step.
        step_length: full-speed path per step [m].
        window: steps per sliding window.
        fraction: progress threshold (see above).
        confine_radius: see above [m].

    Returns ``(i, r)``: ``i`` the index into ``positions`` of the end of the first stalled
    window (-1 if none; also -1 when ``n <= window``) and ``r`` the smallest window path
    relative to ``step_length * window`` (nan when ``n <= window``).
    """
    X = as_finite_array(positions, "positions")
    if X.ndim != 2 or X.shape[1] != 3:
        raise InputError(f"positions must be (n, 3), got shape {X.shape}")
    w = check_int(window, "window", minimum=1)
    L = check_positive(step_length, "step_length")
    f = check_nonnegative(fraction, "fraction")
    R = check_nonnegative(confine_radius, "confine_radius")
    if X.shape[0] <= w:
        return -1, float("nan")
    cs = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))]
    path = (cs[w:] - cs[:-w]) / (L * w)  # path over positions [i, i + w]
    bad = path < f
    if R > 0:
        stride = max(1, w // 10)
        for i in range(0, X.shape[0] - w, stride):
            Y = X[i: i + w + 1]
            if not bad[i] and float(np.max(np.linalg.norm(Y - Y.mean(axis=0), axis=1))) < R:
                bad[i] = True
    hit = np.flatnonzero(bad)
    return (int(hit[0]) + w if hit.size else -1), float(path.min())


_METHODS = ("incremental", "naive", "numpy")
_SOURCES = ("exp", "residual")


def target_start(cloud, target) -> int:
    """Default start: the point nearest the centroid of the cloud's piece (connected component
    of its k-NN graph) that holds the most target mass. A single-view scan often falls apart
    into pieces; the agent cannot leave the one it starts on. Warns when some target lies on
    other pieces (unreachable from the start)."""
    q = np.asarray(target, dtype=np.float64)
    n, lab = cloud.components
    if n == 1:
        comp = np.arange(cloud.n_points)
    else:
        mass = np.bincount(lab, weights=q, minlength=n)
        best = int(np.argmax(mass))
        comp = np.flatnonzero(lab == best)
        lost = 1.0 - float(mass[best] / mass.sum())
        if lost > 0.01:
            warnings.warn(
                f"{100 * lost:.1f}% of the target lies on pieces of the cloud (of {n}) other than the one the agent "
                f"starts on ({comp.size} points); the agent cannot reach them. Give a target on one piece or clean "
                "the scan",
                HeatfieldsWarning,
                stacklevel=3,
            )
    P = np.asarray(cloud.points)[comp]
    return int(comp[int(np.argmin(np.sum((P - P.mean(axis=0)) ** 2, axis=1)))])


class SurfaceController:
    """Base of the single-agent controllers on a point cloud: the run loop and the read-outs.

    A subclass sets, in its constructor, ``cloud``, ``n_steps`` (0), ``_mass`` (point areas),
    ``_p`` (coverage), ``_qbar`` (target probability masses, see :meth:`_store_target`) and
    either ``agent`` (a :class:`~heatfields.ergodic.surface.SurfaceAgent`) or its own
    :attr:`position`; it provides ``dt`` [s] and one control step, :meth:`_step`, or a whole
    compiled loop, :meth:`_advance`.
    """

    n_steps: int = 0
    # set by the subclass constructor (see the class docstring)
    cloud: Any
    agent: Any
    dt: Any  # [s]; an attribute or a property of the subclass
    _mass: np.ndarray
    _p: np.ndarray
    _q: np.ndarray
    _qbar: np.ndarray
    _index: Any

    # -------------------------------------------------------------- read-outs
    @property
    def time(self) -> float:
        """Elapsed control time ``n_steps * dt`` [s]."""
        return self.n_steps * self.dt

    @property
    def position(self) -> np.ndarray:
        """Projected agent position ``(3,)`` [m]."""
        return self.agent.position

    coverage = array_readout("_p", "Coverage ``p`` (N,) (Eq. 4.21).")
    target = array_readout("_q", "Current target ``q`` normalised to max 1 (N,).")

    def metric(self) -> float:
        """Normalised ergodicity (Eq. 3.14) of the current coverage against the current target,
        with the library's convention (probability masses with the point areas, see
        :func:`heatfields.ergodic.metrics.normalized_ergodicity`)."""
        return coverage_ergodicity(self._qbar, self._p, self._mass)

    # -------------------------------------------------------------- shared set-up
    def _set_target_masses(self, q: np.ndarray) -> None:
        """``_qbar = q m / sum(q m)``: the target as probability masses (for :meth:`metric`)."""
        qm = q * self._mass
        self._qbar[:] = qm / float(np.sum(qm))

    def _store_target(self, target) -> None:
        """Validate ``target``, keep it normalised to max 1 in ``_q`` and set ``_qbar``."""
        q = validate_target(target, self.cloud.n_points)
        self._q[:] = q / q.max()
        self._set_target_masses(self._q)

    def _init_footprint(self, footprint_sigma, footprint_neighbors, coverage_rate, default_sigma: float) -> None:
        """Footprint standard deviation [m] (``default_sigma`` when None), neighbours (default: the
        typical count within ``2 sqrt(2) sigma``, where the Gaussian has fallen to ``exp(-4)``)
        and rate."""
        self.footprint_sigma = default_sigma if footprint_sigma is None else check_positive(footprint_sigma, "footprint_sigma")
        if footprint_neighbors is None:
            footprint_neighbors = typical_neighbor_count(self.cloud, 2.0 * math.sqrt(2.0) * self.footprint_sigma)
        self.footprint_neighbors = check_int(footprint_neighbors, "footprint_neighbors", minimum=1, maximum=self.cloud.n_points)
        self.coverage_rate = check_nonnegative(coverage_rate, "coverage_rate")

    def _footprint_index(self):
        """A voxel index over the cloud answering the ``footprint_neighbors`` nearest points."""
        from ...spatial.voxel import VoxelIndex

        return VoxelIndex(self.cloud.points, self.footprint_neighbors, tree=self.cloud.tree)

    def _deposit(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Add the Gaussian footprint at ``x`` to the coverage; returns ``(idx, dist [m])`` of the
        footprint points (needs ``self._index`` from :meth:`_footprint_index`)."""
        idx, d = self._index.query(x)
        self._p[idx] += self.coverage_rate * np.exp(-(d * d) / (2.0 * self.footprint_sigma**2))
        return idx, d

    # -------------------------------------------------------------- stepping
    def step(self) -> np.ndarray:
        """One control step; returns the projected position (3,) [m] the command was computed at."""
        return self.run(1).positions[0]

    def run(self, n_steps: int, metric_every: int = 0, stall_window: int = 200,
            stall_fraction: float = 0.25) -> SurfaceRun:
        """Run ``n_steps`` control steps.

        Args:
            n_steps: number of steps.
            metric_every: evaluate the ergodic metric every this many steps (0: never; each
                evaluation costs ``O(N)``).
            stall_window, stall_fraction: the run is marked ``stalled`` when the agent makes
                no progress over some ``stall_window`` consecutive steps of this run: a path
                below ``stall_fraction * max_speed * dt * stall_window`` or all positions
                within ``sqrt(2) footprint_sigma`` of their mean (:func:`detect_stall`; checked
                for controllers with an ``agent``).
        """
        n = check_int(n_steps, "n_steps", minimum=0)
        me = check_int(metric_every, "metric_every", minimum=0)
        traj = np.zeros((n, 3))
        nrm = np.zeros((n, 3))
        grad = np.zeros((n, 3))
        nm = n // me if me else 0
        met = np.zeros(nm)
        start = self.n_steps
        t0 = time.perf_counter()
        guards = int(self._advance(n, me, traj, nrm, grad, met))
        wall = time.perf_counter() - t0
        self.n_steps = start + n
        self._after_run(guards)
        steps = start + me * np.arange(1, nm + 1) if nm else np.zeros(0, dtype=np.int64)
        run = SurfaceRun(traj, nrm, grad, met, steps, guards, wall)
        agent = getattr(self, "agent", None)
        if agent is not None and n > check_int(stall_window, "stall_window", minimum=1):
            i, ratio = detect_stall(traj, agent.max_speed * agent.dt, stall_window, stall_fraction,
                                    math.sqrt(2.0) * getattr(self, "footprint_sigma", 0.0))
            run.stalled, run.stall_step, run.min_window_path = i >= 0, (start + i if i >= 0 else -1), ratio
        return run

    def _advance(self, n: int, metric_every: int, traj, nrm, grad, met) -> int:
        """``n`` steps filling the record rows; returns the guard activations. Default: one
        :meth:`_step` at a time, the metric after every ``metric_every``-th."""
        guards = 0
        for i in range(n):
            guards += self._step(traj[i], nrm[i], grad[i])
            self.n_steps += 1
            if metric_every and (i + 1) % metric_every == 0:
                met[(i + 1) // metric_every - 1] = self.metric()
        return guards

    def _step(self, traj_row, nrm_row, grad_row) -> int:
        """One control step: fill position, normal and command rows; return 1 if guarded."""
        raise NotImplementedError(f"{type(self).__name__} implements neither _step nor _advance")

    def _after_run(self, guards: int) -> None:
        """Hook after a run's steps (outside its wall time)."""
