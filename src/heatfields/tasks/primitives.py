"""Local action primitives (thesis Sec. 6.2.4, Fig. 6.1B): small closed-loop policies whose
actions are expressed in the local frames of a diffused orientation field.

At each step the controller queries the field at the tool position ``x_t`` for the local
frame ``F = [e1, e2, e3]`` (e1 = local x along the surface towards the goal keypoint, e3 =
local z away from the surface, e2 = e3 x e1), the signed distance to the surface and the
geodesic progress, picks an action ``a_t`` in local coordinates from its current phase, and
moves (Eq. 6.7)::

    x_{t+1} = x_t + delta * F(x_t) a_t

Phases change on the progress towards the keypoints (0 at the start keypoint, 1 at the goal)
and on the distance to the surface. The action components are dimensionless (``|a_i| <= 1``);
the step ``delta`` [m] sets the speed. During contact phases the z-action regulates the
surface distance to a commanded value: ``a_z = -clip(gain (d - d_cmd) / delta, -1, 1)``.

Because the actions are written in local frames, the same primitive transfers unchanged to
objects of other shapes and poses; only the field changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import check_int, check_nonnegative, check_positive
from ..errors import InputError

__all__ = [
    "Observation",
    "LocalPrimitive",
    "Peel",
    "Slice",
    "Cover",
    "Follow",
]


@dataclass
class Observation:
    """What a primitive sees at one control step.

    Attributes:
        position: ``(3,)`` tool position [m].
        frame: ``(3, 3)`` local frame at the position (columns x, y, z in world coordinates).
        distance: signed distance to the surface [m] (> 0 outside, along local z).
        progress: geodesic progress in [0, 1] (0 at the start keypoint, 1 at the goal).
        step: the step length ``delta`` [m] of the controller.
        t: step counter.
    """

    position: np.ndarray
    frame: np.ndarray
    distance: float
    progress: float
    step: float
    t: int = 0


class LocalPrimitive:
    """Base class: a finite-state policy in local frames.

    Subclasses implement :meth:`_act` returning the local action ``(3,)`` for the current
    :attr:`phase` and change phases with :meth:`_enter`. :attr:`latched` asks the controller to
    keep the frame fixed (e.g. a straight knife cut through the object).
    """

    name = "primitive"
    phases: tuple[str, ...] = ()
    tracking_phases: tuple[str, ...] = ()
    #: phases that bring the tool to :attr:`commanded_distance` (the rollout's lost-contact
    #: guard ends the run when the distance error keeps growing in them: no surface to reach)
    approach_phases: tuple[str, ...] = ()

    @property
    def commanded_distance(self) -> float:
        """The surface distance [m] held during :attr:`tracking_phases`."""
        return float(getattr(self, "distance", getattr(self, "hover", 0.0)))

    def __init__(self, gain: float = 0.5):
        self.gain = check_positive(gain, "gain")
        self.phase = "idle"
        self.done = False
        self.latched = False
        self.events: list[tuple[int, str]] = []
        self._anchor: np.ndarray | None = None
        self._t = 0

    def reset(self, obs: Observation) -> None:
        self.done = False
        self.latched = False
        self.events = []
        self._t = obs.t
        self._begin(obs)

    def _begin(self, obs: Observation) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _enter(self, phase: str, obs: Observation) -> None:
        self.phase = phase
        self._anchor = np.array(obs.position, dtype=np.float64)
        self.events.append((obs.t, phase))

    def _moved(self, obs: Observation) -> float:
        """Distance [m] travelled (straight line) since the current phase began."""
        return float(np.linalg.norm(obs.position - self._anchor))

    def _hold(self, obs: Observation, d_cmd: float) -> float:
        """z-action regulating the signed surface distance to ``d_cmd`` [m]."""
        return -float(np.clip(self.gain * (obs.distance - d_cmd) / obs.step, -1.0, 1.0))

    def act(self, obs: Observation) -> np.ndarray:
        """Local action ``(3,)`` for this observation (and phase changes)."""
        if self.done:
            return np.zeros(3)
        a = self._act(obs)
        return np.asarray(a, dtype=np.float64)

    def _act(self, obs: Observation) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _finish(self, obs: Observation) -> np.ndarray:
        self.done = True
        self._enter("done", obs)
        return np.zeros(3)


class Peel(LocalPrimitive):
    """Peeling (Fig. 6.1B ii): several strokes along the local x-axis in contact, joined by
    lift, side-step and (for one-directional peeling) return moves.

    One stroke runs from progress ``start`` to ``end`` keeping the surface distance at
    ``distance``. Bidirectional peeling (default) alternates the stroke direction, so after a
    stroke the tool lifts to ``lift_height``, side-steps ``side_step`` [m] along local y and
    descends for the next stroke in the opposite direction; one-directional peeling lifts,
    returns along -x at ``lift_height`` to ``start``, side-steps and descends.

    ``centred=False`` (default) puts stroke ``k`` at ``k side_step`` along local y from the
    first; ``centred=True`` alternates sides around the first stroke (offsets 0, +s, -s, +2s,
    -2s, ...: side steps of s, 2s, 3s, ... with alternating signs), which keeps the strokes on
    a partial scan that is narrow across the stroke direction.

    Phases: approach, peel, lift, side_step, return, descend, done.
    """

    name = "peel"
    phases = ("approach", "peel", "lift", "side_step", "return", "descend", "done")
    tracking_phases = ("peel",)
    approach_phases = ("approach", "descend")

    def __init__(
        self,
        n_peels: int = 3,
        *,
        bidirectional: bool = True,
        start: float = 0.1,
        end: float = 0.9,
        distance: float = 0.0,
        lift_height: float = 0.01,
        side_step: float = 0.01,
        gain: float = 0.5,
        centred: bool = False,
    ):
        super().__init__(gain)
        self.centred = bool(centred)
        self.n_peels = check_int(n_peels, "n_peels", minimum=1)
        self.bidirectional = bool(bidirectional)
        if not 0.0 <= start < end <= 1.0:
            raise InputError(f"need 0 <= start < end <= 1 (progress), got start={start}, end={end}")
        self.start, self.end = float(start), float(end)
        self.distance = float(distance)
        self.lift_height = check_positive(lift_height, "lift_height")
        if self.lift_height <= self.distance:
            raise InputError(f"lift_height ({lift_height} m) must exceed the contact distance ({distance} m)")
        self.side_step = check_nonnegative(side_step, "side_step")
        self.peels_done = 0
        self.direction = 1.0

    def _begin(self, obs):
        self.peels_done = 0
        self.direction = 1.0
        self._enter("approach", obs)

    def _act(self, obs):
        p, d = obs.progress, obs.distance
        if self.phase in ("approach", "descend"):
            if d <= self.distance + 0.25 * obs.step:
                self._enter("peel", obs)
            else:
                return np.array([0.0, 0.0, self._hold(obs, self.distance)])
        if self.phase == "peel":
            reached = p >= self.end if self.direction > 0 else p <= self.start
            if reached:
                self.peels_done += 1
                if self.peels_done >= self.n_peels:
                    return self._finish(obs)
                self._enter("lift", obs)
            else:
                return np.array([self.direction, 0.0, self._hold(obs, self.distance)])
        if self.phase == "lift":
            if d >= self.lift_height - 0.25 * obs.step:
                if self.bidirectional:
                    self.direction = -self.direction
                    self._enter("side_step", obs)
                else:
                    self._enter("return", obs)
            else:
                return np.array([0.0, 0.0, 1.0])
        if self.phase == "return":
            if p <= self.start:
                self._enter("side_step", obs)
            else:
                return np.array([-1.0, 0.0, self._hold(obs, self.lift_height)])
        if self.phase == "side_step":
            k = self.peels_done if self.centred else 1
            sign = (1.0 if self.peels_done % 2 == 1 else -1.0) if self.centred else 1.0
            if self._moved(obs) >= k * self.side_step:
                self._enter("descend", obs)
                return np.array([0.0, 0.0, self._hold(obs, self.distance)])
            return np.array([0.0, sign, self._hold(obs, self.lift_height)])
        return np.zeros(3)


class Slice(LocalPrimitive):
    """Slicing (Fig. 6.1B i): slide along the object at a hover height, and at evenly spaced
    progress values cut straight down through it and lift out again.

    ``n_slices`` cuts at progress ``linspace(start, end, n_slices)``; each cut goes
    ``depth`` [m] below the surface along the frame latched at the cut's start (a knife
    moves straight), then lifts back to ``hover`` [m].

    Phases: approach, slide, cut, lift, done.
    """

    name = "slice"
    phases = ("approach", "slide", "cut", "lift", "done")
    tracking_phases = ("slide",)
    approach_phases = ("approach",)

    def __init__(self, n_slices: int = 4, *, start: float = 0.2, end: float = 0.8, hover: float = 0.01, depth: float = 0.01, gain: float = 0.5):
        super().__init__(gain)
        self.n_slices = check_int(n_slices, "n_slices", minimum=1)
        if not 0.0 <= start <= end <= 1.0:
            raise InputError(f"need 0 <= start <= end <= 1 (progress), got start={start}, end={end}")
        self.targets = np.linspace(start, end, self.n_slices)
        self.hover = check_positive(hover, "hover")
        self.depth = check_positive(depth, "depth")
        self.slices_done = 0

    def _begin(self, obs):
        self.slices_done = 0
        self._enter("approach", obs)

    def _act(self, obs):
        p, d = obs.progress, obs.distance
        if self.phase == "approach":
            if abs(d - self.hover) <= 0.5 * obs.step:
                self._enter("slide", obs)
            else:
                return np.array([0.0, 0.0, self._hold(obs, self.hover)])
        if self.phase == "slide":
            if p >= self.targets[self.slices_done]:
                self.latched = True
                self._enter("cut", obs)
            else:
                return np.array([1.0, 0.0, self._hold(obs, self.hover)])
        if self.phase == "cut":
            if self._moved(obs) >= self.hover + self.depth - 0.5 * obs.step:
                self._enter("lift", obs)
            else:
                return np.array([0.0, 0.0, -1.0])
        if self.phase == "lift":
            if d >= self.hover - 0.5 * obs.step:
                self.latched = False
                self.slices_done += 1
                if self.slices_done >= self.n_slices:
                    return self._finish(obs)
                self._enter("slide", obs)
                return np.array([1.0, 0.0, self._hold(obs, self.hover)])
            return np.array([0.0, 0.0, 1.0])
        return np.zeros(3)


class Cover(LocalPrimitive):
    """Coverage (Fig. 6.1B iii) on a field whose keypoints are the open boundary (x points
    inward): tangential loops along local y at a constant progress level, each followed by an
    inward move of ``spacing`` [m] along local x, until the progress reaches ``end``.

    A loop closes, after the tool has travelled at least ``4 spacing``, when it comes back
    within ``max(spacing / 2, 2 delta)`` of where the loop began, or when it passes that point
    at less than ``1.5 spacing`` (the distance to it starts growing again): loops on coarse or
    noisy clouds drift slightly across progress levels and may not meet their start exactly. ``distance`` [m] is the commanded surface
    distance (0 = contact, e.g. wiping). A loop's level is the progress where it begins, but
    never below ``start`` (an approach that lands on the rim of an open scan would otherwise
    circle along the edge, half in the air).

    Phases: approach, loop, inward, done.
    """

    name = "cover"
    phases = ("approach", "loop", "inward", "done")
    tracking_phases = ("loop", "inward")
    approach_phases = ("approach",)

    def __init__(self, *, spacing: float = 0.01, start: float = 0.05, end: float = 0.9, distance: float = 0.0, max_loops: int = 50, gain: float = 0.5, level_gain: float = 5.0):
        super().__init__(gain)
        self.spacing = check_positive(spacing, "spacing")
        if not 0.0 <= start < end <= 1.0:
            raise InputError(f"need 0 <= start < end <= 1 (progress), got start={start}, end={end}")
        self.start, self.end = float(start), float(end)
        self.distance = float(distance)
        self.max_loops = check_int(max_loops, "max_loops", minimum=1)
        self.level_gain = check_nonnegative(level_gain, "level_gain")
        self.loops_done = 0
        self._level = start
        self._travel = 0.0
        self._prev_gap = None
        self._last = None

    def _begin(self, obs):
        self.loops_done = 0
        self._enter("approach", obs)

    def _act(self, obs):
        p, d = obs.progress, obs.distance
        if self.phase == "approach":
            if d <= self.distance + 0.25 * obs.step:
                self._start_loop(obs)
            else:
                return np.array([0.0, 0.0, self._hold(obs, self.distance)])
        if self.phase == "loop":
            self._travel += float(np.linalg.norm(obs.position - self._last))
            self._last = np.array(obs.position)
            gap = self._moved(obs)
            closed = False
            if self._travel >= 4 * self.spacing:
                if gap <= max(0.5 * self.spacing, 2 * obs.step):
                    closed = True
                elif gap < 1.5 * self.spacing:
                    closed = self._prev_gap is not None and self._prev_gap < 1.5 * self.spacing and gap > self._prev_gap
            self._prev_gap = gap
            if closed:
                self.loops_done += 1
                if self.loops_done >= self.max_loops or p >= self.end:
                    return self._finish(obs)
                self._enter("inward", obs)
            else:
                ax = float(np.clip(self.level_gain * (self._level - p), -0.5, 0.5))
                return np.array([ax, 1.0, self._hold(obs, self.distance)])
        if self.phase == "inward":
            if self._moved(obs) >= self.spacing or p >= self.end:
                if p >= self.end:
                    return self._finish(obs)
                self._start_loop(obs)
            else:
                return np.array([1.0, 0.0, self._hold(obs, self.distance)])
        if self.phase == "loop":  # a new loop began at this step
            return np.array([0.0, 1.0, self._hold(obs, self.distance)])
        return np.zeros(3)

    def _start_loop(self, obs):
        self._enter("loop", obs)
        # never loop outside the start level: an approach that lands on the rim of an open
        # scan (below ``start``) would otherwise circle along the edge, half in the air
        self._level = max(obs.progress, self.start)
        self._travel = 0.0
        self._prev_gap = None
        self._last = np.array(obs.position)


class Follow(LocalPrimitive):
    """Follow the local x-axis (a geodesic-shooting streamline) at a commanded surface
    distance until the progress reaches ``end``: the trajectory of the noise experiments
    (Fig. 6.5) and of the warm start of Fig. 6.4C. Phases: approach, follow, done."""

    name = "follow"
    phases = ("approach", "follow", "done")
    tracking_phases = ("follow",)
    approach_phases = ("approach",)

    def __init__(self, *, end: float = 0.95, distance: float = 0.0, gain: float = 0.5):
        super().__init__(gain)
        if not 0.0 < end <= 1.0:
            raise InputError(f"end must be in (0, 1], got {end}")
        self.end = float(end)
        self.distance = float(distance)

    def _begin(self, obs):
        self._enter("approach", obs)

    def _act(self, obs):
        if self.phase == "approach":
            if abs(obs.distance - self.distance) <= 0.5 * obs.step:
                self._enter("follow", obs)
            else:
                return np.array([0.0, 0.0, self._hold(obs, self.distance)])
        if obs.progress >= self.end:
            return self._finish(obs)
        return np.array([1.0, 0.0, self._hold(obs, self.distance)])
