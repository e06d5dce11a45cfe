"""Baselines of Sec. 5.4.2: pure retrieval replay and ergodic control without tracking (SMC).

* :class:`ReplayPolicy`: retrieval-based imitation without exploration. At each step the
  nearest demonstrated observation is retrieved and the robot moves toward the pose
  ``lookahead`` samples later in that demonstration (speed-limited). Under a shifted gap it
  pushes into the wall where the nominal path crosses it and stays there.
* :class:`SMCPolicy`: spectral multiscale coverage (Mathew & Mezic) in 2-D on the rectangle
  ``[0, W] x [0, H]``, with the time-averaged distribution of all demonstrated positions as
  a static target. Cosine basis ``f_k(x) = prod_i cos(k_i pi x_i / L_i) / h_k`` (``h_k`` makes
  each ``f_k`` unit-norm), Sobolev weights ``Lambda_k = (1 + |k|^2)^(-3/2)`` (``s = (d + 1)/2``),
  coverage coefficients ``c_k(t) = 1/t sum_{s=1}^{t} f_k(x_s)`` and the feedback
  ``u = -v_max B / |B|``, ``B = sum_k Lambda_k (c_k - phi_k) grad f_k(x)``. It has no notion of
  task progress, so it covers the demonstrations' footprint without following them in order.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import as_finite_array, check_int, check_positive
from ..errors import InputError
from .dataset import DemonstrationSet

__all__ = ["ReplayPolicy", "SMCPolicy"]


class ReplayPolicy:
    """Pure retrieval replay (no exploration); see the module docstring.

    Args:
        dataset: demonstrations.
        dt: control step [s]; ``v_max``: speed limit [m/s]; ``lookahead``: samples ahead.
        planar: command only (vx, vy).
    """

    def __init__(self, dataset: DemonstrationSet, dt: float = 0.1, v_max: float = 0.15, lookahead: int = 2,
                 planar: bool = True):
        if not isinstance(dataset, DemonstrationSet):
            raise InputError(f"dataset must be a DemonstrationSet, got {type(dataset).__name__}")
        self.dataset = dataset
        self.dt = check_positive(dt, "dt")
        self.v_max = check_positive(v_max, "v_max")
        self.lookahead = check_int(lookahead, "lookahead", minimum=1)
        self.planar = bool(planar)

    def reset(self) -> None:
        pass

    def act(self, X: np.ndarray, rng: Any = None) -> np.ndarray:
        r = self.dataset.retrieve(X[:3, 3], n=1, horizon=self.lookahead)
        target = r.chunks[0, -1, :3, 3]
        v_world = (target - X[:3, 3]) / self.dt
        if self.planar:
            v_world[2] = 0.0
        n = np.linalg.norm(v_world)
        if n > self.v_max:
            v_world *= self.v_max / n
        u = np.zeros(6)
        u[:3] = X[:3, :3].T @ v_world
        return u


class SMCPolicy:
    """Spectral multiscale coverage in 2-D with a static target from samples; see the module docstring.

    Args:
        target_points: ``(n, 2)`` samples of the target distribution [m] (e.g. all
            demonstrated positions).
        size: ``(W, H)`` of the workspace [m].
        n_basis: basis functions per axis (``k_i = 0 .. n_basis - 1``).
        v_max: speed [m/s]; ``dt``: control step [s].
    """

    def __init__(self, target_points: Any, size: tuple[float, float] = (1.0, 1.0), n_basis: int = 20,
                 v_max: float = 0.15, dt: float = 0.1):
        P = as_finite_array(target_points, "target_points")
        if P.ndim != 2 or P.shape[1] != 2 or len(P) == 0:
            raise InputError(f"target_points must have shape (n, 2) with n >= 1, got {P.shape}")
        self.size = (check_positive(size[0], "width"), check_positive(size[1], "height"))
        self.n_basis = check_int(n_basis, "n_basis", minimum=1)
        self.v_max = check_positive(v_max, "v_max")
        self.dt = check_positive(dt, "dt")
        k = np.arange(self.n_basis)
        self._kx, self._ky = [a.ravel() for a in np.meshgrid(k, k, indexing="ij")]
        self._wx = self._kx * np.pi / self.size[0]
        self._wy = self._ky * np.pi / self.size[1]
        hx = np.where(self._kx == 0, self.size[0], 0.5 * self.size[0])
        hy = np.where(self._ky == 0, self.size[1], 0.5 * self.size[1])
        self._h = np.sqrt(hx * hy)
        self.weights = (1.0 + self._kx**2 + self._ky**2) ** -1.5
        self.phi = self._basis(P).mean(axis=0)
        self.reset()

    def _basis(self, P: np.ndarray) -> np.ndarray:
        return np.cos(np.outer(P[:, 0], self._wx)) * np.cos(np.outer(P[:, 1], self._wy)) / self._h

    def reset(self) -> None:
        self._sum = np.zeros_like(self.phi)
        self._t = 0

    def ergodicity(self) -> float:
        """Sobolev-weighted ergodic metric ``sum_k Lambda_k (c_k - phi_k)^2`` of the path so far."""
        if self._t == 0:
            return float(np.sum(self.weights * self.phi**2))
        return float(np.sum(self.weights * (self._sum / self._t - self.phi) ** 2))

    def act(self, X: np.ndarray, rng: Any = None) -> np.ndarray:
        x, y = X[0, 3], X[1, 3]
        cx, cy = np.cos(self._wx * x), np.cos(self._wy * y)
        sx, sy = np.sin(self._wx * x), np.sin(self._wy * y)
        self._sum += cx * cy / self._h
        self._t += 1
        S = self.weights * (self._sum / self._t - self.phi)
        B = np.array([np.sum(S * (-self._wx * sx * cy) / self._h), np.sum(S * (-self._wy * cx * sy) / self._h)])
        n = np.linalg.norm(B)
        u = np.zeros(6)
        if n > 0:
            v = -self.v_max * B / n
            u[:2] = (X[:3, :3].T @ np.array([v[0], v[1], 0.0]))[:2]
        return u
