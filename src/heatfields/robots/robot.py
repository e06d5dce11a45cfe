"""Robots = a :class:`~heatfields.robots.chain.SerialChain` plus link shapes.

Bundled models:

- :func:`planar_arm`: an n-link planar arm (standard DH, ``alpha = d = 0``) moving in the
  ``z = 0`` plane, links as bare segments (or thin capsules).
- :func:`franka_panda`: the 7-DoF Franka Emika Panda with its published modified DH parameters,
  joint position and velocity limits (Franka "control parameters" documentation). Link shapes
  are capsule approximations of ours, sized after public collision models (they are not
  the manufacturer's meshes). ``link7`` is the flange body without a hand.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import numpy as np

from .._validation import as_finite_array, as_rng, check_nonnegative
from ..errors import InputError
from .chain import SerialChain
from .shapes import Capsule, LinkGeometry

if TYPE_CHECKING:  # urdf imports this module; the name is only needed for the type checker
    from .urdf import JointChain

__all__ = ["Robot", "sample_configurations", "planar_arm", "franka_panda", "FRANKA_MDH", "FRANKA_LOWER", "FRANKA_UPPER",
           "FRANKA_VELOCITY",
           "FRANKA_ACCELERATION", "FRANKA_JERK"]


class Robot:
    """A serial robot with link geometry.

    Args:
        chain: the kinematic chain.
        links: mapping link name (one of ``chain.link_names``) -> :class:`LinkGeometry`.
        name: a label.
        planar: the robot moves in the ``z = 0`` plane; its task rows are ``(vx, vy, wz)``.
    """

    def __init__(self, chain: SerialChain, links: dict, name: str = "robot", planar: bool = False):
        if not isinstance(chain, SerialChain):
            raise InputError(f"chain must be a SerialChain (DH) or a JointChain (URDF), got {type(chain).__name__}")
        self.chain = chain
        self.links: dict[str, LinkGeometry] = {}
        for key, geom in links.items():
            idx = chain.link_index(key)
            if not isinstance(geom, LinkGeometry):
                raise InputError(f"links[{key!r}] must be a LinkGeometry, got {type(geom).__name__}")
            self.links[chain.link_names[idx]] = geom
        self.name = name
        self.planar = bool(planar)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, {self.chain.n_joints} joints, shaped links {list(self.links)})"

    @property
    def task_rows(self) -> tuple[int, ...]:
        """Twist rows used for control: ``(0, 1, 5)`` for planar robots, else all six."""
        return (0, 1, 5) if self.planar else (0, 1, 2, 3, 4, 5)

    def link_name(self, link) -> str:
        return self.chain.link_names[self.chain.link_index(link)]

    def geometry(self, link) -> LinkGeometry:
        """Shape of ``link`` (name or index); errors list the links that have a shape."""
        name = self.link_name(link)
        if name not in self.links:
            raise InputError(f"link {name!r} has no shape; links with a shape are {list(self.links)}")
        return self.links[name]

    def sample_agents(self, links, spacing: float, rng=None, surface: str = "capsules") -> dict[str, np.ndarray]:
        """Virtual agents per link: ``{name: (P, 3) link-frame points}`` (Eq. 3.4), on the link
        capsules (``surface="capsules"``) or on the link meshes (``"mesh"``, links loaded with one)."""
        rng = as_rng(rng)
        return {self.link_name(l): self.geometry(l).sample_agents(spacing, rng, surface) for l in links}

    def reach(self) -> float:
        """Radius [m] of a ball around the base origin containing every link shape at any q.

        A bound from the DH parameters: the origin of frame ``i`` is within
        ``B_i = sum_{j<=i} sqrt(a_j^2 + d_j^2)``; a link point ``p`` is within
        ``min(B_i + |p|, B_{i-1} + max_theta |T_{i-1,i}(theta) p|)`` (exact for planar arms).
        """
        ch = self.chain
        if ch.convention == "urdf":  # origin offsets of the joints (rotations keep lengths)
            origins = cast("JointChain", ch).origins  # only a JointChain has convention "urdf"
            B = np.concatenate([[0.0], np.cumsum(np.linalg.norm(origins[:, :3, 3], axis=1))])
            travel = [max(abs(ch.lower[i]), abs(ch.upper[i])) if t == "prismatic" else 0.0
                      for i, t in enumerate(ch.joint_types)]
            B = B + np.concatenate([[0.0], np.cumsum(travel)])
            return float(max((B[ch.link_index(nm)] + np.linalg.norm(p) + c.radius for nm, g in self.links.items()
                              for c in g.capsules for p in (c.p0, c.p1)), default=B[-1]))
        B = np.concatenate([[0.0], np.cumsum(np.hypot(ch.a, ch.d))])
        best = 0.0
        for name, geom in self.links.items():
            i = ch.link_index(name)
            for c in geom.capsules:
                for p in (c.p0, c.p1):
                    bound = B[i] + np.linalg.norm(p)
                    if i >= 1:
                        a, d, al = ch.a[i - 1], ch.d[i - 1], ch.alpha[i - 1]
                        if ch.convention == "standard":
                            ca, sa = np.cos(al), np.sin(al)
                            rp = np.array([p[0], ca * p[1] - sa * p[2], sa * p[1] + ca * p[2]])
                            local = np.linalg.norm(rp + np.array([a, 0.0, d]))
                        else:
                            w = p + np.array([0.0, 0.0, d])
                            local = np.sqrt((abs(a) + np.hypot(w[0], w[1])) ** 2 + w[2] ** 2)
                        bound = min(bound, B[i - 1] + local)
                    best = max(best, bound + c.radius)
        return float(best)

    def base_position(self) -> np.ndarray:
        return np.array(self.chain.base[:3, 3])


def planar_arm(lengths, *, base=(0.0, 0.0), radius: float = 0.0, lower=None, upper=None, velocity_limit=None) -> Robot:
    """An n-link planar arm in the ``z = 0`` plane (standard DH, ``a_i = lengths[i]``).

    Args:
        lengths: ``(n,)`` link lengths [m], > 0.
        base: ``(2,)`` base position [m].
        radius: link radius [m]; 0 gives bare segments (agents evenly spaced on them).
        lower, upper: joint limits [rad] (default unlimited). velocity_limit: [rad/s] (default 1).

    Link ``i`` (``"link{i}"``) is the segment from joint ``i`` to joint ``i + 1`` (the tip).
    """
    L = as_finite_array(lengths, "lengths", shape=(None,))
    if L.size < 1 or np.any(L <= 0):
        raise InputError(f"lengths must be positive, got {L.tolist()}")
    b = as_finite_array(base, "base", shape=(2,))
    r = check_nonnegative(radius, "radius")
    n = L.size
    T = np.eye(4)
    T[:2, 3] = b
    chain = SerialChain(L, np.zeros(n), np.zeros(n), convention="standard", lower=lower, upper=upper,
                        velocity_limit=velocity_limit, base=T)
    links = {f"link{i + 1}": LinkGeometry([Capsule([-L[i], 0.0, 0.0], [0.0, 0.0, 0.0], r)]) for i in range(n)}
    return Robot(chain, links, name=f"planar{n}", planar=True)


#: Franka Panda modified DH table: rows (a_{i-1} [m], d_i [m], alpha_{i-1} [rad]).
FRANKA_MDH = np.array([
    [0.0, 0.333, 0.0],
    [0.0, 0.0, -np.pi / 2],
    [0.0, 0.316, np.pi / 2],
    [0.0825, 0.0, np.pi / 2],
    [-0.0825, 0.384, -np.pi / 2],
    [0.0, 0.0, np.pi / 2],
    [0.088, 0.0, np.pi / 2],
])
#: Joint position limits [rad] and velocity limits [rad/s] of the Panda.
FRANKA_LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
FRANKA_UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
FRANKA_VELOCITY = np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100])
#: Joint acceleration [rad/s^2] and jerk [rad/s^3] limits of the Panda (Franka control parameters;
#: the same values as libfranka's ``kMaxJointAcceleration`` / ``kMaxJointJerk`` of the Panda releases)
FRANKA_ACCELERATION = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
FRANKA_JERK = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
#: Flange offset along z7 [m].
FRANKA_FLANGE = 0.107


def franka_panda(base=None) -> Robot:
    """The Franka Emika Panda (7 revolute joints, modified DH) with capsule link shapes.

    Links are ``"link0"`` (base) .. ``"link7"`` (flange body), matching ``panda_link0..7``.
    ``base`` is an optional ``(4, 4)`` ``T_world_base``. The flange frame is
    ``T_link7 @ Tz(0.107)``; at ``q = 0`` it sits at ``(0.088, 0, 0.926)`` m.
    """
    chain = SerialChain(FRANKA_MDH[:, 0], FRANKA_MDH[:, 1], FRANKA_MDH[:, 2], convention="modified",
                        lower=FRANKA_LOWER, upper=FRANKA_UPPER, velocity_limit=FRANKA_VELOCITY,
                        acceleration_limit=FRANKA_ACCELERATION, jerk_limit=FRANKA_JERK, base=base)
    C = Capsule
    links = {
        "link0": LinkGeometry([C([-0.05, 0.0, 0.05], [0.0, 0.0, 0.14], 0.07)]),
        "link1": LinkGeometry([C([0.0, 0.0, -0.19], [0.0, 0.0, -0.03], 0.06)]),
        "link2": LinkGeometry([C([0.0, 0.0, 0.0], [0.0, -0.15, 0.0], 0.06)]),
        "link3": LinkGeometry([C([0.0, 0.0, -0.16], [0.0, 0.0, -0.02], 0.055), C([0.02, 0.0, 0.0], [0.0825, 0.0, 0.0], 0.055)]),
        "link4": LinkGeometry([C([0.0, 0.0, 0.0], [-0.0825, 0.1, 0.0], 0.055)]),
        # forearm: joint-5 housing near the elbow and the slimmer shaft up to the wrist
        "link5": LinkGeometry([C([0.0, 0.0, -0.30], [0.0, 0.0, -0.20], 0.06), C([0.0, 0.06, -0.16], [0.0, 0.075, -0.03], 0.04)]),
        # wrist: joint-6 housing and the offset towards joint 7 (a = 0.088)
        "link6": LinkGeometry([C([0.0, 0.0, -0.04], [0.0, 0.0, 0.01], 0.055), C([0.03, 0.0, 0.0], [0.088, 0.0, 0.0], 0.045)]),
        # flange body up to the mounting face at z7 = 0.107
        "link7": LinkGeometry([C([0.0, 0.0, -0.01], [0.0, 0.0, 0.085], 0.045)]),
    }
    return Robot(chain, links, name="franka_panda", planar=False)


#: the Panda's links whose virtual agents sense in the whole-body experiments (thesis Fig. 3.4)
FRANKA_SENSING_LINKS = ("link5", "link6", "link7")


def franka_sensing_agents(robot: Robot, spacing: float = 0.02, rng=0) -> dict[str, np.ndarray]:
    """Virtual agents on the Panda's :data:`FRANKA_SENSING_LINKS`, ``spacing`` [m] apart
    (Poisson-disk on the link shapes; ``rng`` 0 gives the experiments' fixed sample)."""
    return robot.sample_agents(list(FRANKA_SENSING_LINKS), spacing, rng=rng)


def sample_franka_configurations(robot: Robot, grid, n: int, rng, margin: float = 0.05,
                                 max_batches: int = 400) -> np.ndarray:
    """``(n, 7)`` random Panda configurations (within limits, 0.2 rad margin) whose flange lies
    in ``grid`` (a :class:`~heatfields.geometry.grid.Grid`) shrunk by ``margin`` [m] and whose
    wrist (frame 5) is above ``z = 0.1`` m (rejection sampling, at most ``max_batches`` batches
    of 256 draws, then :class:`~heatfields.GeometryError`)."""
    return sample_configurations(robot, grid, n, rng, link=7, point=(0.0, 0.0, FRANKA_FLANGE), margin=margin,
                                 min_height=(5, 0.1), max_batches=max_batches)


def sample_configurations(robot: Robot, grid, n: int, rng, *, link=None, point=(0.0, 0.0, 0.0), margin: float = 0.0,
                          min_height=None, floor: float | None = None, q_margin: float = 0.2,
                          max_batches: int = 400) -> np.ndarray:
    """``(n, n_joints)`` random configurations (joint limits shrunk by ``q_margin`` [rad]) that put
    ``point`` (in ``link``'s frame, default the last link) inside ``grid`` shrunk by ``margin`` [m].

    ``min_height=(frame, z)`` also requires that frame's origin above ``z`` [m]; ``floor`` [m]
    requires every link shape but the root's above that height. Rejection
    sampling in batches of 256; after ``max_batches`` batches it raises
    :class:`~heatfields.GeometryError` naming how many were found (the grid is out of reach
    or too small for the arm, or the constraints too tight).
    """
    from ..errors import GeometryError

    rng = as_rng(rng)
    ch = robot.chain
    i = ch.n_joints if link is None else ch.link_index(link)
    p = np.asarray(point, dtype=np.float64)
    out: list = []
    for _ in range(int(max_batches)):
        qs = ch.random_configurations(256, rng, margin=q_margin)
        F = ch.fk(qs)
        x = F[:, i, :3, :3] @ p + F[:, i, :3, 3]
        ok = grid.contains(x[:, : grid.dim], margin=margin)
        if min_height is not None:
            ok &= F[:, int(min_height[0]), 2, 3] > float(min_height[1])
        if floor is not None:
            for name, geom in robot.links.items():
                k = ch.link_index(name)
                if k == 0:
                    continue
                for c in geom.capsules:
                    z = np.minimum(F[:, k, 2, :3] @ c.p0, F[:, k, 2, :3] @ c.p1) + F[:, k, 2, 3] - c.radius
                    ok &= z > float(floor)
        out.extend(qs[ok][: n - len(out)])
        if len(out) >= n:
            return np.asarray(out)
    raise GeometryError(
        f"found {len(out)} of {n} configurations with {ch.link_names[i]} inside the grid "
        f"[{np.round(grid.origin, 3).tolist()}, {np.round(grid.upper, 3).tolist()}] in {256 * int(max_batches)} draws; "
        f"the grid is out of the arm's reach (radius about {robot.reach():.2f} m around the base at "
        f"{np.round(robot.base_position(), 3).tolist()}) or too small: move the target closer to the base or "
        "enlarge it")
