"""Particle-based receding-horizon MMD ergodic controller on SE(3) (thesis Sec. 5.3.3).

State sequence ``X_{t+h} in SE(3)`` (Eq. 5.7), controls are body twists
``u = (v, omega)`` (Eq. 5.8-5.9) integrated by the exp map (Eq. 5.10)::

    X_{h+1} = X_h Exp(u_h^ dt),   h = 0..H_p-1.

The controls minimise (Eq. 5.11-5.12, normalisation as in the thesis)::

    J(U) = w_self/H^2  sum_{h,k=1..H} k(X_h, X_k)                 (self-repulsion)
         - 2/(H M)     sum_{h, j}     k(X_h, q_j)                 (target attraction)
         + 2 w_mem/(H T) sum_{h, l}   k(X_h, m_l)                 (novelty w.r.t. memory)
         + w_ctrl sum_h |u_h|^2                                   (control penalty)

with the SE(3) product heat kernel ``k`` (:class:`heatfields.lie.SE3HeatKernel`), the
target particles ``q_j`` (``M`` of them) and the last ``T <= T_m`` executed poses ``m_l`` kept
in a ring buffer (:class:`CoverageMemory`). The term ``rho = 1/(T M) sum k(m_l, q_j)``
(the "coverage" of Eq. 5.12) does not depend on ``U``; it is returned with each plan and used
to gate the diffusion modulator (Eq. 5.4).

The gradient is analytic: kernel gradients with respect to body twists of each ``X_h`` are
pulled back through the integrator with the adjoint recursion
``lambda_h = g_h + Ad_{E_h^-1}^T lambda_{h+1}`` (``E_h = Exp(u_h dt)``) and
``dJ/du_h = dt J_r(u_h dt)^T lambda_{h+1} + 2 w_ctrl u_h`` (``J_r`` the SE(3) right Jacobian).
The optimisation is warm-started from the previous plan shifted by one step and solved by a
compiled projected L-BFGS with Armijo backtracking under the speed limits
``|v_h| <= v_max``, ``|omega_h| <= w_max`` (``max_iter`` iterations per planning step). A compiled kernel computes ``J`` and its
gradient; :meth:`MMDErgodicController.objective_reference` is the plain numpy twin.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .._validation import check_int, check_nonnegative, check_positive
from ..errors import InputError
from ..lie import SE3HeatKernel, as_poses, as_vectors, se3_adjoint, se3_exp, se3_inverse, se3_right_jacobian
from . import _kernels as nb

__all__ = ["ControllerConfig", "CoverageMemory", "Plan", "MMDErgodicController", "integrate_twists", "DOF_NAMES"]

#: Names of the six twist components, in order (v, omega).
DOF_NAMES = ("vx", "vy", "vz", "wx", "wy", "wz")


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of :class:`MMDErgodicController`.

    Attributes:
        horizon: planning horizon ``H_p`` (number of controls, >= 1).
        dt: integration step ``Delta t`` [s] (Eq. 5.10).
        w_ctrl: control penalty weight ``w_ctrl`` (Eq. 5.11) [1/(m/s)^2, 1/(rad/s)^2].
        w_self: weight of the self-repulsion term (1 in Eq. 5.12).
        w_memory: weight of the memory novelty term (1 in Eq. 5.12).
        memory_length: ring-buffer length ``T_m`` of the coverage memory.
        max_iter: projected L-BFGS iterations per planning step.
        v_max: speed limit ``|v_h| <= v_max`` on each planned linear velocity [m/s].
        w_max: limit ``|omega_h| <= w_max`` on each planned angular velocity [rad/s].
        dof_mask: which of (vx, vy, vz, wx, wy, wz) are optimised (others fixed at 0); a planar
            task uses ``(True, True, False, False, False, False)``.
        normalization: ``"thesis"``: the term weights of Eq. 5.12 (``1/H^2``, ``2/(H M)``,
            ``2/(H T)``); ``"union"``: the squared MMD of the union ``X u M`` (uniform weights
            ``1/(H + T)``) against ``Q``, i.e. ``1/n^2``, ``2/(n M)``, ``2/n^2`` with ``n = H + T``,
            whose self-repulsion is much weaker relative to the attraction.
        memory_weighting: ``"uniform"`` (Eq. 5.12): every stored pose repels the plan equally;
            ``"target"``: stored pose ``m_l`` is weighted by ``min(1, p_Q(m_l) / z(Q))``, the
            kernelised target density at it relative to the target's self-similarity, so that
            only coverage *of the target* repels (as the ``q exp(-coverage)`` source of HEDAC,
            Eq. 2.27). Without it a robot that has covered all of the target it can reach is
            pushed away by its own trail and leaves the target for good (see docs).
        coverage_subsample: particles (evenly strided) used to estimate the coverage ``rho``
            and the target self-similarity ``z(Q)`` (both only gate the modulator).
    """

    horizon: int = 10
    dt: float = 0.1
    w_ctrl: float = 1e-2
    w_self: float = 1.0
    w_memory: float = 1.0
    memory_length: int = 100
    max_iter: int = 15
    v_max: float = 1.0
    w_max: float = 1.0
    dof_mask: tuple = (True, True, True, True, True, True)
    coverage_subsample: int = 64
    normalization: str = "thesis"
    memory_weighting: str = "uniform"

    def validated(self) -> ControllerConfig:
        """Return a copy with checked, normalised values (raises :class:`InputError`)."""
        mask = tuple(bool(m) for m in self.dof_mask)
        if self.normalization not in ("thesis", "union"):
            raise InputError(f"normalization must be 'thesis' or 'union', got {self.normalization!r}")
        if self.memory_weighting not in ("uniform", "target"):
            raise InputError(f"memory_weighting must be 'uniform' or 'target', got {self.memory_weighting!r}")
        if len(mask) != 6 or not any(mask):
            raise InputError(f"dof_mask must have 6 booleans (vx, vy, vz, wx, wy, wz) with at least one True, got {self.dof_mask}")
        return replace(
            self,
            horizon=check_int(self.horizon, "horizon", minimum=1),
            dt=check_positive(self.dt, "dt"),
            w_ctrl=check_nonnegative(self.w_ctrl, "w_ctrl"),
            w_self=check_nonnegative(self.w_self, "w_self"),
            w_memory=check_nonnegative(self.w_memory, "w_memory"),
            memory_length=check_int(self.memory_length, "memory_length", minimum=1),
            max_iter=check_int(self.max_iter, "max_iter", minimum=1),
            v_max=check_positive(self.v_max, "v_max"),
            w_max=check_positive(self.w_max, "w_max"),
            dof_mask=mask,
            coverage_subsample=check_int(self.coverage_subsample, "coverage_subsample", minimum=1),
        )


