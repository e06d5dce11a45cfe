"""PC-HEDAC's controller (thesis Sec. 4.3) and its configuration; the algorithm is described in
:mod:`heatfields.ergodic.surface`."""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import numpy as np

from ..._validation import as_finite_array, check_int, check_nonnegative, check_positive
from ...errors import HeatfieldsWarning, InputError
from ...operators import laplacian
from ._kernels import _hedac_run
from ._numpy_path import numpy_step
from .agent import SurfaceAgent
from .base import (
    RENAMED_ARGUMENTS,
    SurfaceController,
    as_cloud,
    reject_renamed,
    target_start,
    validate_target,
)

__all__ = ["SurfaceErgodicController", "SurfaceErgodicConfig", "AUTO_DECAY", "default_beta",
           "default_footprint_sigma"]

#: default ``lam_max * tau`` (the highest kept mode decays to exp(-10) ~ 4.5e-5)
AUTO_DECAY = 10.0

_METHODS = ("incremental", "naive", "numpy")
_SOURCES = ("exp", "residual")


def default_beta(basis, h: float) -> float:
    """PC-HEDAC's default ``beta``: ``lam_max tau = AUTO_DECAY`` with ``tau = beta h^2``."""
    lam_max = float(basis.eigenvalues[-1])
    if lam_max <= 0:
        raise InputError("the basis has no positive eigenvalue; give beta explicitly or more eigenpairs")
    return AUTO_DECAY / (lam_max * h * h)


def default_footprint_sigma(cloud, basis, beta: float | None = None) -> float:
    """PC-HEDAC's default footprint standard deviation [m], ``sqrt(tau) / 2`` with
    ``tau = beta h^2`` (``beta`` default :func:`default_beta`): ``r_a = 2 sigma^2 = tau / 2``.
    The baselines use it to share PC-HEDAC's footprint."""
    from ...diffusion.heat import diffusion_time

    b = default_beta(basis, float(cloud.h)) if beta is None else check_positive(beta, "beta")
    return math.sqrt(diffusion_time(cloud, b)) / 2.0


@dataclass(frozen=True)
class SurfaceErgodicConfig:
    """Tuning options of :class:`SurfaceErgodicController` (None: the documented default).

    The fields are the options documented there; a controller's :attr:`~SurfaceErgodicController.config`
    rebuilds the same controller: ``SurfaceErgodicController(cloud, q, ctrl.config, basis=...)``.
    """

    n_eigs: int = 200
    beta: float | None = None
    n_neighbors: int = 32
    footprint_sigma: float | None = None
    footprint_neighbors: int | None = None
    coverage_rate: float = 1.0
    dt: float = 0.1
    max_speed: float | None = None
    gain: float | None = None
    damping: float = 1.0
    normalize: bool = True
    far_field: float = 0.0
    far_time: float | None = None
    max_offset: float | None = None
    start_tolerance: float | None = None
    method: str = "incremental"
    resync_tol: float = 1e-12
    source: str = "exp"
    hole_factor: float = 2.0
    #: renamed (``footprint_sigma = footprint_radius / sqrt(2)``): giving it raises
    footprint_radius: dataclasses.InitVar[float | None] = None

    def __post_init__(self, footprint_radius) -> None:
        if footprint_radius is not None:
            reject_renamed({"footprint_radius": footprint_radius}, "SurfaceErgodicConfig")

    def replace(self, **options) -> SurfaceErgodicConfig:
        """A copy with ``options`` (field names) changed; a renamed one raises
        :class:`~heatfields.errors.RenamedArgumentError`, an unknown one InputError."""
        names = {f.name for f in dataclasses.fields(self)}
        reject_renamed({k: v for k, v in options.items() if k in RENAMED_ARGUMENTS}, "SurfaceErgodicController")
        bad = sorted(set(options) - names)
        if bad:
            raise InputError(f"unknown SurfaceErgodicController option(s) {bad}; the options are the fields of "
                             f"SurfaceErgodicConfig: {sorted(names)}")
        return dataclasses.replace(self, **options)


