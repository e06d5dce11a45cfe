"""Closed-loop tactile exploration of a stiffness map (thesis Sec. 4.3.3, 4.4.1-4.4.2).

A simulated palpation: the agent moves on the phantom's point cloud; at every ``sample_every``-th
control step it probes the cloud point nearest to it and reads the ground-truth stiffness plus
Gaussian noise; every ``update_interval`` samples the heat-kernel GP absorbs the batch, and
the controller's target is replaced by the expected information density (Eq. 4.31) of the new
posterior (for the BO baseline: by the UCB acquisition). The run stops at the first of

* ``"rmse"``: the posterior-mean RMSE (Eq. 4.32) against the reference map drops below
  ``rmse_threshold`` (Table 4.1: 2 kPa);
* ``"time"``: ``max_time`` seconds of control time (Table 4.1: 400 s);
* ``"plateau"``: the ergodic metric varied by less than ``plateau_tol`` over the last
  ``plateau_window`` seconds and is below ``plateau_max`` (Sec. 4.4.2: 20 s, 1e-3, 0.3; the
  absolute values refer to the thesis' metric scale, set them for this library's convention).

**Reference map.** A GP with a truncated heat kernel cannot represent features finer than its
lengthscale and basis (the phantom's 1 mm wide U lesion, the 2 mm edge of the flat
inclusion): with the default phantom and 300 eigenpairs even a sample at every point leaves an
RMSE of about 2.5 kPa against the raw map. ``reference="asymptotic"`` (default) therefore
measures the RMSE against the *asymptotic reconstruction*, the posterior mean after a
noise-free sample at every cloud point, as the thesis does for its real phantoms (Eq. 4.33:
the ground truth is the converged reconstruction); ``reference="truth"`` uses the raw map.
Both RMSEs are recorded.

Methods: "hedac" (PC-HEDAC), "smc_poly" / "smc_exp" (Laplacian-eigenbasis SMC), "uv_smc" (PCA
UV-map SMC) and "bo" (local BO). All use the same agent, speed limit, footprint, GP and batch.
"""

from __future__ import annotations

import math
from dataclasses import InitVar, asdict, dataclass, field

import numpy as np

from .._validation import as_finite_array, as_rng, check_int, check_nonnegative, check_positive
from ..errors import InputError
from ..operators import laplacian
from .gp import HeatKernelGP, expected_information_density, rmse

__all__ = ["ExplorationConfig", "ExplorationResult", "TactileProbe", "explore", "make_controller",
           "asymptotic_reference", "METHODS"]

METHODS = ("hedac", "smc_poly", "smc_exp", "uv_smc", "bo")


@dataclass
class TactileProbe:
    """Simulated stiffness measurement: ``y = truth[i] + N(0, noise_std^2)`` at cloud point ``i``.

    Attributes:
        truth: ``(N,)`` ground-truth stiffness [kPa].
        noise_std: measurement noise standard deviation [kPa].
    """

    truth: np.ndarray
    noise_std: float = 0.5

    def measure(self, indices, rng) -> np.ndarray:
        idx = np.asarray(indices, dtype=np.int64)
        noise = rng.normal(0.0, self.noise_std, idx.shape) if self.noise_std > 0 else 0.0
        return self.truth[idx] + noise


