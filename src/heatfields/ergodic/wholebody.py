"""Whole-body ergodic exploration (thesis Ch. 3, Algorithm 1).

Virtual agents are points rigidly attached to the robot's links (Eq. 3.4). Every control step:

1. the footprints of all *coverage* agents (active and passive) are added to the coverage and
   the HEDAC field is advanced (``n_k`` explicit steps of Eq. 3.1, or the stationary Eq. 2.28);
2. every *active* agent ``i`` on active link ``j`` feels ``f_ij = w_ij grad u(x_ij)`` (Eq. 3.5)
   with the local weight ``w_ij = u(x_ij) / sum_i u(x_ij)`` (Eq. 3.6; uniform ``1/N_j`` with
   ``local_weighting=False``);
3. the net wrench on link ``j`` about its centre of mass, ``f_net = sum f_ij``,
   ``m_net = sum r_ij x f_ij`` (Eq. 3.7), is its desired twist ``v_des_j = [f_net; m_net]``
   (Eq. 3.8, identity inertia). Identity inertia is not unit-free: it balances translation
   against rotation through the unit of length (in grid cells a link spins in place, in
   metres a 10 cm link hardly rotates). Lengths (the lever arms ``r_ij`` and the linear rows
   of the Jacobians) are therefore measured in ``length_scale`` units, by default the size of
   the sensing links (the largest bounding-box diagonal of the coverage agents' link-frame
   positions; it does not change with the choice of active links), which makes the
   translational and rotational parts of the twist commensurate;
4. link weights ``w_j = v_j mu_j`` (volume x manipulability, Eq. 3.9-3.10) with
   ``mu_j = sqrt(det(J_j J_j^T))`` of the link's centre-of-mass Jacobian;
5. joint velocities solve the weighted least squares of Eq. 3.11-3.13,
   ``qdot = argmin (v - J qdot)^T W (v - J qdot)``, as ``(W^1/2 J)^+ W^1/2 v`` with
   singular-value damping near singularities (:func:`~heatfields.robots.chain.damped_pinv`):
   the same as ``(J^T W J)^-1 J^T W v`` whenever that inverse exists, and the
   minimum-norm solution when the stacked task has fewer rows than joints;
6. kinematic simulation ``q <- clamp(q + qdot dt)`` to the joint limits.

Commands (``command=``):

- ``"smooth"`` (default of :class:`WholeBodyExplorer`): :class:`~heatfields.ergodic.arm_command.SmoothJointCommand`,
  the Eq. 3.13 velocity times a gain (no renormalisation), saturated at ``speed`` times the
  velocity limits, rate-limited to the chain's acceleration and jerk limits, braking before the
  joint limits, with a floor (``floor`` [m], None for none) and self-collision barrier on the link
  capsules;
- ``"constant_speed"`` (the thesis; default of :class:`TipExplorer`, whose drivers give a unit
  direction): HEDAC agents move at constant speed, so the joint velocity is rescaled to move
  the most limited joint at ``speed`` times its velocity limit (the direction of Eq. 3.13 is kept).

Documented behaviours:

- *Manipulability.* ``manipulability="task"`` (default, the thesis) uses the Jacobian's task
  rows (all 6 in 3D; ``vx, vy, wz`` for planar arms). A 3D link moved by fewer than 6 joints
  (e.g. Franka ``link5``) has ``mu = 0`` up to rounding (~1e-9), so its weight is negligible and it acts as a passive
  link (the thesis's "negligible weight" of link 5). ``"translational"`` uses the 3 linear
  rows instead (non-zero for any link with 3 or more joints).
- *Singular configurations* are handled by the damping; no error is raised. If every active
  link has zero weight, uniform link weights are used for that step.
- *Leaving the grid.* With ``reach="require"`` (default) the grid must contain the ball (disk)
  the robot can reach, else :class:`~heatfields.GeometryError`. With ``reach="allow"`` agents
  may leave the grid: they deposit nothing outside it and feel the field continued by screened
  decay from the closest domain point ``x_c``, ``u(x) = u(x_c) exp(-|x - x_c| / sqrt(alpha))``,
  whose gradient pulls them back towards unexplored parts of the boundary.
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, check_positive
from ..errors import GeometryError, InputError
from ..robots.chain import damped_pinv, manipulability
from ..robots.robot import FRANKA_SENSING_LINKS, Robot
from .arm_command import SmoothJointCommand
from .coverage import GridCoverage
from .hedac import HEDAC
from .metrics import normalized_ergodicity
from .smc import SMC

__all__ = ["WholeBodyExplorer", "TipExplorer", "franka_explorer"]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of ``(N, 3)`` arrays (np.cross has a large per-call overhead)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


class _ArmBase:
    """Shared state: robot, configuration, coverage agents, speed scaling, joint limits."""

    def __init__(self, robot: Robot, grid, q0, *, coverage_links, agents, agent_spacing, dt, speed, damping, reach,
                 field_length, rng, command="constant_speed", gain=None, floor=0.0, self_collision=True,
                 agent_surface="capsules"):
        if not isinstance(robot, Robot):
            raise InputError(f"robot must be a heatfields Robot, got {type(robot).__name__}")
        self.robot = robot
        self.chain = robot.chain
        self.grid = grid
        if grid.dim == 2 and not robot.planar:
            raise InputError("a 2D grid needs a planar robot (robots.planar_arm); use a 3D grid for spatial robots")
        if grid.dim == 3 and robot.planar:
            raise InputError("a planar robot explores a 2D grid; got a 3D grid")
        self.q = self.chain.clamp(self.chain.check_q(q0, "q0").astype(np.float64).copy())
        if self.q.ndim != 1:
            raise InputError(f"q0 must be one configuration ({self.chain.n_joints},), got {self.q.shape}")
        self.dt = check_positive(dt, "dt")
        self.speed = check_positive(speed, "speed")
        if self.speed > 1:
            raise InputError(f"speed is a fraction of the joint velocity limits in (0, 1], got {speed}")
        self.damping = (float(damping[0]), float(damping[1]))
        if reach not in ("require", "allow"):
            raise InputError(f"reach must be 'require' or 'allow', got {reach!r}")
        self.reach_mode = reach
        if reach == "require":
            self._check_reach()
        self.field_length = float(field_length)
        spacing = grid.dx if agent_spacing is None else check_positive(agent_spacing, "agent_spacing")
        names = [robot.link_name(l) for l in coverage_links]
        if not names:
            raise InputError("give at least one coverage link")
        self.agents: dict[str, np.ndarray] = {}
        if agents is not None:
            for key, pts in agents.items():
                name = robot.link_name(key)
                P = as_finite_array(pts, f"agents[{key!r}]")
                if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 1:
                    raise InputError(f"agents[{key!r}] must be (P, 3) link-frame points, got {P.shape}")
                self.agents[name] = P
        if agent_surface not in ("capsules", "mesh"):
            raise InputError(f"agent_surface must be 'capsules' or 'mesh', got {agent_surface!r}")
        self.agent_surface = agent_surface
        for name in names:
            if name not in self.agents:
                self.agents.update(robot.sample_agents([name], spacing, rng, surface=agent_surface))
        self.coverage_links = names
        self._link_idx = {name: self.chain.link_index(name) for name in self.agents}
        self.n_steps = 0
        if command not in ("smooth", "constant_speed"):
            raise InputError(f"command must be 'smooth' or 'constant_speed', got {command!r}")
        self.command_kind = command
        self.command = (SmoothJointCommand(robot, self.dt, speed=self.speed, gain=gain, floor=floor,
                                           self_collision=self_collision) if command == "smooth" else None)

    def _check_reach(self):
        g = self.grid
        c = self.robot.base_position()[: g.dim]
        R = self.robot.reach()
        lo, hi = c - R, c + R
        if np.any(lo < g.origin - 1e-12) or np.any(hi > g.upper + 1e-12):
            raise GeometryError(
                f"the grid [{g.origin.tolist()}, {g.upper.tolist()}] does not contain the robot's reach "
                f"(ball of radius {R:.3g} m around {c.tolist()}); enlarge the grid, or pass reach='allow' to let "
                "links leave it (they then feel the field continued by screened decay, see the module docs)"
            )

    # ---------------------------------------------------------------- helpers
    def frames(self) -> np.ndarray:
        return self.chain.fk(self.q)

    def agent_positions(self, frames=None, links=None) -> dict[str, np.ndarray]:
        """World positions ``{link: (P, 3)}`` of the agents on ``links`` (default coverage links)."""
        F = self.frames() if frames is None else frames
        names = self.coverage_links if links is None else [self.robot.link_name(l) for l in links]
        out = {}
        for name in names:
            T = F[self._link_idx[name]]
            out[name] = self.agents[name] @ T[:3, :3].T + T[:3, 3]
        return out

    def _coverage_points(self, F) -> np.ndarray:
        pos = self.agent_positions(F)
        return np.concatenate([pos[n] for n in self.coverage_links])[:, : self.grid.dim]

    def _field_at(self, field: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Value ``(P,)`` and gradient ``(P, d)`` with the screened continuation outside the grid."""
        g = self.grid
        pc = np.clip(p, g.origin, g.upper)
        val, grad = g.interpolate_with_gradient(field, pc, check=False)
        dvec = p - pc
        dist = np.linalg.norm(dvec, axis=1)
        out = dist > 0
        if np.any(out):
            ell = self.field_length
            dec = np.exp(-dist[out] / ell)
            # x_c does not move along clamped axes: their interior gradient does not enter
            g_t = np.where(dvec[out] != 0, 0.0, grad[out])
            grad[out] = dec[:, None] * (g_t - val[out, None] * dvec[out] / (dist[out, None] * ell))
            val[out] = val[out] * dec
        return val, grad

    def _apply(self, qdot: np.ndarray, frames: np.ndarray) -> np.ndarray:
        if self.command is not None:
            qdot, self.command_info = self.command(self.q, qdot, frames)
        else:
            s = np.max(np.abs(qdot) / self.chain.velocity_limit)
            if not np.isfinite(s) or s <= 0:
                qdot = np.zeros_like(qdot)
            else:
                qdot = qdot * (self.speed / s)
        self.q = self.chain.clamp(self.q + qdot * self.dt)
        self.n_steps += 1
        return qdot