class SurfaceErgodicController(SurfaceController):
    """PC-HEDAC: ergodic coverage of a target distribution on a point cloud (Sec. 4.3).

    Preprocessing (once): the cloud's Laplacian and its first ``n_eigs`` eigenpairs
    (Eq. 4.15), the voxel index for neighbour queries, ``tau = beta h^2`` (Eq. 4.26).
    Each step costs ``O((footprint_neighbors + n_neighbors) x n_eigs)`` (module docstring).

    Construction: ``SurfaceErgodicController(cloud, target, config=None, *, basis=None,
    start=None, **options)``. The tuning options live in a :class:`SurfaceErgodicConfig`
    (``config``, default all defaults); each keyword in ``options`` is one of its fields and
    overrides it (``dataclasses.replace``), so ``SurfaceErgodicController(cloud, q, n_eigs=100)``
    and ``SurfaceErgodicController(cloud, q, SurfaceErgodicConfig(n_eigs=100))`` are the same
    controller. :attr:`config` is the configuration used (reusable for another controller).

    Args:
        cloud: a :class:`~heatfields.PointCloud` or ``(N, 3)`` points [m].
        target: ``(N,)`` target ``q >= 0`` (not all zero). Stored normalised to max 1.
        config: a :class:`SurfaceErgodicConfig` (its fields are the options below).
        basis: a precomputed :class:`~heatfields.diffusion.spectral.SpectralBasis` of this cloud
            (reuse one across controllers; computing it dominates the setup).
        start: start position ``(3,)`` [m] or point index (see :class:`SurfaceAgent`).

    Options (:class:`SurfaceErgodicConfig` fields):
        n_eigs: eigenpairs when ``basis`` is not given (default 200, at most N - 2).
        beta: diffusion time relative to the spacing, ``tau = beta h^2`` (Eq. 4.26). Default: the
            shortest time the truncated basis represents accurately, ``lam_max tau = 10``
            (the highest kept mode decays to ``exp(-10)``); a shorter one warns, because the
            truncated series rings and its spurious maxima trap the agent.
        n_neighbors: neighbourhood ``K`` of the tangent plane and the gradient fit (>= 10).
        footprint_sigma: standard deviation ``sigma`` [m] of the Gaussian footprint,
            ``exp(-d^2 / (2 sigma^2))``, i.e. ``r_a = 2 sigma^2`` (default ``sqrt(tau) / 2``, so
            that ``sqrt(r_a) = sqrt(tau / 2)`` is half the diffusion length ``sqrt(2 tau)``).
            The footprint must be comparable to the smallest feature the diffused field
            resolves, or covering a spot barely dents the field and the agent circles around
            the field's maximum. Renamed from ``footprint_radius`` (``= sqrt(2)
            footprint_sigma``); the old name raises :class:`~heatfields.errors.RenamedArgumentError`.
        footprint_neighbors: the footprint is applied to this many nearest points (default:
            the typical number of points within ``2 sqrt(2) footprint_sigma``, where the Gaussian has
            fallen to ``exp(-4)``).
        coverage_rate: coverage added per step at the footprint centre (Eq. 4.21 uses 1).
        dt, max_speed, damping, max_offset, start_tolerance: see :class:`SurfaceAgent`.
        normalize: drive with the gradient direction, ``a = gain grad u / |grad u|`` (default;
            constant-speed HEDAC agents as in the original HEDAC), or with the raw gradient
            ``a = gain grad u`` (Eq. 4.27 literally; the field, hence the push, decays
            exponentially away from the target, so the agent can stall far from it).
        gain: acceleration [m/s^2] per unit direction (default ``2 damping max_speed``, so the
            speed limit is the active bound) or, with ``normalize=False``, per unit gradient
            [m^2/s^2] (default 1).
        far_field, far_time: weight and relative diffusion time of a long-range component,
            ``u = Phi (exp(-lam tau) + far_field exp(-lam far_time tau)) Phi^T M s`` (default
            ``far_time tau = 1 / lam_1``: the slowest non-constant mode decays by ``e``). The heat
            kernel's tail falls like ``exp(-d^2 / 4 tau)``; once the remaining source is several
            diffusion lengths away, the field at the agent sinks below the truncated series'
            ringing and spurious maxima can trap the agent. A small smooth long-time component
            (e.g. ``far_field=0.05``; like the long memory of the non-stationary HEDAC field of
            Eq. 3.1) keeps a slope towards the remaining target there and barely changes the
            field near it. Default 0: the heat kernel of Eq. 4.25 alone. Same cost either way.
        method: "incremental" (default), "naive" (full spectral step every step) or "numpy"
            (pure-numpy reference step).
        resync_tol: relative round-off allowed in the running coefficients before they are
            recomputed exactly (the source shrinks by orders of magnitude as it is covered, so
            the running sum's absolute round-off would otherwise dominate; recomputations are
            rare, about one per factor ``eps / resync_tol`` of decay).
        source: "exp" (default): ``s = q exp(-p)`` (Eq. 2.27), which saturates: once the target
            is covered the source underflows and the agent is left with the truncated series'
            ringing. "residual": the normalised residual ``s = q / Q - p / P`` [1/m^2]
            (``Q = sum(m q)``, ``P = sum(m p)``), which depends on the coverage only through its
            distribution and so never decays: for long runs and open scans (module docstring,
            "Sources").
        hole_factor: see :class:`SurfaceAgent`.

    The default ``start`` is :func:`~heatfields.ergodic.surface.target_start`: on the piece of
    the cloud that holds most of the target (warns when some target lies on other pieces).

    Example:
        >>> ctrl = SurfaceErgodicController(cloud, q, n_eigs=100)      # doctest: +SKIP
        >>> run = ctrl.run(500, metric_every=50)
        >>> ctrl.metric(), ctrl.orientation()
    """

    def __init__(self, cloud, target, config: SurfaceErgodicConfig | None = None, *, basis=None, start=None,
                 **options):
        from ...diffusion.heat import diffusion_time
        from ...diffusion.spectral import SpectralBasis

        if config is not None and not isinstance(config, SurfaceErgodicConfig):
            raise InputError(f"config must be a SurfaceErgodicConfig, got {type(config).__name__}")
        cfg = (config or SurfaceErgodicConfig()).replace(**options)
        self.config = cfg
        self.cloud = as_cloud(cloud)
        N = self.cloud.n_points
        if cfg.method not in _METHODS:
            raise InputError(f"method must be one of {_METHODS}, got {cfg.method!r}")
        self.method = cfg.method
        self._mode = {"incremental": 0, "naive": 1, "numpy": -1}[cfg.method]
        q = validate_target(target, N)
        if basis is None:
            k = check_int(cfg.n_eigs, "n_eigs", minimum=2)
            if k > N - 2:
                raise InputError(
                    f"n_eigs={k} eigenpairs requested but a {N}-point cloud allows at most {N - 2}; "
                    "request fewer eigenpairs"
                )
            basis = SpectralBasis(laplacian(self.cloud), k)
        elif basis.n != N:
            raise InputError(f"basis has {basis.n} points but the cloud has {N}; build the basis from this cloud")
        self.basis = basis
        h = float(self.cloud.h)
        lam_max = float(basis.eigenvalues[-1])
        self.beta = default_beta(basis, h) if cfg.beta is None else check_positive(cfg.beta, "beta")
        self.tau = diffusion_time(self.cloud, self.beta)
        self.truncation = float(np.exp(-lam_max * self.tau))
        if self.truncation > 1e-3:
            warnings.warn(
                f"beta={self.beta:.3g} is short for {basis.k} eigenpairs: the highest kept mode decays only to "
                f"exp(-lam_k tau)={self.truncation:.2g}, so the truncated field rings (spurious maxima trap the agent). "
                f"Use beta >= {AUTO_DECAY / (lam_max * h * h):.3g} or more eigenpairs",
                HeatfieldsWarning,
                stacklevel=2,
            )
        self._init_footprint(cfg.footprint_sigma, cfg.footprint_neighbors, cfg.coverage_rate,
                             default_sigma=math.sqrt(self.tau) / 2.0)
        if cfg.source not in _SOURCES:
            raise InputError(f"source must be one of {_SOURCES}, got {cfg.source!r}")
        self.source_kind = cfg.source
        if self.source_kind == "residual" and self._mode == 0:
            self._mode = 2  # linear in p: incremental coverage coefficients (see _hedac_run)
        if start is None:
            start = target_start(self.cloud, q)
        self.agent = SurfaceAgent(self.cloud, start, n_neighbors=cfg.n_neighbors, dt=cfg.dt, max_speed=cfg.max_speed,
                                  damping=cfg.damping, max_offset=cfg.max_offset, start_tolerance=cfg.start_tolerance,
                                  search_neighbors=self.footprint_neighbors, hole_factor=cfg.hole_factor)
        self.h = self.agent.h
        self.normalize = bool(cfg.normalize)
        gain = cfg.gain
        if gain is None:
            # terminal speed gain / damping = 2 max_speed: the speed limit is the active bound
            gain = 2.0 * max(self.agent.damping, 1e-12) * self.agent.max_speed if self.normalize else 1.0
        self.gain = check_positive(gain, "gain")
        self.resync_tol = check_positive(cfg.resync_tol, "resync_tol")
        self._Phi = np.ascontiguousarray(basis.eigenvectors, dtype=np.float64)
        self.far_field = check_nonnegative(cfg.far_field, "far_field")
        lam = np.asarray(basis.eigenvalues)
        far_time = cfg.far_time
        if far_time is None:
            pos = lam[lam > 1e-9 * lam_max]
            # the slowest non-constant mode decays by exp(-1): long range, but still shaped
            far_time = max(1.0, 1.0 / (float(pos[0]) * self.tau)) if pos.size else 1.0
        self.far_time = check_positive(far_time, "far_time")
        self._decay = np.ascontiguousarray(np.exp(-lam * self.tau) + self.far_field * np.exp(-lam * self.far_time * self.tau))
        self._mass = np.ascontiguousarray(basis.mass, dtype=np.float64)
        self._q = np.zeros(N)
        self._qbar = np.zeros(N)
        self._p = np.zeros(N)
        self._s = np.zeros(N)
        self._c = np.zeros(basis.k)
        self._tcoef = np.zeros(basis.k)
        self._acc = np.zeros(3)
        self.n_steps = 0
        self.set_target(q)

    # -------------------------------------------------------------- parameters
    @property
    def _fparams(self) -> np.ndarray:
        a = self.agent
        return np.array([2.0 * self.footprint_sigma**2, a.dt, self.gain, a.damping, a.max_speed, a.max_offset,
                         self.coverage_rate, 1.0 if self.normalize else 0.0,
                         self.resync_tol / np.finfo(float).eps, float(_SOURCES.index(self.source_kind)),
                         a.hole_factor], dtype=np.float64)

    @property
    def dt(self) -> float:
        return self.agent.dt

    # -------------------------------------------------------------- replaceable inputs
    def set_target(self, target) -> None:
        """Replace the target ``q`` (vision update); the coverage is kept. ``O(N x n_eigs)``."""
        self._store_target(target)
        self._tcoef[:] = self._Phi.T @ self._qbar
        self.resync()

    def set_coverage(self, coverage) -> None:
        """Replace the coverage ``p`` (e.g. measured by a camera). ``O(N x n_eigs)``."""
        p = as_finite_array(coverage, "coverage", shape=(self.cloud.n_points,))
        if np.any(p < 0):
            raise InputError(f"coverage must be >= 0, got min {p.min():.3g}")
        self._p[:] = p
        self.resync()

    def resync(self) -> None:
        """Recompute ``s = q exp(-p)`` and ``c = Phi^T M s`` exactly; for the residual source, the
        coverage coefficients ``c = Phi^T M p`` and the coverage mass."""
        if self.source_kind == "residual":
            pm = self._mass * self._p
            self._c[:] = self._Phi.T @ pm
            self._acc[0] = 0.0
            self._acc[1] = float(np.sum(pm))
            return
        self._s[:] = self._q * np.exp(-self._p)
        ms = self._mass * self._s
        self._c[:] = self._Phi.T @ ms
        self._acc[0] = 0.0
        self._acc[1] = float(np.sum(ms))

    @property
    def resync_count(self) -> int:
        """Automatic exact resynchronisations of the coefficients so far (round-off control)."""
        return int(self._acc[2])

    # -------------------------------------------------------------- read-outs
    @property
    def source(self) -> np.ndarray:
        """Source (N,): ``q exp(-p)`` (Eq. 2.27) or the normalised residual ``q / Q - p / P``
        [1/m^2] (``source="residual"``)."""
        if self.source_kind == "residual":
            P = self._acc[1]
            return self._qbar / self._mass - (self._p / P if P > 0 else 0.0)
        return self._s.copy()

    @property
    def coefficients(self) -> np.ndarray:
        """Spectral coefficients ``Phi^T M s`` (n_eigs,) of the source, as maintained."""
        if self.source_kind == "residual":
            P = self._acc[1]
            return self._tcoef - (self._c / P if P > 0 else 0.0)
        return self._c.copy()

    def field(self, indices=None) -> np.ndarray:
        """Diffused field ``u = Phi (w * c)`` at ``indices`` (all points if None), with the
        spectral filter ``w = exp(-lam tau) + far_field exp(-lam far_time tau)``."""
        dc = self._decay * self.coefficients
        if indices is None:
            return self._Phi @ dc
        idx = self.cloud.check_indices(indices)
        return self._Phi[idx] @ dc

    @property
    def velocity(self) -> np.ndarray:
        return self.agent.v.copy()

    @property
    def normal(self) -> np.ndarray:
        return self.agent.normal

    def orientation(self) -> np.ndarray:
        """Target frame ``R_world_tool``, z = surface normal (see :meth:`SurfaceAgent.orientation`)."""
        return self.agent.orientation()

    def reset(self, start=None, velocity=None, clear_coverage: bool = True) -> None:
        """Move the agent to ``start`` and (by default) clear the coverage."""
        self.agent.reset(start, velocity)
        if clear_coverage:
            self._p[:] = 0.0
            self.n_steps = 0
        self.resync()

    # -------------------------------------------------------------- stepping
    def _advance(self, n: int, metric_every: int, traj, nrm, grad, met) -> int:
        """``n`` steps: one compiled loop for the numba methods, :func:`numpy_step` per step for
        ``method="numpy"``."""
        if self.method == "numpy":
            return super()._advance(n, metric_every, traj, nrm, grad, met)
        a = self.agent
        return int(_hedac_run(n, self._mode, a.x, a.v, a.K, self.footprint_neighbors, a._P,
                              a._normals, a.index.cell_start, a.index.cell_points, a.index.origin,
                              a.index.cell_size, a.index.dims, a.index.warm, self._Phi, self._decay,
                              self._mass, self._q, self._p, self._s, self._c, self._tcoef, self._acc,
                              self._fparams, metric_every, 0,
                              self._qbar, traj, nrm, grad, met, a._spacing))

    def _step(self, traj_row, nrm_row, grad_row) -> int:
        return numpy_step(self, traj_row, nrm_row, grad_row)

    def _after_run(self, guards: int) -> None:
        self.agent.guard_count += guards
        self.agent.locate(update=False)
