"""Closed-loop tactile exploration of a stiffness map (thesis Sec. 4.3.3, 4.4.1-4.4.2).

A simulated palpation: the agent moves on the phantom's point cloud; at every ``sample_every``-th
control step it probes the cloud point nearest to it and reads the ground-truth stiffness plus
Gaussian noise; every ``update_interval`` samples the heat-kernel GP absorbs the batch, and
the controller's target is replaced by the expected information density (Eq. 4.31) of the new
posterior (for the BO baseline: by the UCB acquisition). The run stops at the first of

* ``"rmse"``: the posterior-mean RMSE (Eq. 4.32) against the reference map drops below
  ``rmse_threshold`` (Table 4.1: 2 kPa);
* ``"time"``: ``max_time`` seconds of control time (Table 4.1: 400 s);
* ``"plateau"``: the *relative* ergodic metric varied by less than ``plateau_tol`` over the
  last ``plateau_window`` seconds and is below ``plateau_max`` (Sec. 4.4.2: 20 s, 1e-3, 0.3).

**Metric units of the stopping rule.** The library's metric (Eq. 3.14 with probability masses,
:func:`heatfields.ergodic.surface.coverage_ergodicity`) is ``|max(qbar - pbar, 0)|_2``; with no
coverage it equals ``|qbar|_2``, about ``1/sqrt(N_eff)`` (0.03-0.07 on the phantoms), so the
thesis's "below 0.3" holds from the first step. The rule therefore uses the metric divided by
its own no-coverage value against the same target, ``metric_rel = metric / |qbar|_2``, which is
1 before any coverage and 0 at perfect coverage: the scale on which the thesis's thresholds
read as "70 % of the target's mass gap closed, and changing by less than 0.1 % of it over
20 s". Both values are recorded (:attr:`ExplorationResult.metric`, ``metric_rel``). The
metric always compares the *cumulative* coverage of the whole run with the current target,
whatever the coverage policy below.

**Coverage across target updates** (``coverage_policy``). At every GP update the target is
replaced by a new EID (Eq. 4.31). The controller's own coverage is the ``p`` in its source
``q exp(-p)`` (Eq. 2.27); if it is kept across updates (``"keep"``) the regions visited before
stay suppressed whatever the new target says, the agent is driven by ``q`` only through
``log q - p``, and alpha barely changes where it samples (measured on the dimple phantom: 3.4 %
of samples on the inclusions at alpha 0, 7.4 % at 0.8). The thesis describes the EID as the
*target for the ergodic controller* recomputed from each posterior (Sec. 4.3.3) and shows the
agent dwelling on high-stiffness regions for large alpha (Fig. 4.3); its Eq. 4.31 already
contains the memory of the samples, through the posterior variance ``sigma`` (the exploration
term) and the mean. Counting the same samples a second time in ``p`` is what flattens the
effect of alpha. Clearing it at each update (``"reset"``) makes each batch a fresh ergodic
search of the current EID; the mean term then keeps a fixed share alpha of the target on the
inclusions however well they are known, and for alpha >= 0.4 the agent stays there (quick
dimple, 4 runs: no run converges to 2 kPa in 400 s; 3.9 % -> 80 % of samples on the
inclusions). The default, ``"decay"``, multiplies the coverage by ``coverage_decay`` = 0.5 at
each update: a memory with a half-life of one batch, so the agent does not return at once to
what it has just covered, while the new target dominates within a few updates (share of
samples on the inclusions 3.5 % -> 13 % -> 48 % -> 64 % -> 71 % for alpha 0, 0.2, ..., 0.8).
The policy is applied through
the controller's public ``coverage`` / ``set_coverage``; controllers without a coverage-driven
command (local BO, which forgets its visited set at every acquisition update anyway, and the
UV-map SMC, whose statistics live in the UV map) are not affected.

**GP kernel** (``gp_kernel``). ``"full"`` (default) uses every eigenpair of the cloud
Laplacian (:class:`~heatfields.estimation.gp.DenseBasis`, the table form): the kernel then is
the discrete heat kernel and the posterior stays at its prior away from the data. The
``"truncated"`` kernel of ``n_eigs`` pairs is a weight-space model: on the 3,000-point phantom
at the thesis's 5 mm lengthscale with 300 pairs (last weight 0.02, kernel error 3 % in
Frobenius norm) 1,000 samples on one inclusion move the mean 6 lengthscales away by up to 38 kPa
(full kernel: 0.001 kPa). The same GP serves every method.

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
from .gp import DenseBasis, HeatKernelGP, expected_information_density, rmse

__all__ = ["ExplorationConfig", "ExplorationResult", "TactileProbe", "explore", "make_controller",
           "asymptotic_reference", "METHODS", "COVERAGE_POLICIES", "leave_one_out_rmse", "high_region",
           "plateau_time"]

METHODS = ("hedac", "smc_poly", "smc_exp", "uv_smc", "bo")
COVERAGE_POLICIES = ("reset", "decay", "keep")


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
        plateau_window [s], plateau_tol, plateau_max: the metric-plateau rule, on the relative
            metric (module docstring; the thesis's 20 s, 1e-3, 0.3).
        coverage_policy: "reset", "decay" or "keep" (module docstring); coverage_decay: the
            factor of "decay" in [0, 1).
        source: PC-HEDAC's source term, "exp" (``q exp(-p)``, Eq. 2.27) or "residual" (the
            normalised residual ``q / Q - p / P`` of the authors' notebook; with "keep" the
            run's time share on a region follows the target's share, see the module docstring).
        gp_kernel: "full" (all eigenpairs, table form) or "truncated" (``n_eigs`` pairs, form
            ``gp_form``).
        noise_std: measurement noise [kPa].
        lengthscale [m], signal_variance [kPa^2], noise_variance [kPa^2] (None: ``noise_std^2``),
        prior_mean, mean_offset, gp_form: the GP (Table A.2: lengthscale 5 mm, signal variance
            1, prior mean rule ``1.1 k_min``).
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
    coverage_policy: str = "decay"
    coverage_decay: float = 0.5
    source: str = "exp"
    gp_kernel: str = "full"
    noise_std: float = 0.5
    lengthscale: float = 0.005
    signal_variance: float = 1.0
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
        if self.coverage_policy not in COVERAGE_POLICIES:
            raise InputError(f"coverage_policy must be one of {COVERAGE_POLICIES}, got {self.coverage_policy!r}")
        d = check_nonnegative(self.coverage_decay, "coverage_decay")
        if d >= 1:
            raise InputError(f"coverage_decay must lie in [0, 1), got {self.coverage_decay!r}")
        if self.source not in ("exp", "residual"):
            raise InputError(f"source must be 'exp' or 'residual', got {self.source!r}")
        if self.gp_kernel not in ("full", "truncated"):
            raise InputError(f"gp_kernel must be 'full' or 'truncated', got {self.gp_kernel!r}")
        check_positive(self.plateau_window, "plateau_window")
        check_nonnegative(self.plateau_tol, "plateau_tol")
        check_positive(self.plateau_max, "plateau_max")
        return self


@dataclass
class ExplorationResult:
    """Outcome of :func:`explore`. Arrays are sampled at every GP update.

    Attributes:
        times: ``(m,)`` control time [s]; rmse: ``(m,)`` [kPa] against the reference map (see
            the module docstring); rmse_truth: ``(m,)`` against the raw ground truth; metric:
            ``(m,)`` ergodic metric (Eq. 3.14, the run's cumulative coverage vs the current
            target); metric_rel: ``(m,)`` the metric over its no-coverage value (the plateau
            rule's units); n_samples: ``(m,)``; share_high: fraction of the samples on the
            high region :func:`high_region` of the ground truth (the inclusions).
        plateau_time: [s] the first update at which the plateau condition held (whether or
            not "plateau" is a stop rule; NaN if never); maps: ``(m, N)`` posterior means at
            every update when ``explore(..., record_maps=True)``, else None.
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
    metric_rel: np.ndarray = field(default_factory=lambda: np.zeros(0))
    share_high: float = float("nan")
    plateau_time: float = float("nan")
    maps: np.ndarray | None = None

    @property
    def final_rmse(self) -> float:
        return float(self.rmse[-1]) if self.rmse.size else float("nan")

    @property
    def final_metric(self) -> float:
        return float(self.metric[-1]) if self.metric.size else float("nan")

    def summary(self) -> dict:
        return {"stop_reason": self.stop_reason, "t_stop": self.t_stop, "final_rmse": self.final_rmse,
                "final_rmse_truth": float(self.rmse_truth[-1]) if self.rmse_truth.size else float("nan"),
                "final_metric": self.final_metric,
                "final_metric_rel": float(self.metric_rel[-1]) if self.metric_rel.size else float("nan"),
                "share_high": self.share_high, "plateau_time": self.plateau_time,
                "n_samples": int(self.samples.size)}


def make_controller(method: str, cloud, basis, target, cfg: ExplorationConfig, start=None):
    """The controller of ``method`` with the agent/footprint settings of ``cfg``."""
    from ..ergodic.surface import SurfaceErgodicController
    from ..ergodic.surface_baselines import EigenSMCController, UVSMCController
    from .bo import LocalBOController

    common = dict(dt=cfg.dt, max_speed=cfg.max_speed, coverage_rate=cfg.coverage_rate, start=start)
    if method == "hedac":
        return SurfaceErgodicController(cloud, target, basis=basis, beta=cfg.beta, n_neighbors=cfg.n_neighbors,
                                        footprint_sigma=cfg.footprint_sigma, source=cfg.source, **common)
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


def high_region(truth, fraction: float = 0.1) -> np.ndarray:
    """``(N,)`` bool: points whose value exceeds the minimum by more than ``fraction`` of the
    range (on the phantoms: the inclusions, about 4 % of the dimple's surface)."""
    q = as_finite_array(truth, "truth")
    return q > q.min() + fraction * float(np.ptp(q))


def asymptotic_reference(gp: HeatKernelGP, truth) -> np.ndarray:
    """The posterior mean of ``gp``'s model after a sample of ``truth`` at every cloud point
    (with ``gp``'s noise variance; the GP's own form, one batch): the best map this GP
    converges to."""
    ref = HeatKernelGP(gp.basis, lengthscale=gp.lengthscale, signal_variance=gp.signal_variance,
                       noise_variance=gp.noise_variance,
                       prior_mean=gp._fixed_mean if gp._fixed_mean is not None else "min_offset",
                       mean_offset=gp.mean_offset, form=gp.form)
    ref.add(np.arange(gp.n), as_finite_array(truth, "truth", shape=(gp.n,)))
    return ref.mean


def leave_one_out_rmse(final_maps, maps=None) -> np.ndarray:
    """Leave-one-out reconstruction error (Eq. 4.33-4.34).

    The reference of run ``k`` is the mean of the *other* runs' final maps,
    ``q_GT^(-k) = sum_{j != k} q_j(t_f) / (K - 1)``, and its error ``RMSE_k = sqrt(|q_k -
    q_GT^(-k)|^2 / N)``.

    Args:
        final_maps: ``(K, N)`` final maps of ``K >= 2`` runs on the same cloud.
        maps: optional ``(K, N)`` maps to score against those references (default: the final
            maps themselves; pass e.g. the maps at the stopping time).

    Returns ``(K,)`` RMSEs.
    """
    Q = as_finite_array(final_maps, "final_maps")
    if Q.ndim != 2 or Q.shape[0] < 2:
        raise InputError(f"final_maps must be (K, N) with K >= 2 runs, got shape {Q.shape}")
    X = Q if maps is None else as_finite_array(maps, "maps", shape=Q.shape)
    K = Q.shape[0]
    ref = (Q.sum(axis=0)[None, :] - Q) / (K - 1)
    return np.sqrt(np.mean((X - ref) ** 2, axis=1))


def _plateau_holds(times, metric_rel, window: float, tol: float, max_value: float) -> bool:
    """The plateau condition at the last entry: over the last ``window`` seconds (at least two
    entries, the series at least ``window`` long) the relative metric varied by less than
    ``tol`` and its last value is below ``max_value``."""
    t = float(times[-1])
    if t < window - 1e-9:
        return False
    tt = np.asarray(times)
    win = np.asarray(metric_rel)[tt >= t - window - 1e-9]
    return bool(win.size >= 2 and float(win.max() - win.min()) < tol and metric_rel[-1] < max_value)


def plateau_time(times, metric_rel, window: float = 20.0, tol: float = 1e-3, max_value: float = 0.3) -> float:
    """First time [s] at which the plateau rule of Sec. 4.4.2 holds on a recorded relative
    metric series (the rule :func:`explore` applies online; NaN if it never holds).

    Args:
        times: ``(m,)`` update times [s]; metric_rel: ``(m,)`` relative metric at those times.
        window: sliding window [s] (thesis: 20); tol: largest variation over it (1e-3);
        max_value: the metric must be below it (0.3).
    """
    t = as_finite_array(times, "times")
    m = as_finite_array(metric_rel, "metric_rel", shape=t.shape)
    for i in range(t.size):
        if _plateau_holds(t[: i + 1], m[: i + 1], window, tol, max_value):
            return float(t[i])
    return float("nan")


def explore(cloud, truth, config: ExplorationConfig | None = None, *, basis=None, rng=None, start=None,
            gp: HeatKernelGP | None = None, reference=None, gp_basis=None,
            record_maps: bool = False, on_update=None) -> ExplorationResult:
    """Simulate closed-loop tactile exploration of ``truth`` on ``cloud`` (module docstring).

    Args:
        cloud: the phantom's :class:`~heatfields.PointCloud`.
        truth: ``(N,)`` ground-truth stiffness [kPa] (e.g.
            :func:`heatfields.geometry.shapes.phantom_stiffness`).
        config: :class:`ExplorationConfig` (default settings when None).
        basis: a precomputed :class:`~heatfields.diffusion.spectral.SpectralBasis` (the
            spectral controllers' basis, and the GP's when ``gp_kernel="truncated"``; compute it
            once for many runs).
        rng: generator or seed (start point when ``start`` is None, measurement noise).
        start: start point index or position; default a random cloud point.
        gp: a fresh :class:`HeatKernelGP` to use instead of building one from ``config``.
        reference: a precomputed reference map ``(N,)`` (else from ``config.reference``; pass
            it when running many explorations of the same phantom).
        gp_basis: a precomputed :class:`~heatfields.estimation.gp.DenseBasis` for
            ``gp_kernel="full"`` (computed, ``O(N^3)``, when None).
        record_maps: keep the posterior mean of every update (``result.maps``; for the
            leave-one-out error at the stopping time, Eq. 4.34).
        on_update: optional ``on_update(time [s], rmse [kPa])`` called after every GP update
            (progress reporting).
    """
    from ..diffusion.spectral import SpectralBasis
    from ..ergodic.surface import coverage_ergodicity

    cfg = (config or ExplorationConfig()).validate()
    gen = as_rng(rng)
    N = cloud.n_points
    q_true = as_finite_array(truth, "truth", shape=(N,))
    if basis is None:
        basis = SpectralBasis(laplacian(cloud), min(cfg.n_eigs, N - 2))
    if gp is None:
        nv = cfg.noise_variance if cfg.noise_variance is not None else max(cfg.noise_std**2, 1e-6)
        if cfg.gp_kernel == "full":
            gb, form = (DenseBasis(laplacian(cloud)) if gp_basis is None else gp_basis), "table"
        else:
            gb, form = basis, cfg.gp_form
        gp = HeatKernelGP(gb, cloud=cloud, lengthscale=cfg.lengthscale, signal_variance=cfg.signal_variance,
                          noise_variance=nv, prior_mean=cfg.prior_mean, mean_offset=cfg.mean_offset, form=form,
                          table_max_points=N)
    else:
        gp.reset()
    probe = TactileProbe(q_true, cfg.noise_std)
    if reference is None:
        reference = asymptotic_reference(gp, q_true) if cfg.reference == "asymptotic" else q_true
    ref_map = as_finite_array(reference, "reference", shape=(N,))
    mass = np.asarray(laplacian(cloud).mass)
    high = high_region(q_true)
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
    policy_applies = hasattr(ctrl, "set_coverage") and not is_bo
    steps = cfg.update_interval * cfg.sample_every
    n_max = int(math.ceil(cfg.max_time / cfg.dt / steps))
    times, errs, errs_truth, mets, rels, ns, trajs, samples = [], [], [], [], [], [], [], []
    p_cum = np.zeros(N)  # the run's cumulative coverage (the metric's), whatever the policy
    p_start = ctrl.coverage
    maps: list = []
    t_plateau = float("nan")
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
        p_now = ctrl.coverage
        p_cum += p_now - p_start
        if is_bo:
            ctrl.set_target(ucb_acquisition(mu, var, cfg.bo_kappa))
            ctrl.set_metric_target(target)
        else:
            ctrl.set_target(target)
        if policy_applies and cfg.coverage_policy != "keep":
            ctrl.set_coverage(np.zeros(N) if cfg.coverage_policy == "reset" else cfg.coverage_decay * p_now)
        p_start = ctrl.coverage
        qm = target * mass
        qbar = qm / float(qm.sum())
        met = coverage_ergodicity(qbar, p_cum, mass)
        t = ctrl.time
        times.append(t)
        errs.append(rmse(mu, ref_map))
        errs_truth.append(rmse(mu, q_true))
        mets.append(met)
        rels.append(met / float(np.linalg.norm(qbar)))
        ns.append(gp.n_samples)
        if record_maps:
            maps.append(mu)
        if on_update is not None:
            on_update(t, errs[-1])
        if math.isnan(t_plateau) and _plateau_holds(times, rels, cfg.plateau_window, cfg.plateau_tol,
                                                    cfg.plateau_max):
            t_plateau = t
        if "rmse" in cfg.stop_rules and errs[-1] < cfg.rmse_threshold:
            reason = "rmse"
            break
        if "plateau" in cfg.stop_rules and not math.isnan(t_plateau):
            reason = "plateau"
            break
        if t >= cfg.max_time - 1e-9:
            reason = "time"
            break
    all_samples = np.concatenate(samples) if samples else np.zeros(0, dtype=np.int64)
    return ExplorationResult(
        times=np.asarray(times), rmse=np.asarray(errs), rmse_truth=np.asarray(errs_truth), metric=np.asarray(mets),
        n_samples=np.asarray(ns),
        stop_reason=reason, t_stop=float(times[-1]) if times else 0.0, estimate=gp.mean, variance=gp.variance,
        trajectory=np.vstack(trajs) if trajs else np.zeros((0, 3)), samples=all_samples, config=asdict(cfg),
        metric_rel=np.asarray(rels), share_high=float(np.mean(high[all_samples])) if all_samples.size else float("nan"),
        plateau_time=t_plateau, maps=np.asarray(maps) if record_maps else None,
    )
