"""Adaptive ergodic imitation (thesis Ch. 5, Fig. 5.1): retrieval -> phase lag -> diffusion
modulator -> anisotropically diffused target particles -> receding-horizon MMD control.

Each control step (:meth:`AdaptiveErgodicImitation.step`):

1. the current pose is pushed into the coverage memory (ring buffer of length ``T_m``);
2. the retrieval policy returns ``N`` action chunks for the current observation, and the
   phase of the nearest one is the estimated phase ``s_hat`` (Eq. 5.2);
3. the phase estimator updates the target phase and the stagnation counter ``c``;
4. the diffusion modulator integrates ``d theta/dt = f(c, rho)`` (Eq. 5.4) with the coverage
   ratio of the previous plan;
5. :class:`~heatfields.imitation.target.AnisotropicDiffusion` turns the chunks into ``M``
   target particles (Eq. 5.3, 5.5, 5.6);
6. :class:`~heatfields.imitation.controller.MMDErgodicController` plans ``H_p`` twists
   (Eq. 5.7-5.12); the first is the command.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .._validation import as_rng, check_int, check_nonnegative
from ..errors import InputError
from ..lie import SE3HeatKernel, as_poses
from .controller import ControllerConfig, MMDErgodicController, Plan
from .dataset import DemonstrationSet, Retrieval, RetrievalPolicy
from .phase import DiffusionModulator, PhaseEstimator, PhaseState
from .target import AnisotropicDiffusion, DiffusionConfig, TargetParticles

__all__ = ["ImitationConfig", "ImitationStep", "AdaptiveErgodicImitation"]


@dataclass(frozen=True)
class ImitationConfig:
    """Imitation-side parameters of :class:`AdaptiveErgodicImitation`.

    Attributes:
        n_neighbors: ``N`` retrieved chunks per step.
        chunk_horizon: chunk length ``T_i`` (poses after the retrieved one).
        unique_demos: at most one chunk per demonstration.
        phase_tolerance: lag threshold ``eps`` of Eq. 5.2 (normalised phase).
        phase_rate: target-phase advance per step (default ``1 / (mean T_demo - 1)``).
        k_up, k_down, c_sat, rho_on: modulator ``f`` parameters (see :mod:`.phase`).
        fixed_theta: hold ``theta`` at this value (ablations); ``None`` = adaptive.
    """

    n_neighbors: int = 5
    chunk_horizon: int = 30
    unique_demos: bool = False
    phase_tolerance: float = 0.05
    phase_rate: float | None = None
    k_up: float = 1.0
    k_down: float = 2.0
    c_sat: float = 10.0
    rho_on: float = 0.5
    fixed_theta: float | None = None

    def validated(self) -> ImitationConfig:
        ft = self.fixed_theta
        if ft is not None and (not np.isfinite(ft) or ft < 0 or ft > 1):
            raise InputError(f"fixed_theta must lie in [0, 1] or be None, got {ft!r}")
        return replace(
            self,
            n_neighbors=check_int(self.n_neighbors, "n_neighbors", minimum=1),
            chunk_horizon=check_int(self.chunk_horizon, "chunk_horizon", minimum=1),
            phase_tolerance=check_nonnegative(self.phase_tolerance, "phase_tolerance"),
            phase_rate=None if self.phase_rate is None else check_nonnegative(self.phase_rate, "phase_rate"),
        )


@dataclass
class ImitationStep:
    """What one step of :class:`AdaptiveErgodicImitation` computed.

    Attributes:
        command: ``(6,)`` twist (v, omega) to execute for ``dt``.
        plan: the controller's :class:`~heatfields.imitation.controller.Plan`.
        target: the :class:`~heatfields.imitation.target.TargetParticles`.
        retrieval: the retrieved chunks.
        phase: the :class:`~heatfields.imitation.phase.PhaseState`.
        theta: diffusion modulator used for the target.
    """

    command: np.ndarray
    plan: Plan
    target: TargetParticles
    retrieval: Retrieval
    phase: PhaseState
    theta: float


class AdaptiveErgodicImitation:
    """The full pipeline of Fig. 5.1 (see the module docstring).

    Args:
        dataset: demonstrations.
        kernel: SE(3) product heat kernel (shared by the score and the controller).
        controller: :class:`ControllerConfig`.
        diffusion: :class:`DiffusionConfig`.
        config: :class:`ImitationConfig`.
        observe: maps the current pose ``(4, 4)`` to the observation used for retrieval
            (default: its position, matching the dataset's default observations).
    """

    def __init__(self, dataset: DemonstrationSet, kernel: SE3HeatKernel, *, controller: ControllerConfig | None = None,
                 diffusion: DiffusionConfig | None = None, config: ImitationConfig | None = None,
                 observe: Callable[[np.ndarray], np.ndarray] | None = None):
        if not isinstance(dataset, DemonstrationSet):
            raise InputError(f"dataset must be a DemonstrationSet, got {type(dataset).__name__}")
        self.dataset = dataset
        self.kernel = kernel
        self.config = (config or ImitationConfig()).validated()
        self.controller = MMDErgodicController(kernel, controller)
        self.diffusion = AnisotropicDiffusion(kernel, diffusion)
        self.policy = RetrievalPolicy(dataset, self.config.n_neighbors, self.config.chunk_horizon,
                                      unique_demos=self.config.unique_demos)
        rate = self.config.phase_rate
        if rate is None:
            rate = 1.0 / max(float(np.mean(dataset.lengths)) - 1.0, 1.0)
        self.phase = PhaseEstimator(rate, self.config.phase_tolerance)
        c = self.config
        self.modulator = DiffusionModulator(c.k_up, c.k_down, c.c_sat, c.rho_on)
        self.observe = observe or (lambda T: T[:3, 3])
        self._rho_ratio = 0.0

    @property
    def dt(self) -> float:
        return self.controller.config.dt

    def reset(self) -> None:
        """Start a new episode: empty memory, ``theta = 0``, target phase 0."""
        self.controller.reset()
        self.phase.reset()
        self.modulator.reset()
        self._rho_ratio = 0.0

    def step(self, X: Any, rng: Any = None, observation: Any | None = None) -> ImitationStep:
        """One control step from the current pose ``X`` ``(4, 4)``; returns an :class:`ImitationStep`."""
        A = as_poses(X, "X")
        if A.shape != (4, 4):
            raise InputError(f"X must be one (4, 4) pose, got {A.shape}")
        gen = as_rng(rng)
        self.controller.observe(A)
        obs = self.observe(A) if observation is None else observation
        retrieval = self.policy(obs)
        phase = self.phase.update(float(retrieval.phase[0]))
        if self.config.fixed_theta is not None:
            theta = float(self.config.fixed_theta)
        else:
            theta = self.modulator.update(phase.counter, self._rho_ratio, self.dt)
        target = self.diffusion.generate(retrieval.chunks, theta, gen)
        plan = self.controller.plan(A, target.poses)
        self._rho_ratio = plan.coverage_ratio
        return ImitationStep(command=plan.controls[0].copy(), plan=plan, target=target, retrieval=retrieval,
                             phase=phase, theta=theta)

    def act(self, X: Any, rng: Any = None) -> np.ndarray:
        """Command twist ``(6,)`` for pose ``X`` (the policy interface used by the environments)."""
        return self.step(X, rng).command