class CoverageMemory:
    """Ring buffer of the last ``length`` executed poses (the ``M_t`` of Eq. 5.11-5.12)."""

    def __init__(self, length: int):
        self.length = check_int(length, "memory_length", minimum=1)
        self._p = np.zeros((self.length, 3))
        self._R = np.tile(np.eye(3), (self.length, 1, 1))
        self._n = 0
        self._next = 0

    def clear(self) -> None:
        self._n = 0
        self._next = 0

    def push(self, T: Any) -> None:
        """Store pose ``T`` ``(4, 4)`` (overwrites the oldest entry once full)."""
        A = as_poses(T, "T")
        if A.shape != (4, 4):
            raise InputError(f"push expects one (4, 4) pose, got {A.shape}")
        self._p[self._next] = A[:3, 3]
        self._R[self._next] = A[:3, :3]
        self._next = (self._next + 1) % self.length
        self._n = min(self._n + 1, self.length)

    @property
    def count(self) -> int:
        """Number of stored poses (``<= length``)."""
        return self._n

    def poses(self) -> np.ndarray:
        """Stored poses, oldest first, ``(count, 4, 4)``."""
        idx = np.arange(self._n) if self._n < self.length else (np.arange(self.length) + self._next) % self.length
        out = np.zeros((len(idx), 4, 4))
        out[:, :3, :3] = self._R[idx]
        out[:, :3, 3] = self._p[idx]
        out[:, 3, 3] = 1.0
        return out

    def _buffers(self) -> tuple[np.ndarray, np.ndarray, int]:
        # the first `count` slots are always the filled ones
        return self._p, self._R, self._n


@dataclass
class Plan:
    """Result of one planning step.

    Attributes:
        controls: ``(H, 6)`` optimised twists (v, omega); ``controls[0]`` is executed.
        poses: ``(H + 1, 4, 4)`` predicted poses, ``poses[0]`` the current one.
        cost: objective value ``J`` (Eq. 5.11) at the solution.
        coverage: ``rho = 1/(T M) sum k(m_l, q_j)`` (0 with an empty memory), estimated on
            ``coverage_subsample`` particles.
        target_self: estimate of ``z(Q) = 1/M^2 sum k(q_i, q_j)`` (from a subsample).
        n_iter: optimiser iterations used.
    """

    controls: np.ndarray
    poses: np.ndarray
    cost: float
    coverage: float
    target_self: float
    n_iter: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def coverage_ratio(self) -> float:
        """``rho / z(Q)``: about 1 when the memory covers the target as well as it covers itself."""
        return float(self.coverage / self.target_self) if self.target_self > 0 else 0.0


