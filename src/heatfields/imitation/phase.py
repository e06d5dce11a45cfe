"""Phase-lag estimation with a stagnation counter (Eq. 5.2) and the diffusion modulator (Eq. 5.4).

Phase lag (Eq. 5.2): ``e_p(t) = s*(t) - s_hat(t)``, with ``s_hat`` the (normalised) time index
of the retrieved observation and ``s*`` an adaptive target phase:

* progressing (``e_p <= eps``): the target phase advances, ``s* <- max(s*, s_hat) + rate``,
  and the stagnation counter resets, ``c = 0``;
* stagnating (``e_p > eps``, the robot lags behind the expert context): ``s*`` stops and
  ``c <- c + 1``.

The thesis tests ``|e| <= eps``; being *ahead* of the target phase (``e < -eps``) is not a lag,
so here it counts as progress and re-synchronises ``s*`` with ``s_hat`` (otherwise a robot
that moves faster than the demonstration would be declared stuck).

Diffusion modulator (Eq. 5.4), ``theta in [0, 1]``, ``theta(0) = 0``, ``d theta / dt = f(c, rho)``.
The thesis leaves ``f`` open; this module uses::

    f(c, rho) = k_up * min(1, c / c_sat) * g(rho) * (1 - theta)  -  k_down * [c == 0] * theta
    g(rho)    = clip(rho_ratio / rho_on, 0, 1),   rho_ratio = rho / z(Q)

integrated with explicit Euler and clipped to [0, 1]. Why this ``f``:

* it is zero at ``c = 0`` growth-wise, so tracking never triggers exploration, and it grows
  monotonically with the time spent stuck (``min(1, c / c_sat)`` ramps up over ``c_sat``
  steps instead of jumping on one noisy lag measurement);
* the coverage gate ``g`` implements "do not expand the target unless it is already well
  covered by the history" (Sec. 5.3.3): ``rho`` is the memory-target similarity of Eq. 5.12,
  normalised by the target's self-similarity ``z(Q)`` so that ``rho_ratio ~ 1`` means the
  memory covers the target as densely as the target covers itself; while the current target
  is still uncovered the controller keeps exploring it before it is widened. (The thesis text
  also says theta grows when "coverage is low"; we follow the definition of rho given with
  Eq. 5.12, where high rho means already covered.);
* the logistic factor ``(1 - theta)`` keeps theta in [0, 1] without hard saturation and
  slows growth near full exploration; the decay ``-k_down theta`` returns to tracking at an
  exponential rate once progress resumes (``c = 0``), which gives the continuous
  tracking <-> exploration spectrum of Fig. 5.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import check_nonnegative, check_positive
from ..errors import InputError

__all__ = ["PhaseState", "PhaseEstimator", "DiffusionModulator"]


@dataclass
class PhaseState:
    """Output of :meth:`PhaseEstimator.update`: ``s_hat``, ``s_target``, ``lag`` (= e_p),
    ``stagnating`` and the counter ``c``."""

    s_hat: float
    s_target: float
    lag: float
    stagnating: bool
    counter: int


class PhaseEstimator:
    """Adaptive target phase and stagnation counter (Eq. 5.2).

    Args:
        rate: target-phase advance per step while progressing (normalised phase units, e.g.
            ``1 / (T_demo - 1)`` when the demonstration is sampled at the control rate).
        tolerance: lag threshold ``eps`` (normalised phase units).
    """

    def __init__(self, rate: float, tolerance: float):
        self.rate = check_nonnegative(rate, "rate")
        self.tolerance = check_nonnegative(tolerance, "tolerance")
        self.reset()

    def reset(self, s0: float = 0.0) -> None:
        self.s_target = float(s0)
        self.counter = 0

    def update(self, s_hat: float) -> PhaseState:
        """Advance one step with the measured phase ``s_hat`` in [0, 1]."""
        s = float(s_hat)
        if not np.isfinite(s):
            raise InputError(f"s_hat must be finite, got {s_hat!r}")
        lag = self.s_target - s
        if lag <= self.tolerance:
            self.s_target = min(1.0, max(self.s_target, s) + self.rate)
            self.counter = 0
            stagnating = False
        else:
            self.counter += 1
            stagnating = True
        return PhaseState(s_hat=s, s_target=self.s_target, lag=lag, stagnating=stagnating, counter=self.counter)


class DiffusionModulator:
    """Diffusion modulator ``theta`` (Eq. 5.4) with the ``f`` documented in the module docstring.

    Args:
        k_up: growth rate [1/s] at full stagnation and coverage.
        k_down: decay rate [1/s] while progressing.
        c_sat: stagnation steps for the growth ramp to saturate.
        rho_on: coverage ratio ``rho / z(Q)`` at which the gate is fully open (0 disables the gate).
    """

    def __init__(self, k_up: float = 1.0, k_down: float = 2.0, c_sat: float = 10.0, rho_on: float = 0.5):
        self.k_up = check_nonnegative(k_up, "k_up")
        self.k_down = check_nonnegative(k_down, "k_down")
        self.c_sat = check_positive(c_sat, "c_sat")
        self.rho_on = check_nonnegative(rho_on, "rho_on")
        self.theta = 0.0

    def reset(self) -> None:
        self.theta = 0.0

    def rate(self, counter: int, rho_ratio: float) -> float:
        """``f(c, rho)`` at the current ``theta``."""
        ramp = min(1.0, max(counter, 0) / self.c_sat)
        gate = 1.0 if self.rho_on == 0 else float(np.clip(rho_ratio / self.rho_on, 0.0, 1.0))
        grow = self.k_up * ramp * gate * (1.0 - self.theta)
        decay = self.k_down * self.theta if counter == 0 else 0.0
        return grow - decay

    def update(self, counter: int, rho_ratio: float, dt: float) -> float:
        """Integrate one explicit Euler step of length ``dt`` [s]; returns the new ``theta``."""
        dt = check_positive(dt, "dt")
        r = float(rho_ratio)
        if not np.isfinite(r):
            raise InputError(f"rho_ratio must be finite, got {rho_ratio!r}")
        self.theta = float(np.clip(self.theta + dt * self.rate(int(counter), r), 0.0, 1.0))
        return self.theta
