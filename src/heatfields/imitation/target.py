"""Target particles: heat-kernel score drift and anisotropic Langevin diffusion (Sec. 5.3.2).

``M`` particles ``q_j in SE(3)`` follow the SDE of Eq. 5.3, integrated by Euler-Maruyama::

    dq_j = beta(theta) grad log p_t(q_j) dtau + sqrt(2 Sigma(theta, q_j)) dW_tau

* **Score** (Eq. 5.5): ``p_t`` is the heat-kernel density of the retrieved chunk poses
  ``x_c``; its score is the kernel-weighted mean of the individual scores,
  ``grad log p = sum_c k(q, x_c) grad log k(q, x_c) / sum_c k(q, x_c) = sum_c grad k / sum_c k``,
  with the SE(3) product kernel: translation part ``-(p_q - p_c) / (2 tau)`` [world], rotation
  part the right-trivialised SO(3) kernel gradient. Positions move by ``beta * g_p * dtau``,
  rotations by ``R <- R Exp(beta * g_rot * dtau)``.
* **Anisotropic diffusion** (Eq. 5.6): with ``t`` the unit tangent of the chunk at the chunk
  point nearest to the particle, the translational noise is
  ``sqrt(2 D_par) t t^T dW + sqrt(2 D_perp) (P - t t^T) dW`` (``P`` the projector onto the
  active translation axes, identity in 3-D). Rotations diffuse isotropically with ``D_rot``.
* **Coefficients**: with ``s in [0, 1]`` the position of that chunk point along its chunk
  (0 = start, now; 1 = end) and ``w(s) = 1 - (1 - end_ratio) s`` (more diffusion at the start
  of the chunk than at its end)::

      D_perp = T0 beta + theta w(s) perp_spread^2 / (2 K dtau)
      D_par  = T0 beta + theta w(s) parallel_spread^2 / (2 K dtau)
      D_rot  = T0 beta + theta w(s) rot_spread^2 / (2 K dtau)
      beta(theta) = beta0 (1 - (1 - beta_end) theta)

  so that at ``theta = 1`` pure diffusion over the ``K`` steps alone would spread a particle by
  the ``*_spread`` standard deviations (metres, radians), and ``T0`` (``temperature``) keeps a
  small isotropic floor at ``theta = 0`` (``T0 = 1`` would sample the kernel density itself).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .._validation import as_rng, check_int, check_nonnegative, check_positive
from ..errors import InputError
from ..lie import SE3HeatKernel, as_poses
from ..lie.so3 import so3_exp_unchecked as _so3_exp_unchecked
from . import _kernels as nb

__all__ = ["DiffusionConfig", "TargetParticles", "AnisotropicDiffusion", "heat_kernel_score",
           "heat_kernel_score_reference", "chunk_geometry"]


@dataclass(frozen=True)
class DiffusionConfig:
    """Parameters of :class:`AnisotropicDiffusion` (see the module docstring for the formulas).

    Attributes:
        n_particles: ``M`` (thesis: 200).
        n_steps: Euler-Maruyama steps ``K`` per target generation.
        step_fraction: diffusion time step as a fraction of the score's relaxation time,
            ``dtau = step_fraction * 2 tau / beta0`` (``tau`` the kernel's translational
            diffusion time), which keeps the explicit drift stable for any kernel scale.
        beta0: score weight at ``theta = 0``; ``beta_end``: its fraction left at ``theta = 1``.
        temperature: isotropic floor ``T0`` (``D = T0 beta`` at ``theta = 0``).
        perp_spread, parallel_spread: translational spreads [m] at ``theta = 1`` across / along
            the chunk (``perp_spread >> parallel_spread`` explores around the path).
        rot_spread: rotational spread [rad] at ``theta = 1``.
        end_ratio: ``w(1)``, the diffusion left at the end of a chunk relative to its start.
        translation_axes: active translation axes (x, y, z); planar tasks use (True, True, False).
        rotation: diffuse rotations too (False keeps the chunk rotations).
    """

    n_particles: int = 200
    n_steps: int = 5
    step_fraction: float = 0.2
    beta0: float = 1.0
    beta_end: float = 0.2
    temperature: float = 0.05
    perp_spread: float = 0.2
    parallel_spread: float = 0.03
    rot_spread: float = 0.3
    end_ratio: float = 0.25
    translation_axes: tuple = (True, True, True)
    rotation: bool = True

    def validated(self) -> DiffusionConfig:
        axes = tuple(bool(a) for a in self.translation_axes)
        if len(axes) != 3:
            raise InputError(f"translation_axes must have 3 booleans (x, y, z), got {self.translation_axes}")
        end = check_nonnegative(self.end_ratio, "end_ratio")
        bend = check_nonnegative(self.beta_end, "beta_end")
        if end > 1 or bend > 1:
            raise InputError(f"end_ratio and beta_end must lie in [0, 1], got {end}, {bend}")
        return replace(
            self,
            n_particles=check_int(self.n_particles, "n_particles", minimum=1),
            n_steps=check_int(self.n_steps, "n_steps", minimum=1),
            step_fraction=check_positive(self.step_fraction, "step_fraction"),
            beta0=check_nonnegative(self.beta0, "beta0"),
            beta_end=bend,
            temperature=check_nonnegative(self.temperature, "temperature"),
            perp_spread=check_nonnegative(self.perp_spread, "perp_spread"),
            parallel_spread=check_nonnegative(self.parallel_spread, "parallel_spread"),
            rot_spread=check_nonnegative(self.rot_spread, "rot_spread"),
            end_ratio=end,
            translation_axes=axes,
            rotation=bool(self.rotation),
        )


@dataclass
class TargetParticles:
    """Generated target ``Q_t``: ``poses`` ``(M, 4, 4)``, ``nearest`` ``(M,)`` chunk-point index,
    ``s`` ``(M,)`` position along the chunk, ``theta`` used."""

    poses: np.ndarray
    nearest: np.ndarray
    s: np.ndarray
    theta: float


def _as_chunks(chunks: Any) -> np.ndarray:
    C = as_poses(chunks, "chunks")
    if C.ndim == 3:
        C = C[None]
    if C.ndim != 4 or C.shape[0] == 0 or C.shape[1] == 0:
        raise InputError(f"chunks must have shape (N, T + 1, 4, 4) with N, T + 1 >= 1, got {C.shape}")
    return C


def chunk_geometry(chunks: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flattened chunk poses ``(C, 4, 4)``, unit tangents ``(C, 3)`` and times ``s`` ``(C,)``.

    Tangents are central differences of the chunk positions (one-sided at the ends), zero
    where the chunk does not move; ``s = k / T`` along each chunk of ``T + 1`` poses.
    """
    C = _as_chunks(chunks)
    N, L = C.shape[:2]
    P = C[:, :, :3, 3]
    if L >= 2:
        d = np.gradient(P, axis=1)
    else:
        d = np.zeros_like(P)
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    t = np.divide(d, n, out=np.zeros_like(d), where=n > 1e-12)
    s = np.broadcast_to(np.arange(L) / max(L - 1, 1), (N, L))
    return C.reshape(-1, 4, 4), t.reshape(-1, 3), np.ascontiguousarray(s).reshape(-1)