def integrate_twists(X0: Any, U: Any, dt: float) -> np.ndarray:
    """Exp-map integrator (Eq. 5.10): poses ``(H + 1, 4, 4)`` from ``X0`` ``(4, 4)`` and twists ``U`` ``(H, 6)``.

    ``X_{h+1} = X_h Exp(u_h^ dt)`` in the body frame; every pose stays exactly on SE(3) up to
    round-off (the rotation blocks are products of exact exponentials).
    """
    A = as_poses(X0, "X0")
    if A.shape != (4, 4):
        raise InputError(f"X0 must be one (4, 4) pose, got {A.shape}")
    Uc = as_vectors(U, 6, "U")
    if Uc.ndim != 2 or Uc.shape[0] < 1:
        raise InputError(f"U must have shape (H, 6) with H >= 1, got {Uc.shape}")
    dt = check_positive(dt, "dt")
    E = se3_exp(Uc * dt)
    out = np.empty((len(Uc) + 1, 4, 4))
    out[0] = A
    for h in range(len(Uc)):
        out[h + 1] = out[h] @ E[h]
    return out


def _as_particles(particles: Any) -> np.ndarray:
    Q = as_poses(particles, "particles")
    if Q.ndim != 3 or Q.shape[0] == 0:
        raise InputError(f"particles must be a non-empty (M, 4, 4) array of poses, got {Q.shape}")
    return Q


