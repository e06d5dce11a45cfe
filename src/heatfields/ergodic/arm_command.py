"""Smooth, limited joint-velocity commands for the whole-body explorers (thesis Ch. 3, extended).

The thesis moves the arm at constant speed: the Eq. 3.13 joint velocity is rescaled every step so
the most limited joint runs at a fixed fraction of its limit, however weak the field's pull. That
chatters (the direction flips from step to step near a balance of the pulls, at full speed).
:class:`SmoothJointCommand` instead

1. scales the Eq. 3.13 velocity by a gain, ``qdot_des = gain * qdot_3.13`` (no per-step
   renormalisation: a weak pull gives a slow motion). ``gain=None`` is automatic:
   ``gain = speed / s_ref`` with ``s_ref`` a decaying peak of the limit-scaled norm
   ``s = max_i |qdot_3.13,i| / qdot_max,i``: ``s_ref <- max(s, s_ref exp(-dt / gain_memory))``, i.e.
   the strongest recent pull moves at ``speed`` times the limits and weaker ones proportionally
   slower (the field's scale changes by orders of magnitude while it builds up and as the
   target gets covered, so a fixed gain would fit one phase only);
2. saturates at the velocity limits (``speed`` times them; the direction is kept) and low-passes
   the result with time constant ``time_constant`` (the pull flips where the pulls balance);
3. limits the rate per control period ``dt``: the acceleration ``(qdot_t - qdot_{t-1}) / dt``
   within ``+-a_max`` and the jerk ``(a_t - a_{t-1}) / dt`` within ``+-j_max``, and the velocity
   towards a position limit at distance ``d`` within ``a_max (sqrt(dt^2 + 2 d / a_max) - dt)``,
   the speed from which the arm can still brake in time (recursively feasible, so the joint
   limits are reached without a jump in velocity);
4. keeps the link capsules off the floor and off each other with a discrete control-barrier
   constraint ``dh/dq qdot >= -gamma (h - margin) / dt`` on every clearance ``h`` below
   ``activation`` (:func:`heatfields.robots.collision.clearances`; adjacent links excluded), solved
   as the closest velocity (in limit-scaled units) to the rate-limited one that satisfies the
   barrier rows and the box of step 3 (Dykstra's alternating projections).

Priorities when they conflict: the velocity and acceleration limits are hard (the final command
is clipped to that box); the barrier comes next; the jerk limit yields first (only when the
braking bound of a position limit demands it; never with the Franka's limits at ``dt >= 1 ms``).
The command's diagnostics (``info``) count the steps where a barrier row or the jerk limit could
not be met.
"""

from __future__ import annotations

import numpy as np

from .._validation import check_positive
from ..errors import InputError
from ..robots.collision import clearances, collision_pairs
from ..robots.robot import Robot

__all__ = ["SmoothJointCommand", "motion_statistics"]