def heat_kernel_score(particles: Any, points: Any, kernel: SE3HeatKernel, *, rotation: bool = True) -> np.ndarray:
    """Heat-kernel score (Eq. 5.5) of the density of ``points`` ``(C, 4, 4)`` at ``particles`` ``(M, 4, 4)``.

    Returns ``(M, 6)``: ``grad_p log p`` [1/m, world frame] and the right-trivialised
    ``grad_rot log p`` [1/rad]. ``rotation=False`` uses the translational factor only.
    """
    Q = as_poses(particles, "particles").reshape(-1, 4, 4)
    X = as_poses(points, "points").reshape(-1, 4, 4)
    if len(X) == 0:
        raise InputError("points is empty; the score needs at least one reference pose")
    out = np.zeros((len(Q), 6))
    nearest = np.zeros(len(Q), dtype=np.int64)
    nb.score_and_projection(
        np.ascontiguousarray(Q[:, :3, 3]), np.ascontiguousarray(Q[:, :3, :3]),
        np.ascontiguousarray(X[:, :3, 3]), np.ascontiguousarray(X[:, :3, :3]),
        1.0 / (4.0 * kernel.tau), nb.so3_table(kernel.so3), bool(rotation), out, nearest,
    )
    return out


def heat_kernel_score_reference(particles: Any, points: Any, kernel: SE3HeatKernel) -> np.ndarray:
    """Plain numpy twin of :func:`heat_kernel_score` (Eq. 5.5 written out with ``kernel.grad``)."""
    Q = as_poses(particles, "particles").reshape(-1, 4, 4)
    X = as_poses(points, "points").reshape(-1, 4, 4)
    k = np.maximum(kernel(Q[:, None], X[None, :]), 0.0)  # (M, C)
    gp, gr = kernel.grad(Q[:, None], X[None, :])
    gr = np.where((kernel(Q[:, None], X[None, :]) > 0)[..., None], gr, 0.0)
    s = k.sum(axis=1)[:, None]
    return np.concatenate([gp.sum(axis=1) / s, gr.sum(axis=1) / s], axis=1)