class WholeBodyExplorer(_ArmBase):
    """Whole-body ergodic exploration controller and kinematic simulator (Algorithm 1).

    Args:
        robot: a :class:`~heatfields.robots.Robot` (planar for 2D grids).
        hedac: the :class:`~heatfields.ergodic.HEDAC` field (its grid is the domain).
        q0: ``(n,)`` initial configuration [rad] (clamped to the limits).
        active_links: links whose agents drive the robot (names or indices).
        coverage_links: links whose agents add coverage; default ``active_links``.
        agents: optional ``{link: (P, 3)}`` link-frame agent positions; missing coverage links
            are sampled with ``agent_spacing`` (default ``grid.dx``): evenly on segments,
            Poisson-disk on capsules, or (``agent_surface="mesh"``) area-uniform Poisson-disk on
            the link meshes of a robot loaded from a URDF with mesh collision shapes (the capsules
            still give the collision barriers, the link volumes and centres of mass).
        dt: control period [s]. speed: fraction of the joint velocity limits (0, 1] (the constant
            speed, or the saturation of the smooth command).
        command: ``"smooth"`` or ``"constant_speed"`` (module docstring); gain, floor,
            self_collision: of the smooth command
            (:class:`~heatfields.ergodic.arm_command.SmoothJointCommand`).
        local_weighting: Eq. 3.6 (True) or uniform agent weights.
        link_weighting: ``"volume_manipulability"`` (Eq. 3.9) or ``"uniform"``.
        manipulability: ``"task"`` (thesis) or ``"translational"`` (see module docstring).
        damping: ``(eps, lam_max)`` of the damped pseudoinverse.
        reach: ``"require"`` or ``"allow"`` (module docstring).
        length_scale: unit of length [m] for Eq. 3.7-3.8 and the linear Jacobian rows;
            default the sensing (coverage) links' size (module docstring).
        twist: ``"identity"`` (Eq. 3.8, ``omega = m_net``) or ``"inertia"`` (``omega =
            I^-1 m_net`` with the weighted agents' inertia ``I = sum w (|r|^2 1 - r r^T)``, the
            rigid motion that best fits the agents' individual pulls; unit-free).
        rng: seed or Generator for agent sampling.
    """

    def __init__(self, robot: Robot, hedac: HEDAC, q0, *, active_links, coverage_links=None, agents=None,
                 agent_spacing=None, dt: float = 1.0, speed: float = 0.5, local_weighting: bool = True,
                 link_weighting: str = "volume_manipulability", manipulability: str = "task",
                 damping=(1e-2, 1e-1), reach: str = "require", length_scale: float | None = None, twist: str = "identity",
                 command: str = "smooth", gain: float | None = None, floor: float | None = 0.0,
                 self_collision: bool = True, agent_surface: str = "capsules",
                 rng=None):
        if not isinstance(hedac, HEDAC):
            raise InputError(f"hedac must be a HEDAC field, got {type(hedac).__name__}")
        act = [robot.link_name(l) for l in active_links]
        if not act:
            raise InputError("give at least one active link")
        cov = act if coverage_links is None else [robot.link_name(l) for l in coverage_links]
        cov = list(dict.fromkeys(cov + [a for a in act if a not in cov]))
        super().__init__(robot, hedac.grid, q0, coverage_links=cov, agents=agents, agent_spacing=agent_spacing,
                         dt=dt, speed=speed, damping=damping, reach=reach, field_length=np.sqrt(hedac.alpha), rng=rng,
                         command=command, gain=gain, floor=floor, self_collision=self_collision,
                         agent_surface=agent_surface)
        self.hedac = hedac
        self.active_links = act
        self.local_weighting = bool(local_weighting)
        if link_weighting not in ("volume_manipulability", "uniform"):
            raise InputError(f"link_weighting must be 'volume_manipulability' or 'uniform', got {link_weighting!r}")
        self.link_weighting = link_weighting
        if manipulability not in ("task", "translational"):
            raise InputError(f"manipulability must be 'task' or 'translational', got {manipulability!r}")
        self.manipulability_kind = manipulability
        self.rows = list(robot.task_rows)
        self._mrows = self.rows if manipulability == "task" else [0, 1] if robot.planar else [0, 1, 2]
        self._geom = {n: robot.geometry(n) for n in act}
        if length_scale is None:
            length_scale = max(float(np.linalg.norm(self.agents[n].max(0) - self.agents[n].min(0))) for n in self.coverage_links)
            length_scale = length_scale if length_scale > 0 else hedac.grid.dx
        self.length_scale = check_positive(length_scale, "length_scale")
        self._row_scale = np.array([1.0 / self.length_scale] * 3 + [1.0] * 3)
        if twist not in ("identity", "inertia"):
            raise InputError(f"twist must be 'identity' or 'inertia', got {twist!r}")
        self.twist = twist
        self.last: dict = {}

    def link_wrench(self, name: str, F: np.ndarray) -> np.ndarray:
        """Desired twist ``[f_net; m_net]`` ``(6,)`` of an active link (Eq. 3.5-3.8)."""
        T = F[self._link_idx[name]]
        x = self.agents[name] @ T[:3, :3].T + T[:3, 3]
        val, grad = self._field_at(self.hedac.field, x[:, : self.grid.dim])
        if self.grid.dim == 2:
            grad = np.concatenate([grad, np.zeros((grad.shape[0], 1))], axis=1)
        if self.local_weighting:
            wt = np.maximum(val, 0.0)
            s = wt.sum()
            w = wt / s if s > 0 else np.full(len(val), 1.0 / len(val))
        else:
            w = np.full(len(val), 1.0 / len(val))
        f = w[:, None] * grad
        com = T[:3, :3] @ self._geom[name].com + T[:3, 3]
        r = (x - com) / self.length_scale
        m = _cross(r, f).sum(axis=0)
        if self.twist == "inertia":
            I = np.sum(w * np.sum(r * r, axis=1)) * np.eye(3) - (w[:, None] * r).T @ r
            m = np.linalg.pinv(I, rcond=1e-9, hermitian=True) @ m
        return np.concatenate([f.sum(axis=0), m])

    def step(self) -> dict:
        """One control step of Algorithm 1; returns diagnostics (also stored in ``self.last``)."""
        F = self.frames()
        self.hedac.step(self._coverage_points(F))
        z, o = self.chain.joint_axes(F)
        Js, vs, ws, mus = [], [], [], []
        for name in self.active_links:
            v = self.link_wrench(name, F)
            i = self._link_idx[name]
            T = F[i]
            com = T[:3, :3] @ self._geom[name].com + T[:3, 3]
            J = np.zeros((6, self.chain.n_joints))  # geometric Jacobian at the CoM (joints 1..i)
            J[:3, :i] = _cross(z[:i], com - o[:i]).T / self.length_scale
            J[3:, :i] = z[:i].T
            mu = float(manipulability(J[self._mrows]))
            mus.append(mu)
            ws.append(self._geom[name].volume * mu if self.link_weighting == "volume_manipulability" else 1.0)
            Js.append(J[self.rows])
            vs.append(v[self.rows])
        w = np.asarray(ws)
        if not np.any(w > 0):
            w = np.ones_like(w)
        w = w / w.max()
        sw = np.repeat(np.sqrt(w), len(self.rows))
        A = sw[:, None] * np.concatenate(Js)
        b = sw * np.concatenate(vs)
        qdot, lam = damped_pinv(A, b, *self.damping)
        qdot = self._apply(qdot, F)
        self.last = {"qdot": qdot, "link_weights": w, "manipulability": np.asarray(mus), "damping": lam,
                     "jacobians": Js, "twists": vs}
        return self.last

    def ergodicity(self) -> float:
        """Normalised ergodicity (Eq. 3.14) of the coverage agents' coverage."""
        return self.hedac.ergodicity()

    def target_coverage(self) -> dict[str, float]:
        """How the target itself is covered, beside Eq. 3.14 (for sparse targets).

        Eq. 3.14 compares the target with the coverage normalised over *all* cells. When the
        target occupies a small part of the grid (a marked region of a scan) and the links sweep a
        volume hundreds of times larger, almost all coverage mass lies off the target and Eq. 3.14
        stays near ``|p|_2`` however well the target is visited. Returned:

        - ``ergodicity_on_target``: Eq. 3.14 between the target and the coverage restricted to the
          target's cells (``|p|_2 / sum p`` when none is covered, 0 when the restricted coverage is
          proportional to the target);
        - ``target_mass_touched``: the fraction of target mass in cells with any coverage;
        - ``coverage_mass_on_target``: the fraction of coverage mass on the target's cells.
        """
        t = np.asarray(self.hedac.target, dtype=np.float64).ravel()
        c = np.asarray(self.hedac.coverage.raw, dtype=np.float64).ravel()
        on = t > 0
        c_on = np.where(on, c, 0.0)
        if c_on.sum() > 0:
            eps = normalized_ergodicity(t, c_on)
        else:
            eps = float(np.linalg.norm(t / t.sum()))
        return {"ergodicity_on_target": eps,
                "target_mass_touched": float(t[on & (c > 0)].sum() / t[on].sum()),
                "coverage_mass_on_target": float(c[on].sum() / c.sum()) if c.sum() > 0 else 0.0}


