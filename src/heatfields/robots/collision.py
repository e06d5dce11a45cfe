"""Clearances of a robot's link capsules to the floor and to each other, with their joint gradients.

For capsules ``(a0 a1, r_a)`` and ``(b0 b1, r_b)`` the clearance is
``h = |c_a - c_b| - r_a - r_b`` with ``c_a, c_b`` the closest points of the two segments; its
gradient is ``dh/dq = n^T (J(c_a) - J(c_b))``, ``n = (c_a - c_b) / |c_a - c_b|`` (points held
fixed on their links, the envelope theorem). The floor clearance of a capsule is
``min(z_0, z_1) - r - z_floor`` with gradient the z row of the lowest end's Jacobian.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .robot import Robot

__all__ = ["segment_closest_points", "collision_pairs", "clearances"]


def segment_closest_points(p0, p1, q0, q1) -> tuple[np.ndarray, np.ndarray]:
    """Closest points ``(c_p, c_q)`` of the segments ``p0 p1`` and ``q0 q1`` (``(3,)`` each) [m].

    The minimiser of ``|p0 + s d1 - q0 - t d2|`` over ``s, t in [0, 1]`` (``d1 = p1 - p0``,
    ``d2 = q1 - q0``): the unconstrained stationary point clamped to the square, with the
    parallel and point cases handled explicitly.
    """
    p0, p1, q0, q1 = (np.asarray(x, dtype=np.float64) for x in (p0, p1, q0, q1))
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    eps = 1e-24
    if a <= eps and e <= eps:
        s = t = 0.0
    elif a <= eps:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = d1 @ r
        if e <= eps:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = d1 @ d2
            den = a * e - b * b
            s = min(max((b * f - c * e) / den, 0.0), 1.0) if den > 1e-12 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = min(max(-c / a, 0.0), 1.0), 0.0
            elif t > 1.0:
                s, t = min(max((b - c) / a, 0.0), 1.0), 1.0
    return p0 + s * d1, q0 + t * d2


def collision_pairs(robot: Robot, skip_adjacent: int = 1, q_check=None) -> list[tuple[str, str]]:
    """Link pairs checked for self-collision: links with a shape at least ``skip_adjacent + 1`` apart
    in the chain; pairs already touching (clearance <= 0) at ``q_check`` (default the middle of the
    joint limits, zeros for unlimited joints) are dropped (their capsules overlap by construction)."""
    ch = robot.chain
    names = [n for n in ch.link_names if n in robot.links]
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]
             if ch.link_index(b) - ch.link_index(a) > skip_adjacent]
    if q_check is None:
        q_check = np.where(np.isfinite(ch.lower) & np.isfinite(ch.upper), 0.5 * (ch.lower + ch.upper), 0.0)
    F = ch.fk(q_check)
    keep = []
    for a, b in pairs:
        h, _ = _pair(robot, F, a, b, grad=False)
        if h > 0:
            keep.append((a, b))
    return keep


def _world_caps(robot, F, name):
    T = F[robot.chain.link_index(name)]
    R, p = T[:3, :3], T[:3, 3]
    return [(R @ c.p0 + p, R @ c.p1 + p, c.radius) for c in robot.geometry(name).capsules]


def _closest(caps_a, caps_b, within=np.inf):
    """Smallest clearance between two capsule lists and its closest points (None if surely >= within)."""
    best, arg = np.inf, None
    for a0, a1, ra in caps_a:
        ma, ha = 0.5 * (a0 + a1), 0.5 * float(np.sqrt((a1 - a0) @ (a1 - a0)))
        for b0, b1, rb in caps_b:
            mb, hb = 0.5 * (b0 + b1), 0.5 * float(np.sqrt((b1 - b0) @ (b1 - b0)))
            dm = ma - mb
            if float(np.sqrt(dm @ dm)) - ha - hb - ra - rb >= min(best, within):  # bounding spheres
                continue
            ca, cb = segment_closest_points(a0, a1, b0, b1)
            dv = ca - cb
            h = float(np.sqrt(dv @ dv)) - ra - rb
            if h < best:
                best, arg = h, (ca, cb)
    return best, arg


def _pair(robot, F, a, b, grad=True, caps=None, within=np.inf):
    ca_list = caps[a] if caps is not None else _world_caps(robot, F, a)
    cb_list = caps[b] if caps is not None else _world_caps(robot, F, b)
    best, arg = _closest(ca_list, cb_list, within)
    if not grad or arg is None:
        return best, None
    ca, cb = arg
    dvec = ca - cb
    nrm = np.linalg.norm(dvec)
    n = dvec / nrm if nrm > 1e-12 else np.array([0.0, 0.0, 1.0])
    ch = robot.chain
    g = n @ ch.point_jacobian(F, a, ca)[0] - n @ ch.point_jacobian(F, b, cb)[0]
    return best, g


def clearances(robot: Robot, F: np.ndarray, *, floor: float | None = 0.0, floor_links=None, pairs=(),
               within: float = np.inf) -> list[tuple[str, float, np.ndarray]]:
    """``[(label, h [m], dh/dq (n,))]`` for the floor and self-collision constraints with ``h < within``.

    Args:
        F: ``fk(q)`` ``(n + 1, 4, 4)``.
        floor: floor height [m] (None: no floor constraint).
        floor_links: links checked against the floor (default every shaped link but the root).
        pairs: link pairs from :func:`collision_pairs`.
        within: only constraints closer than this [m] are returned (with gradients).
    """
    ch = robot.chain
    out = []
    if floor is not None:
        if floor_links is None:
            links = [n for n in ch.link_names[1:] if n in robot.links]
        else:
            links = [robot.link_name(l) for l in floor_links]
        for name in links:
            for k, (p0, p1, r) in enumerate(_world_caps(robot, F, name)):
                low = p0 if p0[2] <= p1[2] else p1
                h = float(low[2] - r - floor)
                if h < within:
                    out.append((f"floor:{name}:{k}", h, ch.point_jacobian(F, name, low)[0][2]))
    caps = {}
    for a, b in pairs:
        if a not in robot.links or b not in robot.links:
            raise InputError(f"collision pair {(a, b)} needs two shaped links; shaped links are {list(robot.links)}")
        for n in (a, b):
            if n not in caps:
                caps[n] = _world_caps(robot, F, n)
        h, g = _pair(robot, F, a, b, caps=caps, within=within)
        if h < within:
            out.append((f"self:{a}:{b}", h, g))
    return out
