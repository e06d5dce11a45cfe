"""Closed-loop execution of local action primitives (Eq. 6.7) and trajectory statistics."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .._validation import as_finite_array, as_rng, check_int, check_positive
from ..errors import InputError
from ..fields.scene import numba_threads
from .primitives import LocalPrimitive, Observation

__all__ = ["Trajectory", "rollout", "trajectory_stats", "express_in_frames", "numba_threads", "start_position"]


def start_position(field, progress: float, height: float) -> np.ndarray:
    """A start point ``(3,)`` [m] ``height`` above a surface point at the given progress
    level of ``field`` (an :class:`~heatfields.fields.OrientationField`): among the points
    whose progress is within 0.02 of it, the one whose normal points most directly away from
    the centroid (the outer side of a bent object; deterministic). On an open scan only the
    candidates at least half as far from the open boundary as the farthest one compete, so the
    tool does not start over (or past) the scan's rim."""
    from .._validation import check_nonnegative

    h = check_nonnegative(height, "height")
    p = field.progress
    cand = np.flatnonzero(np.abs(p - progress) < 0.02)
    if cand.size == 0:
        cand = np.array([int(np.argmin(np.abs(p - progress)))])
    P = field.cloud.points
    rim = np.flatnonzero(field.cloud.boundary)
    if rim.size and cand.size > 1:
        from ..spatial import KDTree

        d_rim, _ = KDTree(P[rim]).query(P[cand], k=1)
        cand = cand[d_rim >= 0.5 * d_rim.max()]
    n = field.cloud.normals[cand]
    d = P[cand] - P.mean(axis=0)
    score = np.einsum("ij,ij->i", n, d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12))
    i = int(cand[np.argmax(score)])
    return P[i] + h * field.cloud.normals[i]


@dataclass
class Trajectory:
    """A closed-loop run.

    Attributes:
        positions: ``(T + 1, 3)`` tool positions [m] (the start included).
        frames: ``(T, 3, 3)`` local frames used at each step (latched ones included).
        actions: ``(T, 3)`` local actions ``a_t``.
        distance: ``(T,)`` signed surface distance [m] at each step.
        progress: ``(T,)`` geodesic progress at each step.
        phases: ``(T,)`` phase name at each step (the phase the action was taken in).
        events: ``[(step, phase), ...]`` phase changes.
        step: step length ``delta`` [m].
        done: the primitive finished (else it ran out of steps or lost contact).
        elapsed: wall time of the loop [s] (field queries included).
        status: "done", "lost_contact" (the surface distance stayed off its commanded value
            during a tracking phase: see :func:`rollout`), "stalled" (the tool oscillated in
            place) or "max_steps".
        message: one line saying why the run ended (empty when done).
    """

    positions: np.ndarray
    frames: np.ndarray
    actions: np.ndarray
    distance: np.ndarray
    progress: np.ndarray
    phases: list
    events: list
    step: float
    done: bool
    elapsed: float
    name: str = ""
    status: str = "done"
    message: str = ""

    @property
    def n_steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def rate_hz(self) -> float:
        """Control steps per second of wall time."""
        return self.n_steps / self.elapsed if self.elapsed > 0 else float("inf")

    @property
    def velocities(self) -> np.ndarray:
        """``(T, 3)`` world displacement per step divided by the step length (dimensionless)."""
        return np.diff(self.positions, axis=0) / self.step

    def mask(self, phase: str) -> np.ndarray:
        return np.array([p == phase for p in self.phases], dtype=bool)


