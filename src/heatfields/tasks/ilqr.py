"""Batch iLQR with costs from orientation fields and a geodesic-shooting warm start (thesis
Sec. 6.3.3, Fig. 6.4C).

The robot is a velocity-controlled point, ``x_{t+1} = x_t + dt u_t`` (``t = 0 .. T-1``), and
the cost of a trajectory is::

    J = sum_{t=0}^{T-1} w_u |u_t|^2
      + sum_{t=1}^{T}  [ w_d (d(x_t) - d_cmd)^2 + w_o sum_k max(0, m_k - d_k(x_t))^2 ]
      + w_p (s* - s(x_T))^2 + w_ps sum_{t=1}^{T} (s* - s(x_t))^2

with ``d`` the surface distance, ``s`` the geodesic progress (both the kernel-smoothed,
differentiable versions of :class:`~heatfields.tasks.smooth.SmoothedSurface`, whose gradients
are local z and local x of the field near the surface), ``s*`` the target progress and
obstacle primitives ``k`` (signed distance ``d_k``, margin ``m_k``) as extra cost sources.

The solver is Gauss-Newton iLQR (Hessians ``2 J_r^T J_r`` of the residuals), vectorised over
``B`` independent starts. Each iteration runs the backward Riccati pass, then a line search
over step sizes ``alpha = 1, 1/2, ...`` accepting, per start, the largest ``alpha`` that lowers
the cost (so costs never increase); a start whose line search fails raises its Levenberg
regularisation and, once that is exhausted, stops as *stalled*. A start has *converged*
when the RMS change of its controls proposed by the full Newton step (``alpha = 1``) falls
below ``tol_u`` [m/s] (the thesis' criterion, the norm of the change in the control commands,
Fig. 6.4C v; the full step, so that a short line-search step is not mistaken for
convergence) or its relative cost decrease in an accepted iteration below ``tol_cost``.

Warm start (:func:`follow_warm_start`): geodesic shooting, following the local x-axes of the
workspace field (Walk on Spheres frames) at a constant speed with a distance servo along
local z until the target progress is reached.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validation import as_finite_array, as_rng, check_int, check_nonnegative, check_positive
from ..errors import InputError
from .smooth import SmoothedSurface

__all__ = ["FieldCost", "IlqrResult", "batch_ilqr", "follow_warm_start"]


@dataclass
class FieldCost:
    """Weights and targets of the iLQR cost (module doc).

    Attributes:
        d_cmd: commanded surface distance [m].
        target: target progress ``s*`` in [0, 1].
        w_d: distance weight [1/m^2]; w_p: terminal progress weight; w_ps: running progress
            weight; w_u: control weight [s^2/m^2]; w_o: obstacle weight [1/m^2].
        obstacles: primitives (:mod:`heatfields.geometry.primitives`) to keep ``margin`` away from.
        margin: clearance [m] from each obstacle surface (scalar or one per obstacle).
    """

    d_cmd: float = 0.01
    target: float = 0.9
    w_d: float = 1e4
    w_p: float = 1e3
    w_ps: float = 0.0
    w_u: float = 10.0
    w_o: float = 1e5
    obstacles: list = field(default_factory=list)
    margin: float | list = 0.01

    def __post_init__(self):
        check_nonnegative(self.d_cmd, "d_cmd")
        if not 0.0 <= self.target <= 1.0:
            raise InputError(f"target progress must be in [0, 1], got {self.target}")
        for name in ("w_d", "w_p", "w_ps", "w_o"):
            check_nonnegative(getattr(self, name), name)
        check_positive(self.w_u, "w_u")
        m = np.broadcast_to(np.asarray(self.margin, dtype=np.float64), (len(self.obstacles),))
        if np.any(m < 0):
            raise InputError(f"obstacle margins must be >= 0, got {self.margin}")
        self._margins = m.copy()

    def residuals(self, surf: SmoothedSurface, X: np.ndarray, terminal: np.ndarray):
        """Residuals ``r (M, R)`` and Jacobians ``(M, R, 3)`` at states ``X (M, 3)``
        (``terminal (M,)`` bool marks ``x_T``), so that the state cost is ``|r|^2``."""
        d, gd, s, gs = surf(X)
        rs, Js = [np.sqrt(self.w_d) * (d - self.d_cmd)], [np.sqrt(self.w_d) * gd]
        wp = np.where(terminal, self.w_p, 0.0) + self.w_ps
        rs.append(np.sqrt(wp) * (self.target - s))
        Js.append(-np.sqrt(wp)[:, None] * gs)
        for prim, m in zip(self.obstacles, self._margins):
            sd = prim.signed_distance(X)
            act = sd < m
            rs.append(np.sqrt(self.w_o) * np.where(act, m - sd, 0.0))
            Js.append(-np.sqrt(self.w_o) * np.where(act[:, None], prim.normal(X), 0.0))
        return np.stack(rs, axis=1), np.stack(Js, axis=1)


@dataclass
class IlqrResult:
    """Result of :func:`batch_ilqr` for ``B`` starts.

    Attributes:
        controls: ``(B, T, 3)`` optimised velocities [m/s]; states: ``(B, T + 1, 3)`` [m].
        cost: ``(B,)`` final cost; cost_history: ``(B, n_iter + 1)`` cost after each iteration
            (the initial one first; a start's cost stays constant once it stopped).
        du_history: ``(B, n_iter)`` RMS control change of the full step per iteration [m/s]
            (0 once stopped).
        iterations: ``(B,)`` iterations until convergence (accepted or not), or ``max_iter``.
        converged: ``(B,)`` bool; stalled: ``(B,)`` bool (line search failed at the largest
            regularisation before converging).
        distance, progress: ``(B, T + 1)`` smoothed surface distance [m] and progress along
            the final trajectories.
    """

    controls: np.ndarray
    states: np.ndarray
    cost: np.ndarray
    cost_history: np.ndarray
    du_history: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    stalled: np.ndarray
    distance: np.ndarray
    progress: np.ndarray
    dt: float

    @property
    def n_starts(self) -> int:
        return int(self.controls.shape[0])


def _rollout(x0, U, dt):
    return np.concatenate([x0[:, None, :], x0[:, None, :] + dt * np.cumsum(U, axis=1)], axis=1)


def _cost(cost: FieldCost, surf, X, U):
    """Total cost ``(..., )`` of states ``X (..., T+1, 3)`` and controls ``U (..., T, 3)``."""
    lead = X.shape[:-2]
    T = U.shape[-2]
    Xs = X[..., 1:, :].reshape(-1, 3)
    term = np.zeros(lead + (T,), dtype=bool)
    term[..., -1] = True
    r, _ = cost.residuals(surf, Xs, term.ravel())
    state = (r**2).sum(axis=1).reshape(lead + (T,)).sum(axis=-1)
    return state + cost.w_u * (U**2).sum(axis=(-1, -2))


def batch_ilqr(field_or_surface, x0, U0, cost: FieldCost, *, dt: float = 0.1, max_iter: int = 100,
               tol_u: float = 1e-3, tol_cost: float = 1e-6, mu0: float = 1e-6, mu_max: float = 1e6,
               n_alpha: int = 12) -> IlqrResult:
    """Gauss-Newton iLQR over ``B`` starts at once (module doc).

    Args:
        field_or_surface: an :class:`~heatfields.fields.OrientationField` or a prebuilt
            :class:`~heatfields.tasks.smooth.SmoothedSurface` of one.
        x0: ``(B, 3)`` start positions [m].
        U0: ``(B, T, 3)`` initial controls [m/s] (zeros = cold start; see
            :func:`follow_warm_start`).
        cost: the :class:`FieldCost`.
        dt: time step [s]; max_iter: iteration cap.
        tol_u: convergence threshold on the RMS control change [m/s].
        tol_cost: convergence threshold on the relative cost decrease.
        mu0, mu_max: initial and largest Levenberg regularisation of ``Q_uu``.
        n_alpha: line-search steps ``alpha = 2^0 .. 2^-(n_alpha-1)``.
    """
    surf = field_or_surface if isinstance(field_or_surface, SmoothedSurface) else SmoothedSurface(field_or_surface)
    X0 = np.atleast_2d(as_finite_array(x0, "x0"))
    U = np.array(as_finite_array(U0, "U0"), dtype=np.float64)
    if U.ndim == 2:
        U = U[None]
    if X0.shape[1] != 3 or U.ndim != 3 or U.shape[0] != X0.shape[0] or U.shape[2] != 3:
        raise InputError(f"need x0 (B, 3) and U0 (B, T, 3), got {X0.shape} and {U.shape}")
    if not isinstance(cost, FieldCost):
        raise InputError(f"cost must be a FieldCost, got {type(cost).__name__}")
    dt = check_positive(dt, "dt")
    max_iter = check_int(max_iter, "max_iter", minimum=1)
    n_alpha = check_int(n_alpha, "n_alpha", minimum=1)
    B, T, _ = U.shape
    X = _rollout(X0, U, dt)
    J = _cost(cost, surf, X, U)
    hist = [J.copy()]
    du_hist = []
    active = np.ones(B, dtype=bool)
    converged = np.zeros(B, dtype=bool)
    stalled = np.zeros(B, dtype=bool)
    iters = np.full(B, max_iter, dtype=np.int64)
    mu = np.full(B, float(mu0))
    I3 = np.eye(3)
    alphas = 0.5 ** np.arange(n_alpha)
    term = np.zeros((B, T), dtype=bool)
    term[:, -1] = True
    for it in range(1, max_iter + 1):
        a_idx = np.flatnonzero(active)
        if a_idx.size == 0:
            break
        Xa, Ua, n_a = X[a_idx], U[a_idx], a_idx.size
        # residuals and Jacobians at x_1 .. x_T
        r, Jr = cost.residuals(surf, Xa[:, 1:].reshape(-1, 3), term[a_idx].ravel())
        r = r.reshape(n_a, T, -1)
        Jr = Jr.reshape(n_a, T, -1, 3)
        lx = 2.0 * np.einsum("btrj,btr->btj", Jr, r)
        lxx = 2.0 * np.einsum("btri,btrj->btij", Jr, Jr)
        # backward pass (A = I, B = dt I)
        k = np.zeros((n_a, T, 3))
        K = np.zeros((n_a, T, 3, 3))
        Vx, Vxx = lx[:, T - 1], lxx[:, T - 1]
        for t in range(T - 1, -1, -1):
            Qu = 2.0 * cost.w_u * Ua[:, t] + dt * Vx
            Quu = (2.0 * cost.w_u + mu[a_idx, None, None]) * I3 + dt**2 * Vxx
            Qux = dt * Vxx
            inv = np.linalg.inv(Quu)
            k[:, t] = -np.einsum("bij,bj->bi", inv, Qu)
            K[:, t] = -inv @ Qux
            if t == 0:
                break
            Qx = lx[:, t - 1] + Vx
            Qxx = lxx[:, t - 1] + Vxx
            Kt, kt = K[:, t], k[:, t]
            KtT = np.swapaxes(Kt, 1, 2)
            Vx = Qx + np.einsum("bji,bj->bi", Kt, np.einsum("bij,bj->bi", Quu, kt)) + np.einsum("bji,bj->bi", Kt, Qu) \
                + np.einsum("bji,bj->bi", Qux, kt)
            Vxx = Qxx + KtT @ Quu @ Kt + KtT @ Qux + np.swapaxes(Qux, 1, 2) @ Kt
            Vxx = 0.5 * (Vxx + np.swapaxes(Vxx, 1, 2))
        # forward passes for all step sizes at once: (n_alpha, n_a, ...)
        nA = alphas.size
        xh = np.broadcast_to(Xa[:, 0], (nA, n_a, 3)).copy()
        Un = np.zeros((nA, n_a, T, 3))
        Xn = np.zeros((nA, n_a, T + 1, 3))
        Xn[:, :, 0] = xh
        for t in range(T):
            u = Ua[None, :, t] + alphas[:, None, None] * k[None, :, t] \
                + np.einsum("bij,abj->abi", K[:, t], xh - Xa[None, :, t])
            Un[:, :, t] = u
            xh = xh + dt * u
            Xn[:, :, t + 1] = xh
        Jn = _cost(cost, surf, Xn, Un)  # (nA, n_a)
        better = Jn < J[None, a_idx]
        ok = better.any(axis=0)
        first = np.argmax(better, axis=0)
        du = np.zeros(B)
        for jj, b in enumerate(a_idx):
            # the full (alpha = 1) step's control change: small only near a stationary point
            du[b] = float(np.sqrt(np.mean(np.sum((Un[0, jj] - U[b]) ** 2, axis=1))))
            if du[b] < tol_u:
                converged[b], active[b], iters[b] = True, False, it
                if ok[jj]:
                    U[b], X[b], J[b] = Un[first[jj], jj], Xn[first[jj], jj], Jn[first[jj], jj]
                continue
            if ok[jj]:
                a = first[jj]
                rel = (J[b] - Jn[a, jj]) / max(abs(J[b]), 1e-300)
                U[b], X[b], J[b] = Un[a, jj], Xn[a, jj], Jn[a, jj]
                mu[b] = max(mu[b] / 10.0, mu0)
                if rel < tol_cost:
                    converged[b], active[b], iters[b] = True, False, it
            else:
                mu[b] *= 10.0
                if mu[b] > mu_max:
                    # no step lowers the cost: the current controls are a (local) optimum to the
                    # line search's resolution when the last change was already small
                    stalled[b], active[b], iters[b] = True, False, it
        hist.append(J.copy())
        du_hist.append(du)
    d, _, s, _ = surf(X.reshape(-1, 3))
    return IlqrResult(
        controls=U, states=X, cost=J, cost_history=np.stack(hist, axis=1), du_history=np.stack(du_hist, axis=1)
        if du_hist else np.zeros((B, 0)), iterations=iters, converged=converged, stalled=stalled,
        distance=d.reshape(B, T + 1), progress=s.reshape(B, T + 1), dt=dt,
    )


def follow_warm_start(field, x0, n_steps: int, *, dt: float = 0.1, speed: float = 0.03, d_cmd: float = 0.01,
                      target: float = 0.9, gain: float = 0.5, retime: bool = True, max_shoot: int | None = None,
                      n_walks: int = 64, rng=None, surface: SmoothedSurface | None = None) -> np.ndarray:
    """Geodesic-shooting warm start ``(B, T, 3)`` [m/s]: from each start follow the local
    x-axis of the workspace field at ``speed`` [m/s] with the distance servo
    ``gain (d_cmd - d) / dt`` along local z until the smoothed progress reaches ``target``
    (one batched Walk-on-Spheres query per step).

    With ``retime`` (default) the shot path is resampled at constant speed over the horizon
    (``T + 1`` points equally spaced in arc length; constant speed is the least-effort timing
    of a given path), so the warm start ends at the target at ``t = T``; a start that does not
    reach the target within ``max_shoot`` steps (default ``3 T``) keeps its first ``T`` steps.
    Without it the shot runs at ``speed`` and stops when the target is reached.

    Args:
        field: an :class:`~heatfields.fields.OrientationField` or
            :class:`~heatfields.fields.FieldScene`.
        x0: ``(B, 3)`` start positions [m].
        n_steps: horizon ``T``.
    """
    X = np.atleast_2d(as_finite_array(x0, "x0")).copy()
    T = check_int(n_steps, "n_steps", minimum=1)
    dt = check_positive(dt, "dt")
    speed = check_positive(speed, "speed")
    n_shoot = T if not retime else (3 * T if max_shoot is None else check_int(max_shoot, "max_shoot", minimum=T))
    gen = as_rng(rng)
    surf = surface if surface is not None else SmoothedSurface(field)
    B = X.shape[0]
    path = np.repeat(X[:, None, :], n_shoot + 1, axis=1)
    n_used = np.full(B, n_shoot)
    done = np.zeros(B, dtype=bool)
    for t in range(n_shoot):
        live = np.flatnonzero(~done)
        if live.size == 0:
            break
        q = field.query(X[live], n_walks=n_walks, rng=gen)
        _, _, s, _ = surf(X[live])
        reached = s >= target
        done[live[reached]] = True
        n_used[live[reached]] = t
        live, F, dist = live[~reached], q.frames[~reached], q.distance[~reached]
        vz = np.clip(gain * (d_cmd - dist) / dt, -3 * speed, 3 * speed)
        u = speed * F[:, :, 0] + vz[:, None] * F[:, :, 2]
        X[live] = X[live] + dt * u
        path[live, t + 1:] = X[live, None, :]
    U = np.zeros((B, T, 3))
    for b in range(B):
        if retime and done[b] and n_used[b] > 0:
            P = path[b, : n_used[b] + 1]
            arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
            g = np.linspace(0.0, arc[-1], T + 1)
            Q = np.stack([np.interp(g, arc, P[:, j]) for j in range(3)], axis=1)
            U[b] = np.diff(Q, axis=0) / dt
        else:
            U[b] = np.diff(path[b, : T + 1], axis=0) / dt
    return U