class MMDErgodicController:
    """Receding-horizon MMD ergodic controller on SE(3) (Eq. 5.7-5.12); see the module docstring.

    Args:
        kernel: the SE(3) product heat kernel (thesis: ``tau = 0.01``).
        config: :class:`ControllerConfig`.

    The object holds the coverage memory (:attr:`memory`) and the warm start; call
    :meth:`reset` between episodes.
    """

    def __init__(self, kernel: SE3HeatKernel, config: ControllerConfig | None = None):
        if not isinstance(kernel, SE3HeatKernel):
            raise InputError(f"kernel must be a heatfields.lie.SE3HeatKernel, got {type(kernel).__name__}")
        self.kernel = kernel
        self.config = (config or ControllerConfig()).validated()
        self.memory = CoverageMemory(self.config.memory_length)
        mask = np.array(self.config.dof_mask)
        self._active = np.flatnonzero(mask)
        self._use_rot = bool(mask[3:].any())
        self._b = nb.so3_table(kernel.so3)
        self._inv4tau = 1.0 / (4.0 * kernel.tau)
        self._active = self._active.astype(np.int64)
        self._union = self.config.normalization == "union"
        self._warm: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the coverage memory and the warm start."""
        self.memory.clear()
        self._warm = None

    # ------------------------------------------------------------------ objective
    def _prepare(self, X0: np.ndarray, Q: np.ndarray, memory_poses: np.ndarray | None):
        Qp = np.ascontiguousarray(Q[:, :3, 3])
        QR = np.ascontiguousarray(Q[:, :3, :3])
        if memory_poses is None:
            Mp, MR, n_mem = self.memory._buffers()
        else:
            Mp = np.ascontiguousarray(memory_poses[:, :3, 3])
            MR = np.ascontiguousarray(memory_poses[:, :3, :3])
            n_mem = len(memory_poses)
            if n_mem == 0:
                Mp, MR = np.zeros((1, 3)), np.tile(np.eye(3), (1, 1, 1))
        if self._use_rot:
            qw = np.ones(len(Qp))
            mw = np.ones(len(Mp))
        else:
            # rotations are frozen at R0: the rotational factor is a constant weight per point
            R0 = X0[:3, :3]
            qw = self._so3_const(R0, QR)
            mw = self._so3_const(R0, MR[: max(n_mem, 1)]) if n_mem else np.ones(len(Mp))
            if n_mem:
                mw = np.concatenate([mw, np.ones(len(Mp) - len(mw))])
        if self.config.memory_weighting == "target" and n_mem:
            mw = mw * self._target_weights(Qp, QR, Mp, MR, n_mem)
        return Qp, QR, qw, Mp, MR, mw, n_mem

    def _target_weights(self, Qp, QR, Mp, MR, n_mem) -> np.ndarray:
        """``min(1, p_Q(m_l) / z(Q))`` for the stored poses (ones for the unused slots)."""
        step = max(1, len(Qp) // self.config.coverage_subsample)
        Sp, SR = np.ascontiguousarray(Qp[::step]), np.ascontiguousarray(QR[::step])
        z = nb.kernel_mean(Sp, SR, Sp, SR, np.ones(len(Sp)), self._inv4tau, self._b, True)
        dens = np.ones(len(Mp))
        nb.kernel_row_means(Mp, MR, n_mem, Sp, SR, self._inv4tau, self._b, True, dens)
        w = np.ones(len(Mp))
        w[:n_mem] = np.minimum(1.0, dens[:n_mem] / z) if z > 0 else 0.0
        return w

    def _so3_const(self, R0: np.ndarray, R: np.ndarray) -> np.ndarray:
        c = 0.5 * (np.einsum("ji,nji->n", R0, R) - 1.0)
        if np.all(c >= 1.0 - 1e-15):  # all rotations equal R0 (planar tasks): k = 1
            return np.ones(len(c))
        return np.maximum(self.kernel.so3._value_slope_cos(c)[0], 0.0)

    def _check_U(self, U: Any) -> np.ndarray:
        Uc = as_vectors(U, 6, "U")
        if Uc.shape != (self.config.horizon, 6):
            raise InputError(f"U must have shape ({self.config.horizon}, 6) (horizon, twist), got {Uc.shape}")
        return np.ascontiguousarray(Uc)

    def objective(self, U: Any, X0: Any, particles: Any, memory_poses: Any | None = None) -> tuple[float, np.ndarray]:
        """Objective ``J`` (Eq. 5.11-5.12) and gradient ``dJ/dU`` ``(H, 6)`` (compiled kernel).

        ``memory_poses`` ``(T, 4, 4)`` overrides the controller's own memory when given.
        Components outside ``dof_mask`` get a zero gradient only through :meth:`plan`; here the
        full gradient is returned.
        """
        Uc = self._check_U(U)
        A = as_poses(X0, "X0")
        Q = _as_particles(particles)
        Mem = None if memory_poses is None else as_poses(memory_poses, "memory_poses").reshape(-1, 4, 4)
        args = self._prepare(A, Q, Mem)
        grad = np.zeros_like(Uc)
        J = self._eval(Uc, A, args, grad)
        return J, grad

    def _eval(self, U: np.ndarray, X0: np.ndarray, args, grad: np.ndarray) -> float:
        Qp, QR, qw, Mp, MR, mw, n_mem = args
        c = self.config
        return float(nb.mmd_objective(
            np.ascontiguousarray(X0[:3, 3]), np.ascontiguousarray(X0[:3, :3]), U, c.dt, Qp, QR, qw, Mp, MR, mw,
            n_mem, self._inv4tau, self._b, self._use_rot, c.w_self, c.w_memory, c.w_ctrl, self._union, grad,
        ))

    def objective_reference(self, U: Any, X0: Any, particles: Any, memory_poses: Any | None = None) -> tuple[float, np.ndarray]:
        """Plain numpy twin of :meth:`objective` built from :mod:`heatfields.lie` (slow; for tests/benchmarks)."""
        Uc = self._check_U(U)
        A = as_poses(X0, "X0")
        Q = _as_particles(particles)
        Mem = self.memory.poses() if memory_poses is None else as_poses(memory_poses, "memory_poses").reshape(-1, 4, 4)
        c, k = self.config, self.kernel
        H, M, T = c.horizon, len(Q), len(Mem)
        X = integrate_twists(A, Uc, c.dt)[1:]  # X_1..X_H
        if self._union:
            n = H + T
            a_self, a_tgt, a_mem = c.w_self / n**2, 2.0 / (n * M), 2.0 * c.w_memory / n**2
        else:
            a_self, a_tgt, a_mem = c.w_self / H**2, 2.0 / (H * M), (2.0 * c.w_memory / (H * T) if T else 0.0)
        Kxx = k(X[:, None], X[None, :])
        Kxq = k(X[:, None], Q[None, :])
        J = a_self * Kxx.sum() - a_tgt * Kxq.sum() + c.w_ctrl * np.sum(Uc**2)
        G = 2.0 * a_self * k.grad_twist(X[:, None], X[None, :]).sum(axis=1)
        G -= a_tgt * k.grad_twist(X[:, None], Q[None, :]).sum(axis=1)
        if T:
            wm = np.ones(T)
            if c.memory_weighting == "target":
                step = max(1, M // c.coverage_subsample)
                S = Q[::step]
                z = k(S[:, None], S[None, :]).mean()
                wm = np.minimum(1.0, k(Mem[:, None], S[None, :]).mean(axis=1) / z)
            J += a_mem * (k(X[:, None], Mem[None, :]) * wm).sum()
            G += a_mem * (k.grad_twist(X[:, None], Mem[None, :]) * wm[None, :, None]).sum(axis=1)
        E = se3_exp(Uc * c.dt)
        AdT = np.swapaxes(se3_adjoint(se3_inverse(E)), -1, -2)
        Jr = se3_right_jacobian(Uc * c.dt)
        grad = np.empty_like(Uc)
        lam = G[H - 1].copy()  # lambda at X_H
        for h in range(H - 1, -1, -1):
            grad[h] = c.dt * Jr[h].T @ lam + 2.0 * c.w_ctrl * Uc[h]
            if h >= 1:
                lam = G[h - 1] + AdT[h] @ lam
        return float(J), grad

    # ------------------------------------------------------------------ coverage
    def coverage(self, particles: Any, memory_poses: Any | None = None) -> tuple[float, float]:
        """``(rho, z_hat)``: memory-target similarity (Eq. 5.12 coverage term) and the target
        self-similarity estimated on ``coverage_subsample`` particles."""
        Q = _as_particles(particles)
        Mem = None if memory_poses is None else as_poses(memory_poses, "memory_poses").reshape(-1, 4, 4)
        return self._coverage(Q, self._prepare(np.eye(4) if not len(Q) else Q[0], Q, Mem))

    def _coverage(self, Q: np.ndarray, args) -> tuple[float, float]:
        Qp, QR, _, Mp, MR, _, n_mem = args
        step = max(1, len(Qp) // self.config.coverage_subsample)
        Sp, SR = np.ascontiguousarray(Qp[::step]), np.ascontiguousarray(QR[::step])
        ones = np.ones(len(Sp))
        # both terms compare full poses (rotations included)
        z = nb.kernel_mean(Sp, SR, Sp, SR, ones, self._inv4tau, self._b, True)
        if n_mem == 0:
            return 0.0, float(z)
        rho = nb.kernel_mean(Mp[:n_mem], MR[:n_mem], Sp, SR, ones, self._inv4tau, self._b, True)
        return float(rho), float(z)

    # ------------------------------------------------------------------ planning
    def plan(self, X0: Any, particles: Any, *, warm_start: bool = True) -> Plan:
        """Optimise the controls for the current pose ``X0`` ``(4, 4)`` and target ``particles`` ``(M, 4, 4)``.

        Uses the controller's memory (push executed poses with :meth:`observe`). Returns a
        :class:`Plan`; execute ``plan.controls[0]`` for ``dt``.
        """
        A = as_poses(X0, "X0")
        if A.shape != (4, 4):
            raise InputError(f"X0 must be one (4, 4) pose, got {A.shape}")
        Q = _as_particles(particles)
        args = self._prepare(A, Q, None)
        c = self.config
        H, act = c.horizon, self._active
        U0 = np.zeros((H, 6))
        if warm_start and self._warm is not None:
            U0[:-1] = self._warm[1:]
            U0[-1] = self._warm[-1]
        Qp, QR, qw, Mp, MR, mw, n_mem = args
        U = np.zeros((H, 6))
        J, n_iter, n_eval = nb.plan_lbfgs(
            np.ascontiguousarray(A[:3, 3]), np.ascontiguousarray(A[:3, :3]), U0, act, c.v_max, c.w_max, c.dt,
            Qp, QR, qw, Mp, MR, mw, n_mem, self._inv4tau, self._b, self._use_rot, c.w_self, c.w_memory, c.w_ctrl,
            self._union, c.max_iter, U,
        )
        self._warm = U.copy()
        poses = integrate_twists(A, U, c.dt)
        rho, z = self._coverage(Q, args)
        return Plan(controls=U, poses=poses, cost=float(J), coverage=rho, target_self=z, n_iter=int(n_iter),
                    extra={"evaluations": int(n_eval)})

    def observe(self, T: Any) -> None:
        """Record an executed pose ``T`` ``(4, 4)`` in the coverage memory."""
        self.memory.push(T)