def rollout(
    field,
    policy: LocalPrimitive,
    x0,
    *,
    step: float = 0.002,
    max_steps: int = 5000,
    n_walks: int = 256,
    rng=None,
    progress: str = "surface",
    threads: int | None = 1,
    contact_tolerance: float | None = None,
    lost_contact_steps: int = 10,
    keep_on_scan: bool = False,
    stall_steps: int = 100,
) -> Trajectory:
    """Run ``policy`` in closed loop on ``field`` from ``x0`` (Eq. 6.7).

    Each step queries ``field.query(x, n_walks, rng)`` (an
    :class:`~heatfields.fields.OrientationField` or :class:`~heatfields.fields.FieldScene`)
    for the frame, signed distance and progress, asks the policy for a local action and moves
    ``x <- x + step * F a``.

    Args:
        x0: ``(3,)`` start position [m], typically above the start keypoint.
        step: step length ``delta`` [m].
        max_steps: give up after this many steps (``Trajectory.done`` is then False).
        n_walks: walks per query.
        rng: seed or Generator for the walks.
        progress: which progress the policy sees: "surface" (of the nearest surface point,
            default: reaches 0 and 1 at the keypoints at any height) or "harmonic" (the WoS
            average, smooth but pulled towards mid values away from the surface).
        threads: numba threads for the walks during the loop (default 1, see
            :class:`numba_threads`); None leaves the setting alone.
        contact_tolerance: lost-contact guard [m]: when ``|d - d_cmd|`` (signed surface
            distance against the policy's ``commanded_distance``) exceeds it for
            ``lost_contact_steps`` consecutive steps of the policy's ``tracking_phases``, the
            run stops with ``done=False``, ``status="lost_contact"`` and a message (e.g. the
            tool went past the open edge of a partial scan, where no z-action can bring the
            distance back). In the policy's ``approach_phases`` (approach, descend) the guard
            fires when the error grows ``contact_tolerance`` above its best value in the phase
            for that many steps (the tool moves away from a surface it cannot reach). Default
            ``max(3 mm, 2 step)``; ``inf`` disables the guard.
        lost_contact_steps: consecutive out-of-tolerance steps that end the run (default 10).
        keep_on_scan: on an open scan, when the nearest sample lies on the open boundary, drop
            the outward part ``max(dx . b, 0) b`` of each move ``dx`` (``b``: the outward rim
            direction, :attr:`~heatfields.fields.FieldQuery.rim_direction`), so the tool slides
            along the rim instead of leaving the scanned surface (not during latched moves such
            as a knife cut). Off by default: measured on virtual scans (0.8 mm noise) it
            rescued a slice on a bumpy blob and a coverage of the plate scan, but it stalled
            peels of banana and bent-capsule scans that reach the rim (the tool slides along
            it without progressing) and broke the bunny scan's coverage.
        stall_steps: stall guard: when the tool stayed within ``2 step`` of its current
            position for the last ``stall_steps`` steps (checked every 10 steps: it oscillates
            in place, e.g. an inward move of
            :class:`Cover` on the ridge where the x-axes of both sides of a narrow scan meet),
            the run stops with ``status="stalled"`` and ``done=False`` instead of running to
            ``max_steps`` with a tool path metres long.
    """
    if progress not in ("surface", "harmonic"):
        raise InputError(f"progress must be 'surface' or 'harmonic', got {progress!r}")

    def _prog(q):
        v = q.surface_progress[0] if progress == "surface" else q.progress[0]
        return float(q.progress[0] if not np.isfinite(v) else v)

    x = as_finite_array(x0, "x0", shape=(3,)).copy()
    step = check_positive(step, "step")
    max_steps = check_int(max_steps, "max_steps", minimum=1)
    if not isinstance(policy, LocalPrimitive):
        raise InputError(f"policy must be a LocalPrimitive (Peel, Slice, Cover, Follow), got {type(policy).__name__}")
    gen = as_rng(rng)
    if contact_tolerance is None:
        tol = max(0.003, 2.0 * step)
    elif contact_tolerance == np.inf:
        tol = np.inf
    else:
        tol = check_positive(contact_tolerance, "contact_tolerance")
    n_lost = check_int(lost_contact_steps, "lost_contact_steps", minimum=1)
    with numba_threads(threads):
        return _rollout(field, policy, x, step, max_steps, n_walks, gen, _prog, tol, n_lost, bool(keep_on_scan),
                        check_int(stall_steps, "stall_steps", minimum=2))


