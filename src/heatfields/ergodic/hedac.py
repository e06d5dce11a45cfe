"""HEDAC: heat-equation-driven area coverage on 2D / 3D grids (thesis Sec. 2.4.2 and 3.2.1).

The source term combines the target and the coverage so far (Eq. 2.27)::

    mu(x, t) = q(x) exp(-p_s(x, t))

with ``q`` the target density. ``p_s`` is built from the accumulated footprint coverage ``c``
(:class:`~heatfields.ergodic.coverage.GridCoverage`) in one of two documented ways:

- ``coverage_mode="average"`` (default, Eq. 2.20): the time-averaged coverage as a density
  relative to the uniform one, ``p_s = gain * c / mean(c)`` (mean 1 over the domain, so the
  source does not depend on the domain's size, the number of steps or the footprint scale);
  recomputed on the whole grid every step.
- ``coverage_mode="raw"`` (the point-cloud form of Eq. 4.21): ``p_s = c``, the raw accumulated
  footprints with peak ``gain`` each; updated only on the cells a footprint touches.

The potential ``u`` is either

- stationary: the screened Poisson solution ``alpha Delta u - u + mu = 0`` (Eq. 2.28, zero
  Neumann, solved directly), globally smooth; or
- non-stationary: ``n_k`` explicit steps of ``du/dtau = alpha Delta u - u + mu`` (Eq. 3.1-3.3)
  per control step, continuing from the previous field, so the field keeps local detail
  (``n_k -> infinity`` recovers the stationary field).

Agents follow the gradient ``grad u`` (Eq. 2.30), evaluated by bilinear / trilinear
interpolation of finite-difference gradients. :class:`HEDACAgents` moves point agents with
constant speed along the gradient direction and keeps them in the domain by clamping.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import as_rng, check_int, check_positive
from ..diffusion.grid import ExplicitDiffusion, ScreenedPoisson
from ..errors import InputError
from ..geometry.grid import Grid
from .coverage import GridCoverage
from .metrics import normalized_ergodicity

__all__ = ["HEDAC", "HEDACAgents", "check_target"]


def check_target(grid: Grid, target, name: str = "target") -> np.ndarray:
    """Validate a target on ``grid`` and return it as a density with unit integral.

    Raises :class:`~heatfields.InputError` for NaN / inf, negative mass, a wrong shape, or a
    target with zero total mass.
    """
    if not isinstance(grid, Grid):
        raise InputError(f"grid must be a heatfields Grid, got {type(grid).__name__}")
    q = np.array(grid.check_field(target, name), dtype=np.float64)
    if np.any(q < 0):
        raise InputError(
            f"{name} has {int(np.count_nonzero(q < 0))} negative cell(s) (min {q.min():.3g}); "
            "a target distribution must be non-negative: clip or shift it first"
        )
    total = q.sum() * grid.cell_volume
    if total <= 0:
        raise InputError(f"{name} is zero everywhere; give a target with positive mass somewhere")
    return q / total


class HEDAC:
    """HEDAC potential field with coverage and source (Eq. 2.27, 2.28, 3.1-3.3).

    Args:
        grid: the exploration domain.
        target: ``grid.shape`` non-negative target (any scale; normalised to a density).
        stationary: solve Eq. 2.28 directly (True) or take ``n_k`` explicit steps of Eq. 3.1.
        alpha: diffusion coefficient [m^2] (``k`` of Eq. 2.28 when stationary); default
            ``(3 dx)^2``, i.e. a smoothing length of about three cells.
        n_k: explicit steps per control step (non-stationary only), >= 1.
        dt: explicit step; default the largest stable one (Eq. 3.3 with the ``-u`` term).
        footprint_sigma: coverage footprint standard deviation [m]; default ``dx``.
        coverage_gain: scale of ``p_s`` inside ``exp(-p_s)`` (see the module docstring), > 0.
        coverage_mode: ``"average"`` (default) or ``"raw"`` (module docstring).
        backend: explicit-stepper backend (``"auto"``, ``"numba"``, ``"numpy"``); the stationary
            solver always uses :class:`~heatfields.diffusion.grid.ScreenedPoisson` ``"auto"``.

    Attributes:
        field: ``grid.shape`` potential ``u`` (updated in place).
        source: ``grid.shape`` source ``mu``.
        target: ``grid.shape`` target density (unit integral).
        coverage: the :class:`GridCoverage`.
    """

    def __init__(
        self,
        grid: Grid,
        target,
        *,
        stationary: bool = False,
        alpha: float | None = None,
        n_k: int = 1,
        dt: float | None = None,
        footprint_sigma: float | None = None,
        coverage_gain: float = 1.0,
        coverage_mode: str = "average",
        backend: str = "auto",
    ):
        self.grid = grid
        self.target = check_target(grid, target)
        self.stationary = bool(stationary)
        self.alpha = check_positive((3 * grid.dx) ** 2 if alpha is None else alpha, "alpha")
        self.n_k = check_int(n_k, "n_k", minimum=1)
        if coverage_mode not in ("average", "raw"):
            raise InputError(f"coverage_mode must be 'average' or 'raw', got {coverage_mode!r}")
        self.coverage_mode = coverage_mode
        self.coverage_gain = check_positive(coverage_gain, "coverage_gain")
        # raw mode: the footprint peak is the gain; average mode: the gain scales c / mean(c)
        self.coverage = GridCoverage(grid, sigma=footprint_sigma, gain=coverage_gain if coverage_mode == "raw" else 1.0)
        self.source = self.target.copy()
        self.field = np.zeros(grid.shape)
        self._tmp = np.empty(grid.shape)
        self._solver: Any = None  # ScreenedPoisson (stationary) or None
        self._stepper: Any = None  # ExplicitDiffusion (non-stationary) or None
        if self.stationary:
            self._solver = ScreenedPoisson(grid, self.alpha, decay=1.0)
        else:
            self._stepper = ExplicitDiffusion(grid, self.alpha, dt=dt, decay=1.0, backend=backend)

    @property
    def dt(self) -> float | None:
        """Explicit diffusion step (None when stationary)."""
        return None if self._stepper is None else self._stepper.dt

    def reset(self) -> None:
        """Forget the coverage and the field."""
        self.coverage.reset()
        self.source[...] = self.target
        self.field[...] = 0.0

    def deposit(self, points, weights=None) -> None:
        """Add agent footprints at ``points`` ``(N, d)`` [m] and refresh the source (Eq. 2.27)."""
        if self.coverage_mode == "raw":
            self.coverage.deposit(points, weights, target=self.target, source=self.source)
        else:
            self.coverage.deposit(points, weights)
            total = self.coverage.raw.sum()
            if total > 0:
                scale = self.coverage_gain * self.grid.n_cells / total  # gain / mean(c)
                # numpy's SIMD exp is ~4x faster here than a compiled scalar loop
                np.multiply(self.coverage.raw, -scale, out=self._tmp)
                np.exp(self._tmp, out=self._tmp)
                np.multiply(self.target, self._tmp, out=self.source)

    def update_field(self) -> np.ndarray:
        """Advance the potential: ``n_k`` explicit steps, or one stationary solve. Returns it."""
        if self.stationary:
            self._solver.solve(self.source, out=self.field)
        else:
            self._stepper.advance(self.field, self.source, self.n_k)
        return self.field

    def step(self, points, weights=None) -> np.ndarray:
        """One control step of the field: :meth:`deposit` then :meth:`update_field`."""
        self.deposit(points, weights)
        return self.update_field()

    def value(self, points) -> np.ndarray:
        """Potential at ``points`` ``(..., d)`` (clamped to the domain)."""
        return self.grid.interpolate(self.field, points, check=False)

    def gradient(self, points) -> np.ndarray:
        """Gradient of the potential at ``points`` ``(..., d)`` -> ``(..., d)``."""
        return self.grid.interpolate_gradient(self.field, points, check=False)

    def ergodicity(self) -> float:
        """Normalised ergodicity (Eq. 3.14) of the coverage so far against the target."""
        return normalized_ergodicity(self.target, self.coverage.raw)


class HEDACAgents:
    """Point agents driven by a :class:`HEDAC` field with constant speed (Eq. 2.30).

    Each :meth:`step` deposits the agents' footprints, updates the field, and moves each agent
    by ``speed`` [m per step] along ``grad u / |grad u|`` (agents on a flat field stay put).
    Positions are clamped to the domain, so an agent can never leave it.

    Args:
        hedac: the field.
        positions: ``(N, d)`` initial positions [m] (clamped to the domain).
        speed: distance per step [m]; default ``grid.dx``.
    """

    def __init__(self, hedac: HEDAC, positions, speed: float | None = None):
        if not isinstance(hedac, HEDAC):
            raise InputError(f"hedac must be a HEDAC field, got {type(hedac).__name__}")
        self.hedac = hedac
        g = hedac.grid
        self.positions = g.agent_positions(positions)
        self.speed = check_positive(g.dx if speed is None else speed, "speed")
        self.n_steps = 0

    @classmethod
    def random(cls, hedac: HEDAC, n_agents: int, rng=None, speed: float | None = None) -> HEDACAgents:
        """``n_agents`` agents uniformly at random in the domain."""
        rng = as_rng(rng)
        n = check_int(n_agents, "n_agents", minimum=1)
        g = hedac.grid
        return cls(hedac, g.origin + rng.random((n, g.dim)) * g.extent, speed=speed)

    def step(self) -> np.ndarray:
        """One control step; returns the new ``(N, d)`` positions."""
        h = self.hedac
        h.step(self.positions)
        grad = h.gradient(self.positions)
        norm = np.linalg.norm(grad, axis=1, keepdims=True)
        move = np.where(norm > 0, grad / np.where(norm > 0, norm, 1.0), 0.0)
        self.positions += self.speed * move
        np.clip(self.positions, h.grid.origin, h.grid.upper, out=self.positions)
        self.n_steps += 1
        return self.positions

    def run(self, n_steps: int, record_every: int = 0) -> dict:
        """Run ``n_steps`` steps; returns ``{"trajectory": (T+1, N, d), "ergodicity": (R,), "steps": (R,)}``."""
        n_steps = check_int(n_steps, "n_steps", minimum=0)
        traj = np.empty((n_steps + 1,) + self.positions.shape)
        traj[0] = self.positions
        metric, steps = [], []
        for t in range(n_steps):
            traj[t + 1] = self.step()
            if record_every and (t + 1) % record_every == 0:
                metric.append(self.hedac.ergodicity())
                steps.append(t + 1)
        return {"trajectory": traj, "ergodicity": np.asarray(metric), "steps": np.asarray(steps, dtype=int)}