@dataclass
class ExplorationConfig:
    """Settings of :func:`explore` (defaults: the thesis' simulation where it gives them).

    Attributes:
        method: one of :data:`METHODS`.
        alpha: exploitation weight of the EID target (Eq. 4.31; thesis choice 0.6).
        update_interval: samples per GP batch update (thesis: 50).
        sample_every: control steps per tactile sample.
        dt: control period [s]; max_speed: speed limit [m/s].
        max_time: time budget [s] (400); rmse_threshold: [kPa] (2).
        stop_rules: active stopping rules, a subset of ("rmse", "time", "plateau").
        plateau_window [s], plateau_tol, plateau_max: the metric-plateau rule.
        noise_std: measurement noise [kPa].
        lengthscale [m], signal_variance [kPa^2], noise_variance [kPa^2] (None: ``noise_std^2``),
        prior_mean, mean_offset, gp_form: the GP (Table A.2 lengthscale, prior mean rule).
        n_eigs: eigenpairs of the basis when none is given.
        beta, footprint_sigma, coverage_rate, n_neighbors: the controller (None: defaults;
            ``footprint_sigma`` is the Gaussian footprint's standard deviation [m]).
        bo_kappa, bo_radius: UCB weight and local radius [m] of the BO baseline.
        smc_gamma: rate of the exponential SMC weighting.
        reference: "asymptotic" or "truth" (the map the RMSE is measured against).
    """

    method: str = "hedac"
    alpha: float = 0.6
    update_interval: int = 50
    sample_every: int = 1
    dt: float = 0.1
    max_speed: float = 0.01
    max_time: float = 400.0
    rmse_threshold: float = 2.0
    stop_rules: tuple = ("rmse", "time")
    plateau_window: float = 20.0
    plateau_tol: float = 1e-3
    plateau_max: float = 0.3
    noise_std: float = 0.5
    lengthscale: float = 0.005
    signal_variance: float = 400.0
    noise_variance: float | None = None
    prior_mean: object = "min_offset"
    mean_offset: float = 0.1
    gp_form: str = "lowrank"
    n_eigs: int = 300
    beta: float | None = None
    footprint_sigma: float | None = None
    coverage_rate: float = 0.2
    n_neighbors: int = 32
    bo_kappa: float = 2.0
    bo_radius: float | None = None
    smc_gamma: float = 0.3
    reference: str = "asymptotic"
    #: renamed (``footprint_sigma = footprint_radius / sqrt(2)``): giving it raises
    footprint_radius: InitVar[float | None] = None

    def __post_init__(self, footprint_radius) -> None:
        if footprint_radius is not None:
            from ..ergodic.surface import reject_renamed

            reject_renamed({"footprint_radius": footprint_radius}, "ExplorationConfig")

    def validate(self) -> ExplorationConfig:
        if self.method not in METHODS:
            raise InputError(f"method must be one of {METHODS}, got {self.method!r}")
        a = check_nonnegative(self.alpha, "alpha")
        if a > 1:
            raise InputError(f"alpha must lie in [0, 1], got {self.alpha!r}")
        check_int(self.update_interval, "update_interval", minimum=1)
        check_int(self.sample_every, "sample_every", minimum=1)
        check_positive(self.dt, "dt")
        check_positive(self.max_speed, "max_speed")
        check_positive(self.max_time, "max_time")
        check_nonnegative(self.rmse_threshold, "rmse_threshold")
        if self.reference not in ("asymptotic", "truth"):
            raise InputError(f"reference must be 'asymptotic' or 'truth', got {self.reference!r}")
        bad = set(self.stop_rules) - {"rmse", "time", "plateau"}
        if bad:
            raise InputError(f"unknown stop rules {sorted(bad)}; choose from 'rmse', 'time', 'plateau'")
        check_nonnegative(self.noise_std, "noise_std")
        return self


@dataclass
class ExplorationResult:
    """Outcome of :func:`explore`. Arrays are sampled at every GP update.

    Attributes:
        times: ``(m,)`` control time [s]; rmse: ``(m,)`` [kPa] against the reference map (see
            the module docstring); rmse_truth: ``(m,)`` against the raw ground truth; metric:
            ``(m,)`` ergodic metric (Eq. 3.14, coverage vs the current target); n_samples: ``(m,)``.
        stop_reason: "rmse", "time" or "plateau"; t_stop: [s].
        estimate: ``(N,)`` final posterior mean [kPa]; variance: ``(N,)`` [kPa^2].
        trajectory: ``(n, 3)`` agent positions [m] (every control step).
        samples: ``(n_samples,)`` probed cloud indices.
        config: the configuration as a dict.
    """

    times: np.ndarray
    rmse: np.ndarray
    rmse_truth: np.ndarray
    metric: np.ndarray
    n_samples: np.ndarray
    stop_reason: str
    t_stop: float
    estimate: np.ndarray
    variance: np.ndarray
    trajectory: np.ndarray
    samples: np.ndarray
    config: dict = field(default_factory=dict)

    @property
    def final_rmse(self) -> float:
        return float(self.rmse[-1]) if self.rmse.size else float("nan")

    @property
    def final_metric(self) -> float:
        return float(self.metric[-1]) if self.metric.size else float("nan")

    def summary(self) -> dict:
        return {"stop_reason": self.stop_reason, "t_stop": self.t_stop, "final_rmse": self.final_rmse,
                "final_rmse_truth": float(self.rmse_truth[-1]) if self.rmse_truth.size else float("nan"),
                "final_metric": self.final_metric, "n_samples": int(self.samples.size)}