def _rollout(field, policy, x, step, max_steps, n_walks, gen, _prog, tol=np.inf, n_lost=10, keep=False,
             n_stall=100) -> Trajectory:
    P = [x.copy()]
    Fs, A, D, S, ph = [], [], [], [], []
    latched = None
    t0 = time.perf_counter()
    q = field.query(x[None, :], n_walks=n_walks, rng=gen)
    obs = Observation(x.copy(), q.frames[0], float(q.distance[0]), _prog(q), step, 0)
    policy.reset(obs)
    t = 0
    off = 0  # consecutive guarded steps out of tolerance (see rollout: contact_tolerance)
    guard_phase, best = None, np.inf
    status, message = "done", ""
    while not policy.done and t < max_steps:
        a = policy.act(obs)
        if policy.done:
            break
        phase = policy.phase  # the phase that produced this action (after any phase change)
        if policy.latched:
            if latched is None:
                latched = obs.frame.copy()
            F = latched
        else:
            latched = None
            F = obs.frame
        dx = step * (F @ a)
        rim = getattr(q, "rim_direction", None)
        if keep and rim is not None and not policy.latched:
            out = float(dx @ rim[0])
            if out > 0:
                dx = dx - out * rim[0]
        x = x + dx
        Fs.append(F)
        A.append(a)
        D.append(obs.distance)
        S.append(obs.progress)
        ph.append(phase)
        P.append(x.copy())
        t += 1
        q = field.query(x[None, :], n_walks=n_walks, rng=gen)
        obs = Observation(x.copy(), q.frames[0], float(q.distance[0]), _prog(q), step, t)
        err = abs(obs.distance - policy.commanded_distance)
        if phase != guard_phase:
            guard_phase, off, best = phase, 0, err
        if phase in policy.tracking_phases:
            off = off + 1 if not err <= tol else 0  # NaN counts as off
            what = f"the surface distance stayed beyond the {tol * 1e3:.1f} mm tolerance"
        elif phase in policy.approach_phases:
            best = min(best, err)
            off = off + 1 if not err <= best + tol else 0  # moving away from the surface it should reach
            what = f"the distance error grew {tol * 1e3:.1f} mm above its best ({best * 1e3:.1f} mm)"
        else:
            off = 0
        if off >= n_lost:
            status = "lost_contact"
            message = (
                f"{policy.name}: lost contact at step {t} in phase {phase!r}: {what} for {n_lost} steps "
                f"(distance {obs.distance * 1e3:.1f} mm, commanded {policy.commanded_distance * 1e3:.1f} mm, "
                f"progress {obs.progress:.3f}, tool at {x.round(4).tolist()}); no surface of the scan is under "
                "the tool (e.g. past the open edge of a partial scan)"
            )
            break
        if t >= n_stall and t % 10 == 0:
            win = np.asarray(P[t - n_stall :])
            if float(np.linalg.norm(win - x, axis=1).max()) < 2.0 * step:
                status = "stalled"
                message = (
                    f"{policy.name}: stalled at step {t} in phase {phase!r}: the tool stayed within 2 steps of one "
                    f"place for the last {n_stall} steps (progress {obs.progress:.3f}, tool at {x.round(4).tolist()}); "
                    "the local frames send it back and forth here (e.g. where the x-axes of both sides of a narrow "
                    "scan meet)"
                )
                break
    elapsed = time.perf_counter() - t0
    done = bool(policy.done) and status == "done"
    if not done and status == "done":
        status = "max_steps"
        message = f"{policy.name}: did not finish in {max_steps} steps (phase {policy.phase!r}, progress {obs.progress:.3f})"
    return Trajectory(
        positions=np.asarray(P),
        frames=np.asarray(Fs).reshape(-1, 3, 3),
        actions=np.asarray(A).reshape(-1, 3),
        distance=np.asarray(D),
        progress=np.asarray(S),
        phases=ph,
        events=list(policy.events),
        step=step,
        done=done,
        elapsed=elapsed,
        name=policy.name,
        status=status,
        message=message,
    )


def express_in_frames(vectors, frames) -> np.ndarray:
    """``(T, 3)`` world vectors expressed in ``(T, 3, 3)`` frames: ``R_t^T v_t``."""
    V = np.asarray(vectors, dtype=np.float64)
    F = np.asarray(frames, dtype=np.float64)
    if F.ndim == 2:
        return V @ F
    return np.einsum("tji,tj->ti", F, V)


def trajectory_stats(traj: Trajectory, contact_phases=None, commanded: float | None = None, policy=None) -> dict:
    """Summary numbers of a run: steps, path length [m], rate [Hz], phase counts, the
    progress range, and the surface-distance tracking error during the phases that hold a
    commanded distance (``policy.tracking_phases`` / ``policy.commanded_distance`` when a
    policy is given)."""
    if policy is not None:
        contact_phases = policy.tracking_phases if contact_phases is None else contact_phases
        commanded = policy.commanded_distance if commanded is None else commanded
    if contact_phases is None:
        contact_phases = ("peel", "loop", "follow", "slide")
    seg = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1)
    counts: dict[str, int] = {}
    for p in traj.phases:
        counts[p] = counts.get(p, 0) + 1
    out = {
        "primitive": traj.name,
        "n_steps": traj.n_steps,
        "done": traj.done,
        "status": traj.status,
        "message": traj.message,
        "path_length_m": float(seg.sum()),
        "rate_hz": float(traj.rate_hz),
        "elapsed_s": float(traj.elapsed),
        "phase_steps": counts,
        "n_phase_changes": len(traj.events),
        "progress_min": float(traj.progress.min()) if traj.n_steps else None,
        "progress_max": float(traj.progress.max()) if traj.n_steps else None,
    }
    m = np.isin(np.asarray(traj.phases, dtype=object), list(contact_phases))
    if commanded is not None and np.any(m):
        err = traj.distance[m] - commanded
        out["contact_distance_rmse_m"] = float(np.sqrt(np.mean(err**2)))
        out["contact_distance_max_abs_m"] = float(np.abs(err).max())
    return out