class TipExplorer(_ArmBase):
    """A single agent at a point of one link drives the arm (the SMC and passive settings of Fig. 3.3).

    The driver is either a :class:`~heatfields.ergodic.HEDAC` field (the tip follows
    ``grad u``; coverage of all coverage agents feeds the field: the *passive* setting) or an
    :class:`~heatfields.ergodic.SMC` (the tip follows the SMC feedback; SMC's time average uses
    the tip only, and a separate :class:`GridCoverage` of the coverage agents is kept for the
    metric). The desired tip velocity is mapped to joints with the damped pseudoinverse of the
    tip's linear Jacobian.

    Args:
        robot, q0, coverage_links, agents, agent_spacing, dt, speed, damping, reach: as in
            :class:`WholeBodyExplorer`.
        driver: HEDAC or SMC.
        link: the link carrying the driving agent; default the last link.
        tip: ``(3,)`` its position in the link frame [m]; default the frame origin (the tip of a
            planar arm's last link).
    """

    def __init__(self, robot: Robot, driver, q0, *, link=None, tip=(0.0, 0.0, 0.0), coverage_links=None, agents=None,
                 agent_spacing=None, dt: float = 1.0, speed: float = 0.5, damping=(1e-2, 1e-1), reach: str = "require",
                 footprint_sigma=None, command: str = "constant_speed", rng=None):
        if not isinstance(driver, (HEDAC, SMC)):
            raise InputError(f"driver must be a HEDAC or an SMC, got {type(driver).__name__}")
        link = robot.chain.n_joints if link is None else link
        name = robot.link_name(link)
        cov = [name] if coverage_links is None else [robot.link_name(l) for l in coverage_links]
        ell = np.sqrt(driver.alpha) if isinstance(driver, HEDAC) else driver.grid.dx
        super().__init__(robot, driver.grid, q0, coverage_links=cov, agents=agents, agent_spacing=agent_spacing,
                         dt=dt, speed=speed, damping=damping, reach=reach, field_length=ell, rng=rng, command=command)
        self.driver = driver
        self.link = name
        self.tip = as_finite_array(tip, "tip", shape=(3,))
        self.coverage = driver.coverage if isinstance(driver, HEDAC) else GridCoverage(driver.grid, sigma=footprint_sigma)
        self._rows = [0, 1] if robot.planar else [0, 1, 2]
        self.last: dict = {}

    def step(self) -> dict:
        F = self.frames()
        pts = self._coverage_points(F)
        T = F[self.chain.link_index(self.link)]
        x = (T[:3, :3] @ self.tip + T[:3, 3])[None, : self.grid.dim]
        if isinstance(self.driver, HEDAC):
            self.driver.step(pts)
            _, g = self._field_at(self.driver.field, x)
            n = np.linalg.norm(g[0])
            direction = g[0] / n if n > 0 else np.zeros(self.grid.dim)
        else:
            self.coverage.deposit(pts)
            self.driver.add_samples(np.clip(x, self.grid.origin, self.grid.upper))
            direction = self.driver.direction(np.clip(x, self.grid.origin, self.grid.upper))[0]
        J = self.chain.jacobian(self.q, self.link, self.tip[None, :], frames=F)[0][self._rows]
        qdot, lam = damped_pinv(J, direction, *self.damping)
        qdot = self._apply(qdot, F)
        self.last = {"qdot": qdot, "damping": lam, "direction": direction}
        return self.last

    def ergodicity(self) -> float:
        target = self.driver.target
        return normalized_ergodicity(target, self.coverage.raw)