def make_controller(method: str, cloud, basis, target, cfg: ExplorationConfig, start=None):
    """The controller of ``method`` with the agent/footprint settings of ``cfg``."""
    from ..ergodic.surface import SurfaceErgodicController
    from ..ergodic.surface_baselines import EigenSMCController, UVSMCController
    from .bo import LocalBOController

    common = dict(dt=cfg.dt, max_speed=cfg.max_speed, coverage_rate=cfg.coverage_rate, start=start)
    if method == "hedac":
        return SurfaceErgodicController(cloud, target, basis=basis, beta=cfg.beta, n_neighbors=cfg.n_neighbors,
                                        footprint_sigma=cfg.footprint_sigma, **common)
    # the baselines use PC-HEDAC's footprint so that coverage and metric mean the same thing
    ref_fp = cfg.footprint_sigma
    if ref_fp is None:
        from ..ergodic.surface import default_footprint_sigma

        ref_fp = default_footprint_sigma(cloud, basis, cfg.beta)
    if method in ("smc_poly", "smc_exp"):
        return EigenSMCController(cloud, target, basis=basis, weighting=method[4:], gamma=cfg.smc_gamma,
                                  n_neighbors=cfg.n_neighbors, footprint_sigma=ref_fp, **common)
    if method == "uv_smc":
        return UVSMCController(cloud, target, footprint_sigma=ref_fp, **common)
    if method == "bo":
        return LocalBOController(cloud, radius=cfg.bo_radius, footprint_sigma=ref_fp, n_neighbors=cfg.n_neighbors,
                                 **common)
    raise InputError(f"method must be one of {METHODS}, got {method!r}")


def asymptotic_reference(gp: HeatKernelGP, truth) -> np.ndarray:
    """The posterior mean of ``gp``'s model after a noise-free sample of ``truth`` at every cloud
    point (weight-space solve, ``O(N n_eigs^2)``): the best map this GP can converge to."""
    ref = HeatKernelGP(gp.basis, lengthscale=gp.lengthscale, signal_variance=gp.signal_variance,
                       noise_variance=gp.noise_variance,
                       prior_mean=gp._fixed_mean if gp._fixed_mean is not None else "min_offset",
                       mean_offset=gp.mean_offset, form="lowrank")
    ref.add(np.arange(gp.n), as_finite_array(truth, "truth", shape=(gp.n,)))
    return ref.mean


