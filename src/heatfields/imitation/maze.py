"""2-D maze with walls and apertures (thesis Sec. 5.4.2, Fig. 5.8-5.9).

The workspace is ``[0, width] x [0, height]`` [m] with vertical walls; each wall has one
aperture (gap). Demonstrations are collected in the nominal layout (start left of the first
wall, through every gap in turn, goal right of the last wall); at test time the gap centres
are shifted. Poses are SE(3) with the position in the plane ``z = 0`` and the identity
rotation; controllers use the planar twist mask (vx, vy).

Collision handling: a step ``p -> p + delta`` is resolved one axis at a time (x, then y)
against the walls (and the workspace boundary) inflated by the agent radius; a blocked axis
stops at the wall face. The walls are axis-aligned, so the blocked axis is the contact
normal and the other axis the tangent. Coulomb friction with coefficient ``mu``: the
penetrating part ``b_n`` of the normal displacement is removed and the tangential
displacement is shortened by ``mu |b_n|`` (stopping at zero, never reversing), i.e. the
tangential impulse is bounded by ``mu`` times the normal impulse that stopped the agent.
``mu = 0`` is the frictionless per-axis model (a blocked agent slides the full tangential
step along the wall). The default ``MAZE_FRICTION = 0.5`` is a typical dry-contact value
(0.3-0.6 for plastic, wood or metal pairs). The agent never enters a wall or leaves the
workspace.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .._validation import as_finite_array, as_rng, check_int, check_nonnegative, check_positive
from ..errors import InputError
from ..lie import SE3HeatKernel, make_pose
from .adaptive import AdaptiveErgodicImitation, ImitationConfig
from .controller import ControllerConfig
from .dataset import DemonstrationSet
from .target import DiffusionConfig

__all__ = ["MazeLayout", "Maze", "maze_demonstrations", "sample_layouts", "EpisodeResult", "run_maze_episode",
           "PLANAR_MASK", "PLANAR_AXES", "maze_policy", "MAZE_TAU", "MAZE_DT", "MAZE_V_MAX", "MAZE_FRICTION",
           "MAZE_CHUNK", "Contact", "path_deviation"]

#: Twist mask of planar tasks: (vx, vy) active.
PLANAR_MASK = (True, True, False, False, False, False)
#: Translation axes of planar tasks.
PLANAR_AXES = (True, True, False)

#: SE(3) product-kernel diffusion time of the planar tasks (the thesis value) [m^2]
MAZE_TAU = 0.01
#: control period of the planar tasks [s]
MAZE_DT = 0.1
#: speed limit of the planar tasks [m/s]
MAZE_V_MAX = 0.15
#: default Coulomb friction coefficient of the maze walls (typical dry contact)
MAZE_FRICTION = 0.5
#: retrieved chunk length of the maze pipeline [samples]: the plan's reach H_p v_max dt / 1 cm
MAZE_CHUNK = 15

_EPS = 1e-9


def maze_policy(ds: DemonstrationSet, *, fixed_theta: float | None = None, tau: float = MAZE_TAU,
                n_particles: int = 200, n_neighbors: int = 5, unique_demos: bool = False,
                chunk_horizon: int = MAZE_CHUNK) -> AdaptiveErgodicImitation:
    """The planar adaptive ergodic imitation pipeline of the maze experiments (Sec. 5.4.2):
    SE(3) heat kernel with diffusion time ``tau``, ``M = n_particles`` target particles diffused
    in the plane only (no rotation), a receding horizon ``H_p = 10`` with memory ``T_m = 100``,
    ``dt = MAZE_DT``, speed limit ``MAZE_V_MAX`` and the planar twist mask (vx, vy); retrieval of
    ``n_neighbors`` demonstration chunks of ``chunk_horizon`` samples.

    The chunk spans the distance the plan can reach: ``MAZE_CHUNK = 15`` samples of the 1 cm
    demonstrations = ``H_p v_max dt`` = 15 cm. The MMD of Eq. 5.11 is smallest when the
    plan's poses are distributed like the target; a chunk three times longer than the plan's
    reach (30 samples, the earlier default) puts the target's mass ahead of anything the plan
    can reach, so the optimal plan heads for the middle of the chunk and cuts the corners of
    the demonstrated path (4.9 cm off it on the nominal layout, into the walls beside the
    second gap; 2-4 wall contacts per run, and stuck on them under friction).

    Args:
        ds: the demonstrations (e.g. :func:`maze_demonstrations`).
        fixed_theta: a fixed diffusion modulation ``theta`` (None: adapted online, Eq. 5.4).
        tau: kernel diffusion time [m^2].
        n_particles: target particles ``M``.
        n_neighbors: retrieved chunks per step.
        unique_demos: retrieve at most one chunk per demonstration.
    """
    return AdaptiveErgodicImitation(
        ds, SE3HeatKernel(tau),
        controller=ControllerConfig(horizon=10, dt=MAZE_DT, v_max=MAZE_V_MAX, w_ctrl=1e-2, memory_length=100,
                                    dof_mask=PLANAR_MASK),
        diffusion=DiffusionConfig(n_particles=n_particles, translation_axes=PLANAR_AXES, rotation=False),
        config=ImitationConfig(n_neighbors=n_neighbors, chunk_horizon=chunk_horizon, fixed_theta=fixed_theta,
                               unique_demos=unique_demos),
    )


@dataclass(frozen=True)
class MazeLayout:
    """Geometry of the maze [m].

    Attributes:
        width, height: workspace size.
        walls_x: x of each wall's centre line.
        wall_thickness: wall thickness.
        gap_centers: y of each aperture's centre (one per wall).
        gap_width: aperture height.
        start, goal: agent start and goal positions (x, y).
        goal_radius: success when the agent is within this distance of the goal.
        agent_radius: walls are inflated by this radius.
    """

    width: float = 1.0
    height: float = 1.0
    walls_x: tuple = (0.35, 0.65)
    wall_thickness: float = 0.05
    gap_centers: tuple = (0.4, 0.6)
    gap_width: float = 0.06
    start: tuple = (0.08, 0.4)
    goal: tuple = (0.92, 0.6)
    goal_radius: float = 0.05
    agent_radius: float = 0.01

    def __post_init__(self):
        check_positive(self.width, "width")
        check_positive(self.height, "height")
        check_positive(self.wall_thickness, "wall_thickness")
        check_positive(self.gap_width, "gap_width")
        check_positive(self.goal_radius, "goal_radius")
        check_nonnegative(self.agent_radius, "agent_radius")
        if len(self.walls_x) != len(self.gap_centers) or len(self.walls_x) == 0:
            raise InputError(f"need one gap centre per wall, got {len(self.walls_x)} walls and {len(self.gap_centers)} gaps")
        if self.gap_width <= 2 * self.agent_radius:
            raise InputError(f"gap_width {self.gap_width} must exceed the agent diameter {2 * self.agent_radius}")

    def shifted(self, offsets: Sequence[float] | np.ndarray) -> MazeLayout:
        """Layout with gap centres moved by ``offsets`` [m] (clipped to keep the gap inside)."""
        off = as_finite_array(offsets, "offsets").reshape(-1)
        if off.shape[0] != len(self.gap_centers):
            raise InputError(f"offsets must have one entry per gap ({len(self.gap_centers)}), got {off.shape[0]}")
        lo, hi = 0.5 * self.gap_width, self.height - 0.5 * self.gap_width
        return replace(self, gap_centers=tuple(float(np.clip(g + o, lo, hi)) for g, o in zip(self.gap_centers, off)))

    def displacement(self, nominal: MazeLayout) -> float:
        """Gap displacement (Sec. 5.4.2): ``max_i |g_i - g_i^nominal| / g_i^nominal`` (fraction)."""
        return float(max(abs(a - b) / b for a, b in zip(self.gap_centers, nominal.gap_centers)))

    def rectangles(self) -> np.ndarray:
        """Wall rectangles ``(n, 4)`` as ``[xmin, xmax, ymin, ymax]`` (not inflated)."""
        rects = []
        h = 0.5 * self.wall_thickness
        for x, g in zip(self.walls_x, self.gap_centers):
            lo, hi = g - 0.5 * self.gap_width, g + 0.5 * self.gap_width
            if lo > 0:
                rects.append([x - h, x + h, 0.0, lo])
            if hi < self.height:
                rects.append([x - h, x + h, hi, self.height])
        return np.array(rects, dtype=np.float64).reshape(-1, 4)


@dataclass(frozen=True)
class Contact:
    """Outcome of one resolved step: ``blocked`` ``(2,)`` the penetrating displacement removed per
    axis [m] (x, y; >= 0), ``friction`` ``(2,)`` the tangential displacement removed by friction [m]."""

    blocked: np.ndarray
    friction: np.ndarray

    @property
    def touching(self) -> bool:
        """True when the step hit a wall or the workspace boundary."""
        return bool(np.any(self.blocked > 0.0))


class Maze:
    """Collision-handling 2-D maze built from a :class:`MazeLayout`.

    Args:
        layout: the geometry (default :class:`MazeLayout`).
        friction: Coulomb coefficient ``mu >= 0`` of walls and boundary (module docstring);
            0 is the frictionless sliding model.

    :meth:`step_pose` stores the last step's :class:`Contact` in :attr:`last_contact`.
    """

    def __init__(self, layout: MazeLayout | None = None, friction: float = MAZE_FRICTION):
        self.layout = layout or MazeLayout()
        self.friction = check_nonnegative(friction, "friction")
        L = self.layout
        r = L.agent_radius
        self.rects = L.rectangles()
        self._inflated = self.rects + np.array([-r, r, -r, r])
        self.bounds = np.array([r, L.width - r, r, L.height - r])
        self.last_contact = Contact(np.zeros(2), np.zeros(2))
        if self.collides(L.start) or self.collides(L.goal):
            raise InputError("start or goal lies inside a wall of the maze layout")

    def collides(self, p: Any) -> bool:
        """True when point ``p`` (x, y) is inside an inflated wall or outside the workspace."""
        x, y = float(p[0]), float(p[1])
        b = self.bounds
        if x < b[0] - _EPS or x > b[1] + _EPS or y < b[2] - _EPS or y > b[3] + _EPS:
            return True
        R = self._inflated
        return bool(np.any((x > R[:, 0]) & (x < R[:, 1]) & (y > R[:, 2]) & (y < R[:, 3])))

    def _sweep_x(self, x: float, y: float, dx: float) -> float:
        R, b = self._inflated, self.bounds
        xn = x + dx
        rows = (y > R[:, 2]) & (y < R[:, 3])
        for xmin, xmax in R[rows, :2]:
            if dx > 0 and x <= xmin + _EPS and xn > xmin:
                xn = min(xn, xmin - _EPS)
            elif dx < 0 and x >= xmax - _EPS and xn < xmax:
                xn = max(xn, xmax + _EPS)
        return min(max(xn, b[0]), b[1])

    def _sweep_y(self, x: float, y: float, dy: float) -> float:
        R, b = self._inflated, self.bounds
        yn = y + dy
        cols = (x > R[:, 0]) & (x < R[:, 1])
        for ymin, ymax in R[cols, 2:]:
            if dy > 0 and y <= ymin + _EPS and yn > ymin:
                yn = min(yn, ymin - _EPS)
            elif dy < 0 and y >= ymax - _EPS and yn < ymax:
                yn = max(yn, ymax + _EPS)
        return min(max(yn, b[2]), b[3])

    def resolve(self, p: Any, delta: Any) -> tuple[np.ndarray, Contact]:
        """Resolve the step ``p -> p + delta`` [m] (x then y, Coulomb friction ``self.friction``);
        returns the new (x, y) and the :class:`Contact`."""
        x, y = float(p[0]), float(p[1])
        dx, dy = float(delta[0]), float(delta[1])
        mu = self.friction
        xn = self._sweep_x(x, y, dx)
        bx = abs(x + dx - xn)  # penetration removed along x (the normal of a vertical face)
        dy_f = dy
        if bx > 0.0 and mu > 0.0:  # friction on the tangential (y) motion
            dy_f = np.sign(dy) * max(abs(dy) - mu * bx, 0.0)
        yn = self._sweep_y(xn, y, dy_f)
        by = abs(y + dy_f - yn)
        fx = 0.0
        if by > 0.0 and mu > 0.0 and xn != x:  # a horizontal face: friction on the x motion
            xf = x + np.sign(xn - x) * max(abs(xn - x) - mu * by, 0.0)
            if self._sweep_y(xf, y, dy_f) == yn:  # the same face stops the y motion at xf
                fx, xn = abs(xn - xf), xf
        out = np.array([xn, yn])
        self.last_contact = Contact(np.array([bx, by]), np.array([fx, abs(dy - dy_f)]))
        return out, self.last_contact

    def move(self, p: Any, delta: Any) -> np.ndarray:
        """Resolve the step ``p -> p + delta`` (see :meth:`resolve`); returns the new (x, y)."""
        return self.resolve(p, delta)[0]

    def reached_goal(self, p: Any) -> bool:
        g = self.layout.goal
        return bool(np.hypot(p[0] - g[0], p[1] - g[1]) <= self.layout.goal_radius)

    def step_pose(self, X: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
        """Execute a planar body twist for ``dt``: new pose after collision handling."""
        delta = X[:3, :3] @ (np.asarray(twist[:3], dtype=np.float64) * dt)
        out = X.copy()
        out[:2, 3] = self.move(X[:2, 3], delta[:2])
        out[2, 3] = 0.0
        return out


def _resample(path: np.ndarray, ds: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(int(np.ceil(s[-1] / ds)), 1)
    t = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(t, s, path[:, i]) for i in range(path.shape[1])], axis=1)


def _round_corners(way: np.ndarray, radius: float, n_arc: int = 8) -> np.ndarray:
    """Replace interior corners of a polyline by quadratic Bezier arcs of size ``radius``."""
    out = [way[0]]
    for i in range(1, len(way) - 1):
        a, b, c = way[i - 1], way[i], way[i + 1]
        ra = min(radius, 0.5 * np.linalg.norm(b - a))
        rc = min(radius, 0.5 * np.linalg.norm(c - b))
        p0 = b + (a - b) / max(np.linalg.norm(a - b), 1e-12) * ra
        p2 = b + (c - b) / max(np.linalg.norm(c - b), 1e-12) * rc
        t = np.linspace(0, 1, n_arc)[:, None]
        out.extend((1 - t) ** 2 * p0 + 2 * (1 - t) * t * b + t**2 * p2)
    out.append(way[-1])
    return np.array(out)


def maze_demonstrations(layout: MazeLayout | None = None, n_demos: int = 5, *, step: float = 0.01,
                        jitter: float | None = None, rng: Any = None) -> DemonstrationSet:
    """Collision-free demonstrations in ``layout`` (the nominal maze), as a :class:`DemonstrationSet`.

    Each demonstration runs from (a jittered) start horizontally through the first gap, turns
    between the walls to the height of the next gap, and so on to the goal, with rounded
    corners, sampled every ``step`` [m]. ``jitter`` (default a quarter of the free gap) moves
    the waypoints vertically so the demonstrations differ but still pass every gap.
    """
    L = layout or MazeLayout()
    n_demos = check_int(n_demos, "n_demos", minimum=1)
    step = check_positive(step, "step")
    gen = as_rng(rng)
    free = 0.5 * L.gap_width - L.agent_radius
    jit = 0.25 * free if jitter is None else check_nonnegative(jitter, "jitter")
    maze = Maze(L)
    demos: list = []
    attempts = 0
    while len(demos) < n_demos:
        attempts += 1
        if attempts > 50 * n_demos:
            raise InputError("could not generate collision-free demonstrations; widen the gaps or reduce jitter")
        ys = [g + gen.uniform(-jit, jit) for g in L.gap_centers]
        pts = [np.array(L.start)]
        x_prev = L.start[0]
        walls = list(L.walls_x)
        for i, (xw, y) in enumerate(zip(walls, ys)):
            if i == 0:
                pts.append(np.array([0.5 * (x_prev + xw), ys[0]]))
            nxt = 0.5 * (xw + walls[i + 1]) if i + 1 < len(walls) else 0.5 * (xw + L.goal[0])
            pts.append(np.array([nxt, y]))
            if i + 1 < len(walls):
                pts.append(np.array([nxt, ys[i + 1]]))
        pts.append(np.array(L.goal))
        way = np.array(pts)
        way[0, 1] = L.start[1]
        path = _resample(_round_corners(way, 0.04), step)
        if any(maze.collides(p) for p in path) or any(
            np.linalg.norm(maze.move(a, b - a) - b) > 1e-6 for a, b in zip(path[:-1], path[1:])
        ):
            continue
        P = np.zeros((len(path), 3))
        P[:, :2] = path
        demos.append(make_pose(p=P))
    return DemonstrationSet(demos)


def sample_layouts(nominal: MazeLayout, n: int, sigma: float = 0.05, rng: Any = None) -> list[MazeLayout]:
    """``n`` test layouts with every gap centre shifted by an independent ``N(0, sigma^2)`` offset [m]."""
    n = check_int(n, "n", minimum=1)
    sigma = check_nonnegative(sigma, "sigma")
    gen = as_rng(rng)
    return [nominal.shifted(gen.normal(0.0, sigma, size=len(nominal.gap_centers))) for _ in range(n)]


def path_deviation(path: Any, reference: Any) -> np.ndarray:
    """Distance [m] of every point of ``path`` ``(n, 2)`` to the nearest reference polyline.

    ``reference``: a :class:`DemonstrationSet` (its demonstrations' x, y) or a sequence of
    ``(m, 2)`` polylines; distances are to the segments, not only to their samples.
    """
    P = as_finite_array(path, "path")
    if P.ndim != 2 or P.shape[1] != 2:
        raise InputError(f"path must have shape (n, 2), got {P.shape}")
    lines = [D[:, :2, 3] for D in reference.demos] if isinstance(reference, DemonstrationSet) else [
        as_finite_array(r, "reference") for r in reference]
    best = np.full(len(P), np.inf)
    for C in lines:
        if C.ndim != 2 or C.shape[1] != 2 or len(C) == 0:
            raise InputError(f"each reference polyline must have shape (m, 2), got {C.shape}")
        if len(C) == 1:
            best = np.minimum(best, np.linalg.norm(P - C[0], axis=1))
            continue
        A, B = C[:-1], C[1:]
        AB = B - A
        L2 = np.maximum(np.einsum("ij,ij->i", AB, AB), 1e-300)
        t = np.clip(np.einsum("nij,ij->ni", P[:, None] - A[None], AB) / L2, 0.0, 1.0)
        d = np.linalg.norm(P[:, None] - (A[None] + t[..., None] * AB[None]), axis=2)
        best = np.minimum(best, d.min(axis=1))
    return best


@dataclass
class EpisodeResult:
    """One maze episode.

    Attributes:
        success: the goal was reached within the budget.
        steps: control steps taken (the completion time when successful).
        path: ``(steps + 1, 2)`` positions [m].
        theta: per-step diffusion modulation (empty for baselines).
        contact_steps: steps whose motion was stopped by a wall or the workspace boundary.
        contacts: separate contact events (runs of consecutive contact steps).
        contact_time: ``contact_steps * dt`` [s].
        deviation: ``(steps + 1,)`` distance of each position to the nearest demonstration [m]
            (empty when no reference was given).
        in_aperture: ``(steps + 1,)`` True where the position lies within a wall's x range
            (inflated by the agent radius), i.e. inside an aperture, where the free play is
            ``gap_width / 2 - agent_radius``.
    """

    success: bool
    steps: int
    path: np.ndarray
    theta: np.ndarray = field(default_factory=lambda: np.zeros(0))
    contact_steps: int = 0
    contacts: int = 0
    contact_time: float = 0.0
    deviation: np.ndarray = field(default_factory=lambda: np.zeros(0))
    in_aperture: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    @property
    def aperture_deviation(self) -> float:
        """Largest distance to the demonstrations inside the apertures [m] (nan without a
        reference or when the path never entered an aperture)."""
        if not len(self.deviation) or not np.any(self.in_aperture):
            return float("nan")
        return float(self.deviation[self.in_aperture].max())

    @property
    def max_deviation(self) -> float:
        """Largest distance to the demonstrations [m] (nan without a reference)."""
        return float(self.deviation.max()) if len(self.deviation) else float("nan")

    @property
    def mean_deviation(self) -> float:
        """Mean distance to the demonstrations [m] (nan without a reference)."""
        return float(self.deviation.mean()) if len(self.deviation) else float("nan")


def run_maze_episode(policy: Any, maze: Maze, *, max_steps: int = 1000, dt: float = 0.1, rng: Any = None,
                     record_theta: bool = True, reference: Any = None) -> EpisodeResult:
    """Run ``policy`` (``reset()``, ``act(X, rng) -> twist``) in ``maze`` from the start until the goal
    is reached or ``max_steps`` control steps have passed.

    Wall contacts are counted from :attr:`Maze.last_contact`; with ``reference`` (the
    demonstrations, see :func:`path_deviation`) the deviation of the path from them is recorded.
    """
    max_steps = check_int(max_steps, "max_steps", minimum=1)
    dt = check_positive(dt, "dt")
    gen = as_rng(rng)
    policy.reset()
    X = make_pose(p=[maze.layout.start[0], maze.layout.start[1], 0.0])
    path = [X[:2, 3].copy()]
    thetas = []
    touching = []
    success = False
    steps = max_steps
    for t in range(max_steps):
        u = policy.act(X, gen)
        X = maze.step_pose(X, u, dt)
        touching.append(maze.last_contact.touching)
        path.append(X[:2, 3].copy())
        if record_theta and hasattr(policy, "modulator"):
            thetas.append(policy.modulator.theta)
        if maze.reached_goal(X[:2, 3]):
            success, steps = True, t + 1
            break
    P = np.array(path)
    c = np.array(touching, dtype=bool)
    events = int(c[0]) + int(np.sum(c[1:] & ~c[:-1])) if len(c) else 0
    dev = path_deviation(P, reference) if reference is not None else np.zeros(0)
    R = maze._inflated
    inside = np.zeros(len(P), dtype=bool)
    for x0, x1 in {(float(a), float(b)) for a, b in R[:, :2]}:
        inside |= (P[:, 0] >= x0) & (P[:, 0] <= x1)
    return EpisodeResult(success, steps, P, np.array(thetas), contact_steps=int(c.sum()), contacts=events,
                         contact_time=float(c.sum()) * dt, deviation=dev, in_aperture=inside)