def franka_explorer(grid, robot: Robot, agents, q0, active_links, *, alpha_cells: float = 4.0, n_k: int = 3,
                    coverage_gain: float = 0.2, dt: float = 0.05, speed: float | None = None,
                    manipulability: str = "task", command: str = "smooth") -> WholeBodyExplorer:
    """The Franka whole-body explorer of thesis Fig. 3.4-3.5: uniform target on ``grid``,
    non-stationary HEDAC with ``alpha = alpha_cells dx^2`` and ``n_k`` explicit steps, coverage
    by the agents on :data:`~heatfields.robots.FRANKA_SENSING_LINKS` (links 5-7), the given
    ``active_links`` driving, agents allowed to leave the grid (``reach="allow"``).

    The defaults are the tuned values of the experiments (coverage gain 0.2, ``alpha`` 4 cell^2,
    ``n_k`` 3, ``dt`` 0.05 s, half the joint-velocity limits); ``agents`` as from
    :func:`heatfields.robots.franka_sensing_agents`. ``speed`` defaults to 0.5 for
    ``command="constant_speed"`` (the thesis) and to 1 (saturation at the limits only) for the
    smooth command, whose speed follows the field's pull.
    """
    speed = (1.0 if command == "smooth" else 0.5) if speed is None else speed
    h = HEDAC(grid, np.ones(grid.shape), alpha=alpha_cells * grid.dx**2, n_k=n_k, coverage_gain=coverage_gain)
    return WholeBodyExplorer(robot, h, q0, active_links=active_links, coverage_links=list(FRANKA_SENSING_LINKS),
                             agents=agents, dt=dt, speed=speed, reach="allow", manipulability=manipulability,
                             command=command)