def explore(cloud, truth, config: ExplorationConfig | None = None, *, basis=None, rng=None, start=None,
            gp: HeatKernelGP | None = None, reference=None) -> ExplorationResult:
    """Simulate closed-loop tactile exploration of ``truth`` on ``cloud`` (module docstring).

    Args:
        cloud: the phantom's :class:`~heatfields.PointCloud`.
        truth: ``(N,)`` ground-truth stiffness [kPa] (e.g.
            :func:`heatfields.geometry.shapes.phantom_stiffness`).
        config: :class:`ExplorationConfig` (default settings when None).
        basis: a precomputed :class:`~heatfields.diffusion.spectral.SpectralBasis` (shared by the
            GP and the spectral controllers; compute it once for many runs).
        rng: generator or seed (start point when ``start`` is None, measurement noise).
        start: start point index or position; default a random cloud point.
        gp: a fresh :class:`HeatKernelGP` to use instead of building one from ``config``.
        reference: a precomputed reference map ``(N,)`` (else from ``config.reference``; pass
            it when running many explorations of the same phantom).
    """
    from ..diffusion.spectral import SpectralBasis

    cfg = (config or ExplorationConfig()).validate()
    gen = as_rng(rng)
    N = cloud.n_points
    q_true = as_finite_array(truth, "truth", shape=(N,))
    if basis is None:
        basis = SpectralBasis(laplacian(cloud), min(cfg.n_eigs, N - 2))
    if gp is None:
        nv = cfg.noise_variance if cfg.noise_variance is not None else max(cfg.noise_std**2, 1e-6)
        gp = HeatKernelGP(basis, cloud=cloud, lengthscale=cfg.lengthscale, signal_variance=cfg.signal_variance,
                          noise_variance=nv, prior_mean=cfg.prior_mean, mean_offset=cfg.mean_offset, form=cfg.gp_form)
    else:
        gp.reset()
    probe = TactileProbe(q_true, cfg.noise_std)
    if reference is None:
        reference = asymptotic_reference(gp, q_true) if cfg.reference == "asymptotic" else q_true
    ref_map = as_finite_array(reference, "reference", shape=(N,))
    if start is None:
        start = int(gen.integers(N))
    mu, var = gp.predict()
    target = expected_information_density(mu, np.sqrt(var), cfg.alpha)
    ctrl = make_controller(cfg.method, cloud, basis, target, cfg, start=start)
    is_bo = cfg.method == "bo"
    if is_bo:
        from .bo import ucb_acquisition

        ctrl.set_target(ucb_acquisition(mu, var, cfg.bo_kappa))
        ctrl.set_metric_target(target)
    steps = cfg.update_interval * cfg.sample_every
    n_max = int(math.ceil(cfg.max_time / cfg.dt / steps))
    times, errs, errs_truth, mets, ns, trajs, samples = [], [], [], [], [], [], []
    reason = "time"
    for _ in range(n_max):
        run = ctrl.run(steps)
        trajs.append(run.positions)
        contacts = run.positions[cfg.sample_every - 1 :: cfg.sample_every]
        _, idx = cloud.nearest(contacts)
        gp.add(idx, probe.measure(idx, gen))
        samples.append(idx)
        mu, var = gp.predict()
        target = expected_information_density(mu, np.sqrt(var), cfg.alpha)
        if is_bo:
            ctrl.set_target(ucb_acquisition(mu, var, cfg.bo_kappa))
            ctrl.set_metric_target(target)
        else:
            ctrl.set_target(target)
        t = ctrl.time
        times.append(t)
        errs.append(rmse(mu, ref_map))
        errs_truth.append(rmse(mu, q_true))
        mets.append(ctrl.metric())
        ns.append(gp.n_samples)
        if "rmse" in cfg.stop_rules and errs[-1] < cfg.rmse_threshold:
            reason = "rmse"
            break
        if "plateau" in cfg.stop_rules and t >= cfg.plateau_window:
            tt = np.asarray(times)
            win = np.asarray(mets)[tt >= t - cfg.plateau_window - 1e-9]
            if win.size >= 2 and float(win.max() - win.min()) < cfg.plateau_tol and mets[-1] < cfg.plateau_max:
                reason = "plateau"
                break
        if t >= cfg.max_time - 1e-9:
            reason = "time"
            break
    return ExplorationResult(
        times=np.asarray(times), rmse=np.asarray(errs), rmse_truth=np.asarray(errs_truth), metric=np.asarray(mets),
        n_samples=np.asarray(ns),
        stop_reason=reason, t_stop=float(times[-1]) if times else 0.0, estimate=gp.mean, variance=gp.variance,
        trajectory=np.vstack(trajs) if trajs else np.zeros((0, 3)), samples=np.concatenate(samples) if samples else
        np.zeros(0, dtype=np.int64), config=asdict(cfg),
    )
