"""Baselines for tactile ergodic control on point clouds (thesis Sec. 4.4.1, Q1 and Q5).

* :class:`EigenSMCController`: spectral multiscale coverage (SMC, Mathew & Mezic 2011) with
  the cloud Laplacian's eigenvectors as basis functions. The coverage coefficients are those of
  the *normalised* footprint coverage, ``c = Phi^T M p / sum(m p)`` (the time average of the
  footprint, including the current step: no off-by-one), the target's are
  ``q^ = Phi^T M q / sum(m q)``, and the agent ascends ``u = Phi (w * (q^ - c))``, i.e. descends
  the spectral ergodic metric ``sum_l w_l (c_l - q^_l)^2``. Weights (Sec. 4.4.1, Q5):
  ``"poly"``: ``w = (1 + sqrt(lam~))^-2``; ``"exp"``: ``w = exp(-gamma sqrt(lam~))``, with the
  eigenvalues made dimensionless by the cloud's area ``A``: ``lam~ = lam A / pi^2`` (so that on
  the unit square ``sqrt(lam~) = |k|``, the wavenumber of the cosine basis). It runs in the same
  compiled loop, with the same agent, footprint and incremental ``O(K x n_eigs)`` updates as
  PC-HEDAC.
* :class:`UVSMCController`: the "UV-ergodic control" baseline: a PCA UV map (the two principal
  axes, rescaled to the unit square), classical SMC in UV with the cosine basis and Sobolev
  weights ``(1 + |k|^2)^(-3/2)`` (note ``|k|^2``), a second-order agent in UV, and the trajectory
  lifted back to the cloud through the UV map (inverse-distance interpolation of the three
  nearest points in UV). Where the map folds or tears, the lifted trajectory jumps: that is
  the distortion the thesis' Fig. 4.2 shows.

Both share :class:`~heatfields.ergodic.surface.SurfaceErgodicController`'s interface
(``set_target``, ``run``, ``metric``, ``coverage``, ``position``, ``time``), and the coverage used
for the metric is the same 3-D Gaussian footprint on the cloud.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import as_finite_array, check_int, check_nonnegative, check_positive
from ..errors import InputError
from ..operators import laplacian
from .surface import (
    SurfaceController,
    SurfaceErgodicConfig,
    SurfaceErgodicController,
    array_readout,
    as_cloud,
    reject_renamed,
)

__all__ = ["EigenSMCController", "UVSMCController", "pca_uv_map", "laplacian_smc_weights"]


def laplacian_smc_weights(eigenvalues, area: float, weighting: str = "poly", gamma: float = 0.3) -> np.ndarray:
    """SMC weights on Laplacian eigenvalues (Sec. 4.4.1, Q5).

    Args:
        eigenvalues: ``(k,)`` ``lam >= 0`` [1/m^2].
        area: total area ``A`` [m^2] (``sum`` of the lumped mass); ``lam~ = lam A / pi^2``.
        weighting: "poly" ``(1 + sqrt(lam~))^-2`` or "exp" ``exp(-gamma sqrt(lam~))``.
        gamma: decay rate of "exp".
    """
    lam = as_finite_array(eigenvalues, "eigenvalues")
    if np.any(lam < -1e-9 * max(1.0, float(np.max(np.abs(lam))))):
        raise InputError("eigenvalues must be >= 0 (C is PSD)")
    A = check_positive(area, "area")
    r = np.sqrt(np.maximum(lam, 0.0) * A) / math.pi
    if weighting == "poly":
        return (1.0 + r) ** -2
    if weighting == "exp":
        return np.exp(-check_positive(gamma, "gamma") * r)
    raise InputError(f"weighting must be 'poly' or 'exp', got {weighting!r}")


class EigenSMCController(SurfaceErgodicController):
    """SMC in the Laplacian eigenbasis of a point cloud (see the module docstring).

    Args:
        cloud, target, config, basis, n_eigs: as for :class:`SurfaceErgodicController`.
        weighting: "poly" or "exp" (see :func:`laplacian_smc_weights`).
        gamma: rate of the "exp" weighting.
        footprint_sigma: default as PC-HEDAC's default (``sqrt(tau) / 2`` for the automatic
            ``beta``), so both see the same footprint.
        **kwargs: the agent and footprint options of :class:`SurfaceErgodicController`
            (``n_neighbors``, ``footprint_neighbors``, ``coverage_rate``, ``dt``, ``max_speed``,
            ``gain``, ``damping``, ``normalize``, ``max_offset``, ``start``, ``start_tolerance``).
    """

    def __init__(self, cloud, target, config: SurfaceErgodicConfig | None = None, *, basis=None,
                 weighting: str = "poly", gamma: float = 0.3, **kwargs):
        default = SurfaceErgodicConfig()
        for bad in ("beta", "method", "resync_tol", "far_field", "far_time"):
            if bad in kwargs or (config is not None and getattr(config, bad) != getattr(default, bad)):
                raise InputError(f"EigenSMCController does not take {bad!r} (it has no diffusion time)")
        self.weighting = weighting
        self.gamma = float(gamma)
        super().__init__(cloud, target, config, basis=basis, **kwargs)
        self.area = float(np.sum(self._mass))
        self._decay[:] = laplacian_smc_weights(self.basis.eigenvalues, self.area, weighting, gamma)
        self._mode = 2
        self.method = "smc"
        self.resync()

    def set_target(self, target) -> None:
        self._store_target(target)
        self._tcoef[:] = self._Phi.T @ self._qbar
        self.resync()

    def resync(self) -> None:
        pm = self._mass * self._p
        self._c[:] = self._Phi.T @ pm
        self._acc[0] = 0.0
        self._acc[1] = float(np.sum(pm))

    def spectral_metric(self) -> float:
        """The SMC objective ``sum_l w_l (c_l - q^_l)^2`` of the current coverage."""
        S = self._acc[1]
        c = self._c / S if S > 0 else np.zeros_like(self._c)
        return float(np.sum(self._decay * (c - self._tcoef) ** 2))

    @property
    def weights(self) -> np.ndarray:
        return self._decay.copy()


def pca_uv_map(points) -> tuple[np.ndarray, np.ndarray, float]:
    """PCA UV parameterisation of a cloud: ``(uv (N, 2) in [0, 1]^2, axes (3, 2), scale [m])``.

    The points are projected on their two principal axes and rescaled by one common factor
    ``scale`` (the larger extent, metres per UV unit) so the map is a similarity on the mean
    plane; the shorter side does not fill the square.
    """
    P = np.asarray(points, dtype=np.float64)
    c = P.mean(axis=0)
    _, _, Vt = np.linalg.svd(P - c, full_matrices=False)
    axes = Vt[:2].T
    X = (P - c) @ axes
    lo = X.min(axis=0)
    ext = X.max(axis=0) - lo
    if float(ext.max()) <= 0:
        raise InputError("the cloud has no extent in its principal plane")
    scale = float(ext.max()) / 0.98  # a 1 % margin on each side of the unit square
    uv = 0.01 + (X - lo) / scale
    return np.clip(uv, 0.0, 1.0), axes, scale


class UVSMCController(SurfaceController):
    """Classical SMC in a PCA UV map of the cloud, lifted back to 3-D (module docstring).

    Args:
        cloud: a :class:`~heatfields.PointCloud` (or ``(N, 3)`` points [m]).
        target: ``(N,)`` target ``q >= 0``.
        n_modes: cosine modes per axis (``n_modes^2`` basis functions).
        footprint_sigma, footprint_neighbors, coverage_rate: the 3-D footprint used for the
            coverage (the metric), as for :class:`SurfaceErgodicController` (default
            ``sigma = 3 h / sqrt(2)``, i.e. ``exp(-1)`` at ``3 h``).
        dt: control period [s]; max_speed: speed limit [m/s] on the surface scale (UV speed
            ``max_speed / scale``), default ``0.5 h / dt``; damping [1/s]; gain: acceleration
            [m/s^2] along ``-B / |B|`` (default ``2 damping max_speed``).
        start: start point index or position (default: the point nearest the centroid).
    """

    def __init__(self, cloud, target, *, n_modes: int = 10, footprint_sigma: float | None = None,
                 footprint_neighbors: int | None = None, coverage_rate: float = 1.0, dt: float = 0.1,
                 max_speed: float | None = None, damping: float = 1.0, gain: float | None = None, start=None,
                 **renamed):
        reject_renamed(renamed, "UVSMCController")
        from ..spatial import KDTree

        self.cloud = as_cloud(cloud)
        N = self.cloud.n_points
        P = np.ascontiguousarray(self.cloud.points)
        self.h = float(self.cloud.h)
        self.uv, self.axes, self.scale = pca_uv_map(P)
        self._uvtree = KDTree(self.uv)  # single queries go to scipy (spatial.SMALL_BATCH policy)
        self.n_modes = check_int(n_modes, "n_modes", minimum=1, maximum=64)
        kk = np.stack(np.meshgrid(np.arange(self.n_modes), np.arange(self.n_modes), indexing="ij"), -1).reshape(-1, 2)
        self.k = kk.astype(np.float64)
        self.weights = (1.0 + np.sum(self.k**2, axis=1)) ** -1.5
        self._hk = np.where(self.k == 0, 1.0, np.sqrt(0.5)).prod(axis=1)  # L2 normalisation of cos products
        self.dt = check_positive(dt, "dt")
        self.max_speed = 0.5 * self.h / self.dt if max_speed is None else check_positive(max_speed, "max_speed")
        self.damping = check_nonnegative(damping, "damping")
        self.gain = 2.0 * max(self.damping, 1e-12) * self.max_speed if gain is None else check_positive(gain, "gain")
        self._init_footprint(footprint_sigma, footprint_neighbors, coverage_rate, default_sigma=3.0 * self.h / math.sqrt(2.0))
        self._index = self._footprint_index()
        self._mass = np.asarray(laplacian(self.cloud).mass)
        self._P = P
        self._p = np.zeros(N)
        self._q = np.zeros(N)
        self._qbar = np.zeros(N)
        self.set_target(target)
        self.reset(start)

    # ---------------------------------------------------------------- basis
    def _basis(self, uv):
        """Cosine basis values ``(..., K)`` and gradients ``(..., K, 2)`` at UV points."""
        a = np.pi * self.k  # (K, 2)
        cx = np.cos(a[:, 0] * uv[..., 0:1])
        cy = np.cos(a[:, 1] * uv[..., 1:2])
        sx = np.sin(a[:, 0] * uv[..., 0:1])
        sy = np.sin(a[:, 1] * uv[..., 1:2])
        f = cx * cy / self._hk
        g = np.stack([-a[:, 0] * sx * cy, -a[:, 1] * cx * sy], axis=-1) / self._hk[:, None]
        return f, g

    def set_target(self, target) -> None:
        self._store_target(target)
        f, _ = self._basis(self.uv)
        self._tcoef = f.T @ self._qbar

    def reset(self, start=None) -> None:
        if start is None:
            _, i = self.cloud.nearest(self.cloud.centroid)
            i = int(i[0])
        elif np.ndim(start) == 0:
            i = check_int(start, "start", minimum=0, maximum=self.cloud.n_points - 1)
        else:
            _, i = self.cloud.nearest(as_finite_array(start, "start", shape=(3,)))
            i = int(i[0])
        self.z = self.uv[i].copy()
        self.w = np.zeros(2)
        self._ck = np.zeros(self.k.shape[0])
        self.n_steps = 0
        self._p[:] = 0.0
        self._x = self._lift(self.z)

    def _lift(self, z) -> np.ndarray:
        d, i = self._uvtree.query(z, k=3)
        if d[0] < 1e-12:
            return self._P[i[0]].copy()
        w = 1.0 / d
        return (w[:, None] * self._P[i]).sum(axis=0) / w.sum()

    # ---------------------------------------------------------------- read-outs
    position = array_readout("_x", "Agent position ``(3,)`` [m], lifted from the UV map.")

    def spectral_metric(self) -> float:
        c = self._ck / max(self.n_steps, 1)
        return float(np.sum(self.weights * (c - self._tcoef) ** 2))

    # ---------------------------------------------------------------- stepping
    def _step(self, traj_row, nrm_row, grad_row) -> int:
        """One step; ``grad_row[:2]`` records the UV ascent direction ``B``."""
        x = self._x
        idx, _ = self._deposit(x)
        f, g = self._basis(self.z)
        self._ck += f  # c_k(t) = (1 / t) sum_{tau <= t} f_k(z_tau), t = n_steps + 1
        t = self.n_steps + 1
        B = ((self.weights * (self._ck / t - self._tcoef))[:, None] * g).sum(axis=0)
        traj_row[:] = x
        nrm_row[:] = self.cloud.normals[idx[0]]
        nb = np.linalg.norm(B)
        vmax_uv = self.max_speed / self.scale
        a = -(self.gain / self.scale) * B / nb if nb > 0 else np.zeros(2)
        self.w = self.w + self.dt * (a - self.damping * self.w)
        sp = np.linalg.norm(self.w)
        if sp > vmax_uv:
            self.w *= vmax_uv / sp
        z = self.z + self.dt * self.w
        for ax in range(2):  # reflect at the UV square
            if z[ax] < 0.0:
                z[ax] = -z[ax]
                self.w[ax] = -self.w[ax]
            elif z[ax] > 1.0:
                z[ax] = 2.0 - z[ax]
                self.w[ax] = -self.w[ax]
        self.z = np.clip(z, 0.0, 1.0)
        self._x = self._lift(self.z)
        grad_row[:2] = B
        return 0