class SmoothJointCommand:
    """Gain, saturation, acceleration / jerk rate limiting and a floor / self-collision barrier.

    Args:
        robot: the robot (its chain's ``velocity_limit``, ``acceleration_limit``, ``jerk_limit``
            and joint limits are used; infinite limits are not enforced).
        dt: control period [s].
        speed: fraction of the velocity limits used (0, 1].
        gain: fixed gain [1] on the Eq. 3.13 velocity; None for the automatic gain (module docs).
        floor: floor height [m] for the barrier (None: no floor).
        self_collision: add the self-collision barrier between non-adjacent shaped links.
        margin: clearance kept [m]. activation: clearances below this [m] enter the barrier.
        gamma: barrier rate in (0, 1] (the fraction of the excess clearance that may be used up per step).
        time_constant: low-pass time constant [s] of the desired velocity (0: none).
        gain_memory: decay time [s] of the automatic gain's peak.
    """

    def __init__(self, robot: Robot, dt: float, *, speed: float = 1.0, gain: float | None = None,
                 floor: float | None = 0.0,
                 self_collision: bool = True, margin: float = 0.01, activation: float = 0.15, gamma: float = 0.2,
                 time_constant: float = 0.25, gain_memory: float = 0.5, floor_links=None):
        self.robot = robot
        ch = robot.chain
        self.dt = check_positive(dt, "dt")
        self.speed = check_positive(speed, "speed")
        if self.speed > 1:
            raise InputError(f"speed is a fraction of the joint velocity limits in (0, 1], got {speed}")
        self.gain = None if gain is None else check_positive(gain, "gain")
        self.floor = None if floor is None else float(floor)
        self.margin = float(margin)
        self.activation = check_positive(activation, "activation")
        if not 0 < gamma <= 1:
            raise InputError(f"gamma must be in (0, 1], got {gamma}")
        self.gamma = float(gamma)
        self.gain_memory = check_positive(gain_memory, "gain_memory")
        self.time_constant = float(time_constant)
        if self.time_constant < 0:
            raise InputError(f"time_constant must be >= 0 [s], got {time_constant}")
        self.vmax = self.speed * ch.velocity_limit
        self.amax = np.asarray(ch.acceleration_limit, dtype=np.float64)
        self.jmax = np.asarray(ch.jerk_limit, dtype=np.float64)
        self.pairs = collision_pairs(robot) if self_collision and not robot.planar else []
        self.floor_links = floor_links
        if robot.planar:
            self.floor = None
        self.reset()

    def reset(self) -> None:
        """Start at rest (velocity and acceleration zero, automatic gain forgotten)."""
        n = self.robot.chain.n_joints
        self.qdot = np.zeros(n)
        self.acc = np.zeros(n)
        self.s_ref = 0.0
        self.des = np.zeros(n)
        self.n_barrier_active = 0
        self.n_barrier_unmet = 0
        self.n_jerk_relaxed = 0

    def _box(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """Velocity interval ``[lo, hi]`` for this step (acceleration, jerk, velocity, braking)."""
        ch, dt = self.robot.chain, self.dt
        a = self.amax
        with np.errstate(invalid="ignore"):
            d_up = np.maximum(ch.upper - q, 0.0)
            d_lo = np.maximum(q - ch.lower, 0.0)
            fin_a = np.isfinite(a)
            brake_up = np.where(fin_a, a * (np.sqrt(dt * dt + 2.0 * d_up / np.where(fin_a, a, 1.0)) - dt), d_up / dt)
            brake_lo = np.where(fin_a, a * (np.sqrt(dt * dt + 2.0 * d_lo / np.where(fin_a, a, 1.0)) - dt), d_lo / dt)
        v_hi = np.minimum(self.vmax, np.where(np.isfinite(ch.upper), brake_up, np.inf))
        v_lo = np.maximum(-self.vmax, -np.where(np.isfinite(ch.lower), brake_lo, np.inf))
        a_lo = np.maximum(-a, self.acc - self.jmax * dt)
        a_hi = np.minimum(a, self.acc + self.jmax * dt)
        lo = np.maximum(v_lo, self.qdot + a_lo * dt)
        hi = np.minimum(v_hi, self.qdot + a_hi * dt)
        relaxed = False
        if np.any(lo > hi):  # the jerk limit yields to the velocity / braking bound
            relaxed = True
            lo = np.maximum(v_lo, self.qdot - a * dt)
            hi = np.minimum(v_hi, self.qdot + a * dt)
            bad = lo > hi  # cannot happen from a feasible state; keep the acceleration limit
            lo = np.where(bad, np.minimum(lo, self.qdot + a * dt), lo)
            hi = np.where(bad, lo, hi)
        return lo, hi, relaxed

    def __call__(self, q: np.ndarray, qdot_raw: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, dict]:
        """The command ``qdot`` (n,) [rad/s] for the Eq. 3.13 velocity ``qdot_raw`` at ``q``."""
        vlim = self.robot.chain.velocity_limit
        s = float(np.max(np.abs(qdot_raw) / vlim)) if np.all(np.isfinite(qdot_raw)) else 0.0
        if self.gain is None:
            self.s_ref = max(s, self.s_ref * np.exp(-self.dt / self.gain_memory))
            k = self.speed / self.s_ref if self.s_ref > 0 else 0.0
        else:
            k = self.gain
        des = k * np.where(np.isfinite(qdot_raw), qdot_raw, 0.0)
        over = np.max(np.abs(des) / self.vmax)
        if over > 1:
            des = des / over
        # first-order low-pass of the desired velocity (the field's pull flips near a balance)
        self.des = self.des + (self.dt / (self.time_constant + self.dt)) * (des - self.des)
        des = self.des
        lo, hi, relaxed = self._box(q)
        self.n_jerk_relaxed += int(relaxed)
        x = np.clip(des, lo, hi)
        rows = []
        if self.floor is not None or self.pairs:
            cons = clearances(self.robot, frames, floor=self.floor, floor_links=self.floor_links, pairs=self.pairs,
                              within=self.activation)
            # rows whose clearance does not depend on q here (closest points on a joint axis) are dropped
            scale = float(np.max(self.robot.chain.velocity_limit))
            rows = [(g, -self.gamma * (h - self.margin) / self.dt) for _, h, g in cons
                    if np.linalg.norm(g) * scale > 1e-6]
        unmet = 0
        if rows:
            self.n_barrier_active += 1
            x = self._project(x, lo, hi, rows)
            unmet = sum(bool(g @ x < b - 1e-9 * (1 + abs(b))) for g, b in rows)
            self.n_barrier_unmet += int(unmet > 0)
        x = np.clip(x, lo, hi)
        self.acc = (x - self.qdot) / self.dt
        self.qdot = x
        return x, {"gain": k, "barrier_rows": len(rows), "barrier_unmet": int(unmet), "jerk_relaxed": relaxed}

    def _project(self, x0, lo, hi, rows, iters: int = 200) -> np.ndarray:
        """Closest point to ``x0`` (in velocity-limit units) in the box ``[lo, hi]`` and the half-spaces."""
        w = self.robot.chain.velocity_limit
        z0, zlo, zhi = x0 / w, lo / w, hi / w
        G = [(g * w, b) for g, b in rows]  # g . x = (g w) . z
        sets = len(G) + 1
        z = z0.copy()
        incr = [np.zeros_like(z) for _ in range(sets)]
        for _ in range(iters):
            z_old = z.copy()
            for k in range(sets):
                y = z + incr[k]
                if k == 0:
                    p = np.clip(y, zlo, zhi)
                else:
                    g, b = G[k - 1]
                    gg = g @ g
                    viol = b - g @ y
                    p = y + (viol / gg) * g if viol > 0 and gg > 0 else y
                incr[k] = y - p
                z = p
            if np.max(np.abs(z - z_old)) < 1e-10:
                break
        return z * w


def motion_statistics(qs: np.ndarray, dt: float, robot: Robot, point=None) -> dict:
    """Smoothness of a joint path ``qs`` ``(T + 1, n)`` sampled every ``dt`` [s].

    Returns the fractions of steps with a flange reversal (consecutive displacements of the
    last link's ``point`` (link frame, default its origin) at an angle over 90 degrees; only steps
    that move at least 1 micrometre), joint-velocity sign flips (any joint; velocities over 1e-9
    rad/s), acceleration-limit exceedances (any joint, finite differences ``(v_t - v_{t-1}) / dt``
    of the path itself), their median factor over the limit, jerk-limit exceedances, and the
    lowest capsule point above the floor (``min_floor_clearance`` [m], links 1..n).
    """
    ch = robot.chain
    qs = np.asarray(qs, dtype=np.float64)
    v = np.diff(qs, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    F = ch.fk(qs)
    p = np.zeros(3) if point is None else np.asarray(point, dtype=np.float64)
    tip = F[:, -1, :3, :3] @ p + F[:, -1, :3, 3]
    d = np.diff(tip, axis=0)
    moving = np.linalg.norm(d, axis=1) > 1e-6
    both = moving[1:] & moving[:-1]
    rev = (np.sum(d[1:] * d[:-1], axis=1) < 0) & both
    vv = np.where(np.abs(v) > 1e-9, np.sign(v), 0)
    flips = np.any(vv[1:] * vv[:-1] < 0, axis=1)
    limited = np.all(np.isfinite(ch.acceleration_limit))
    ratio = np.max(np.abs(a) / ch.acceleration_limit, axis=1) if limited else np.zeros(len(a))
    jr = np.max(np.abs(j) / ch.jerk_limit, axis=1) if np.all(np.isfinite(ch.jerk_limit)) else np.zeros(len(j))
    exceed = ratio > 1 + 1e-9
    lows = []
    for name, geom in robot.links.items():
        i = ch.link_index(name)
        if i == 0:
            continue
        R, o = F[:, i, :3, :3], F[:, i, :3, 3]
        for c in geom.capsules:
            z = np.minimum((R @ c.p0)[:, 2], (R @ c.p1)[:, 2]) + o[:, 2] - c.radius
            lows.append(z.min())
    floor = min(lows) if lows else np.inf
    return {
        "flange_reversal_fraction": float(rev.sum() / max(both.sum(), 1)),
        "velocity_sign_flip_fraction": float(flips.mean()) if len(flips) else 0.0,
        "acceleration_exceed_fraction": float(exceed.mean()) if len(exceed) else 0.0,
        "acceleration_exceed_median_factor": float(np.median(ratio[exceed])) if exceed.any() else 0.0,
        "jerk_exceed_fraction": float(np.mean(jr > 1 + 1e-9)) if len(jr) else 0.0,
        "min_floor_clearance": float(floor),
        "mean_joint_speed_fraction": float(np.mean(np.max(np.abs(v) / ch.velocity_limit, axis=1))),
    }