class AnisotropicDiffusion:
    """Generates the target particles ``Q_t`` from retrieved chunks (Eq. 5.3, 5.5, 5.6).

    Args:
        kernel: the SE(3) product heat kernel of the score (the controller's kernel).
        config: :class:`DiffusionConfig`.
    """

    def __init__(self, kernel: SE3HeatKernel, config: DiffusionConfig | None = None):
        if not isinstance(kernel, SE3HeatKernel):
            raise InputError(f"kernel must be a heatfields.lie.SE3HeatKernel, got {type(kernel).__name__}")
        self.kernel = kernel
        self.config = (config or DiffusionConfig()).validated()
        self._axes = np.array(self.config.translation_axes, dtype=np.float64)
        self._tab = nb.so3_table(kernel.so3)
        c = self.config
        #: diffusion time step dtau of the Euler-Maruyama scheme
        self.dtau = c.step_fraction * 2.0 * kernel.tau / (c.beta0 if c.beta0 > 0 else 1.0)

    def coefficients(self, theta: float, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``(D_par, D_perp, D_rot, beta)`` at modulator ``theta`` and chunk times ``s`` (array)."""
        c = self.config
        th = float(np.clip(theta, 0.0, 1.0))
        beta = c.beta0 * (1.0 - (1.0 - c.beta_end) * th)
        w = 1.0 - (1.0 - c.end_ratio) * np.asarray(s, dtype=np.float64)
        scale = th * w / (2.0 * c.n_steps * self.dtau)
        floor = c.temperature * beta
        return (floor + scale * c.parallel_spread**2, floor + scale * c.perp_spread**2,
                floor + scale * c.rot_spread**2, beta)

    def step(self, poses: np.ndarray, points: np.ndarray, tangents: np.ndarray, s_points: np.ndarray,
             theta: float, rng: np.random.Generator, *, drift: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """One Euler-Maruyama step of Eq. 5.3 for particles ``poses`` ``(M, 4, 4)`` (modified in place).

        ``points`` ``(C, 4, 4)``, ``tangents`` ``(C, 3)``, ``s_points`` ``(C,)`` describe the chunks
        (see :func:`chunk_geometry`). Returns ``(poses, nearest)``.
        """
        c = self.config
        dtau = self.dtau
        M = len(poses)
        score = np.zeros((M, 6))
        nearest = np.zeros(M, dtype=np.int64)
        nb.score_and_projection(
            np.ascontiguousarray(poses[:, :3, 3]), np.ascontiguousarray(poses[:, :3, :3]),
            np.ascontiguousarray(points[:, :3, 3]), np.ascontiguousarray(points[:, :3, :3]),
            1.0 / (4.0 * self.kernel.tau), self._tab, c.rotation, score, nearest,
        )
        Dpar, Dperp, Drot, beta = self.coefficients(theta, s_points[nearest])
        if not drift:
            beta = 0.0
        t = tangents[nearest] * self._axes
        xi = rng.standard_normal((M, 3)) * self._axes
        along = np.sum(t * xi, axis=1, keepdims=True) * t  # t t^T xi
        across = xi - along  # (P - t t^T) xi
        poses[:, :3, 3] += (beta * dtau) * score[:, :3] * self._axes + np.sqrt(2.0 * Dpar * dtau)[:, None] * along \
            + np.sqrt(2.0 * Dperp * dtau)[:, None] * across
        if c.rotation:
            dw = (beta * dtau) * score[:, 3:] + np.sqrt(2.0 * Drot * dtau)[:, None] * rng.standard_normal((M, 3))
            poses[:, :3, :3] = poses[:, :3, :3] @ _so3_exp_unchecked(dw)
        return poses, nearest

    def generate(self, chunks: Any, theta: float, rng: Any = None, *, drift: bool = True) -> TargetParticles:
        """Target particles from chunks ``(N, T + 1, 4, 4)`` at modulator ``theta`` in [0, 1].

        Particles start on chunk poses drawn uniformly at random and take ``n_steps``
        Euler-Maruyama steps. ``drift=False`` switches the score off (pure diffusion).
        """
        gen = as_rng(rng)
        th = float(theta)
        if not np.isfinite(th) or th < 0 or th > 1:
            raise InputError(f"theta must lie in [0, 1], got {theta!r}")
        points, tangents, s_pts = chunk_geometry(chunks)
        c = self.config
        idx = gen.integers(0, len(points), size=c.n_particles)
        poses = points[idx].copy()
        nearest = idx
        for _ in range(c.n_steps):
            poses, nearest = self.step(poses, points, tangents, s_pts, th, gen, drift=drift)
        return TargetParticles(poses=poses, nearest=nearest, s=s_pts[nearest], theta=th)
