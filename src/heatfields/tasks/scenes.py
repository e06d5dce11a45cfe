"""Multi-object scenes (thesis Sec. 6.3.5, Fig. 6.6D) and clutter / occlusion reports
(App. B.2.4).

:func:`bowl_scene` builds one :class:`~heatfields.fields.FieldScene` holding two bowl clouds
(a source bowl with its scooping field, rim to rim across the bottom, and a target bowl) and
two task-constraint primitives: a horizontal carry :class:`~heatfields.geometry.primitives.Plane`
above the bowls and a vertical lift line (a thin :class:`~heatfields.geometry.primitives.Capsule`,
since a bare segment has no capacity as a Walk-on-Spheres boundary) from the scoop's exit up
to the plane. :func:`scoop_lift_carry_pour` scripts the long-horizon task in it:

* **scoop**: approach the source bowl and follow the local x-axis of the scene's workspace
  frames at a commanded distance (Eq. 6.7) until the progress reaches ``scoop_end``;
* **lift**: the line constraint, ``v = speed a + gain (c(x) - x) / dt`` (``a`` the line's
  direction, ``c`` the closest point on its axis), until the carry plane is reached;
* **carry**: the plane constraint, ``v = speed t + gain (h - d_plane(x)) n / dt`` (``t`` the
  horizontal direction to the pour point, ``n`` the plane normal, ``h`` a small offset above
  the plane) until above the target bowl; above the plane the workspace frame is the
  plane's (the tool stays horizontal);
* **pour**: rotate the tool about its local x-axis at ``pour_rate`` until ``pour_angle``.

Each phase records whether it reached its goal; a phase that runs out of steps stops the
task and is reported as not reached.

:func:`piece_report` counts the disconnected pieces of a cloud (an occluder that cuts an
object in two, App. B.2.4, Fig. B.8C) and says which hold keypoints, with a
:class:`~heatfields.errors.HeatfieldsWarning` when the field cannot reach some of them.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import as_rng, check_int, check_positive
from ..errors import HeatfieldsWarning, InputError

__all__ = ["BowlScene", "bowl_scene", "TaskRun", "scoop_lift_carry_pour", "piece_report"]


@dataclass
class BowlScene:
    """The scene of :func:`bowl_scene`: ``scene`` (the FieldScene), the two bowl fields, the
    carry ``plane``, the ``lift`` capsule and the ``pour_point`` [m] above the target bowl."""

    scene: Any
    source: Any
    target: Any
    plane: Any
    lift: Any
    pour_point: np.ndarray
    carry_height: float


def bowl_scene(n: int = 1200, *, radius: float = 0.06, depth: float = 0.03, spacing: float = 0.2,
               carry_height: float = 0.08, d_cmd: float = 0.005, beta: float = 1000.0, rng=None) -> BowlScene:
    """Two bowls ``spacing`` [m] apart along world x (bottoms at ``z = 0``), the carry plane at
    ``carry_height`` [m], the lift line above the source bowl's exit rim.

    The source field's keypoints are the rim points at ``-x`` (start) and ``+x`` (goal), so its
    local x runs down into the bowl, across the bottom and up to the far rim (the scoop); the
    normals point into the bowl (towards the tool).
    """
    from ..fields import FieldScene, OrientationField
    from ..geometry import shapes
    from ..geometry.primitives import Capsule, Plane

    gen = as_rng(rng)
    radius = check_positive(radius, "radius")
    depth = check_positive(depth, "depth")
    carry_height = check_positive(carry_height, "carry_height")
    if carry_height <= depth + 2 * d_cmd:
        raise InputError(f"carry_height ({carry_height} m) must clear the bowls' rims ({depth} m)")
    src = shapes.bowl(n, radius=radius, depth=depth, flip_normals=True, rng=gen)
    tgt = shapes.bowl(n, radius=radius, depth=depth, flip_normals=True, center=(spacing, 0.0, 0.0), rng=gen)
    # shapes put "center" at the centroid; put the bottoms back at z = 0 and the bowls at x = 0, spacing
    from ..geometry.pointcloud import PointCloud

    def _place(c, x_off):
        P = c.points - np.array([c.points[:, 0].mean() - x_off, c.points[:, 1].mean(), c.points[:, 2].min()])
        return PointCloud(P, normals=c.normals, k=c.k, name=c.name)

    src, tgt = _place(src, 0.0), _place(tgt, spacing)
    rim = depth
    f_src = OrientationField(src, keypoints=(np.array([-radius, 0.0, rim]), np.array([radius, 0.0, rim])), beta=beta)
    kp_tgt = (np.array([spacing - radius, 0.0, rim]), np.array([spacing + radius, 0.0, rim]))
    f_tgt = OrientationField(tgt, keypoints=kp_tgt, beta=beta)
    plane = Plane((0.0, 0.0, carry_height), (0.0, 0.0, 1.0), x_axis=(1.0, 0.0, 0.0))
    exit_pt = np.array([0.8 * radius, 0.0, rim + 2 * d_cmd])
    lift = Capsule(exit_pt, np.array([exit_pt[0], 0.0, carry_height]), 0.002)
    scene = FieldScene([f_src, f_tgt], [plane, lift])
    pour = np.array([spacing - 0.3 * radius, 0.0, carry_height])  # (height: the plane's)
    return BowlScene(scene, f_src, f_tgt, plane, lift, pour, carry_height)


@dataclass
class TaskRun:
    """A scripted multi-phase run.

    Attributes:
        positions: ``(T + 1, 3)`` tool positions [m]; orientations: ``(T + 1, 3, 3)`` tool
            orientations (the workspace frame, then rotated during the pour).
        phases: ``(T,)`` phase of each step; events: ``[(step, phase)]`` phase starts.
        reached: phase -> bool, the phase met its goal.
        goals: phase -> numbers describing how (errors in metres / degrees).
        done: every phase reached its goal.
    """

    positions: np.ndarray
    orientations: np.ndarray
    phases: list
    events: list
    reached: dict = field(default_factory=dict)
    goals: dict = field(default_factory=dict)

    @property
    def done(self) -> bool:
        return bool(self.reached) and all(self.reached.values())

    def mask(self, phase: str) -> np.ndarray:
        return np.array([p == phase for p in self.phases], dtype=bool)


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def scoop_lift_carry_pour(bs: BowlScene, *, step: float = 0.002, d_cmd: float = 0.005, scoop_end: float = 0.85,
                          gain: float = 0.5, pour_angle: float = 120.0, pour_rate: float = 5.0,
                          carry_offset: float = 0.002, max_steps: int = 600, n_walks: int = 128, rng=None) -> TaskRun:
    """Run the scoop-lift-carry-pour script in a :func:`bowl_scene` (module doc).

    Args:
        step: step length [m] per control step (the speed times dt).
        d_cmd: distance held to the bowl while scooping [m].
        scoop_end: progress at which the scoop ends (towards the far rim).
        pour_angle, pour_rate: tool rotation about local x [deg] and its rate [deg / step].
        carry_offset: height [m] above the carry plane held while carrying (above the plane
            the walks end on it only, so the workspace frame is the plane's: tool horizontal).
        max_steps: steps allowed per phase.
    """
    step = check_positive(step, "step")
    max_steps = check_int(max_steps, "max_steps", minimum=1)
    gen = as_rng(rng)
    sc = bs.scene
    # start above the source bowl's start rim, inside
    f = bs.source
    i0 = int(np.argmin(np.abs(f.progress - 0.08) + 10 * np.abs(f.points[:, 1])))
    x = f.points[i0] + 0.02 * f.cloud.normals[i0]
    P, O, ph, ev = [x.copy()], [], [], []
    reached, goals = {}, {}

    def q(xx):
        return sc.query(xx[None, :], n_walks=n_walks, rng=gen)

    # ---- scoop: approach, then follow local x at d_cmd
    ev.append((0, "scoop"))
    qq = q(x)
    O.append(qq.frames[0])
    approached = False
    errs = []
    ok = False
    for _ in range(max_steps):
        F, d, s = qq.frames[0], float(qq.distance[0]), float(qq.surface_progress[0])
        if approached and s >= scoop_end:
            ok = True
            break
        az = -float(np.clip(gain * (d - d_cmd) / step, -1.0, 1.0))
        if not approached and abs(d - d_cmd) <= 0.5 * step:
            approached = True
        a = np.array([1.0 if approached else 0.0, 0.0, az])
        if approached:
            errs.append(d - d_cmd)
        x = x + step * (F @ a)
        P.append(x.copy())
        ph.append("scoop")
        qq = q(x)
        O.append(qq.frames[0])
    reached["scoop"] = ok
    e = np.asarray(errs) if errs else np.array([np.inf])
    goals["scoop"] = {"final_progress": float(qq.surface_progress[0]), "distance_max_abs_m": float(np.abs(e).max()),
                      "distance_rmse_m": float(np.sqrt(np.mean(e**2)))}
    if not ok:
        return TaskRun(np.asarray(P), np.asarray(O), ph, ev, reached, goals)

    # ---- lift: along the line constraint up to the carry plane
    ev.append((len(ph), "lift"))
    line = bs.lift
    a_dir = line.direction
    ok = False
    line_err = []
    for _ in range(max_steps):
        if bs.plane.signed_distance(x[None, :])[0] >= carry_offset - 0.5 * step:
            ok = True
            break
        c = line.start + np.clip((x - line.start) @ a_dir, 0.0, None) * a_dir
        corr = gain * (c - x)
        cn = float(np.linalg.norm(corr))
        v = step * a_dir + (corr if cn <= 2 * step else corr * (2 * step / cn))
        x = x + v
        line_err.append(float(np.linalg.norm(np.cross(x - line.start, a_dir))))
        P.append(x.copy())
        ph.append("lift")
        O.append(q(x).frames[0])
    reached["lift"] = ok
    goals["lift"] = {"height_m": float(x[2]), "final_line_distance_m": line_err[-1] if line_err else float("nan")}
    if not ok:
        return TaskRun(np.asarray(P), np.asarray(O), ph, ev, reached, goals)

    # ---- carry: in the plane to above the target bowl
    ev.append((len(ph), "carry"))
    n = bs.plane.normal(x[None, :])[0]
    ok = False
    tilt, perr = [], []
    for _ in range(max_steps):
        r = bs.pour_point - x
        r_h = r - (r @ n) * n
        if np.linalg.norm(r_h) <= 0.5 * step:
            ok = True
            break
        t = r_h / np.linalg.norm(r_h)
        sd = float(bs.plane.signed_distance(x[None, :])[0])
        x = x + min(step, float(np.linalg.norm(r_h))) * t - gain * (sd - carry_offset) * n
        F = q(x).frames[0]
        tilt.append(float(np.degrees(np.arccos(np.clip(F[:, 2] @ n, -1.0, 1.0)))))
        perr.append(float(bs.plane.signed_distance(x[None, :])[0]) - carry_offset)
        P.append(x.copy())
        ph.append("carry")
        O.append(F)
    reached["carry"] = ok
    rf = bs.pour_point - x
    goals["carry"] = {"horizontal_distance_to_pour_point_m": float(np.linalg.norm(rf - (rf @ n) * n)),
                      "plane_distance_max_abs_m": float(np.abs(perr).max()) if perr else float("nan"),
                      "tool_tilt_max_deg": float(max(tilt)) if tilt else float("nan")}
    if not ok:
        return TaskRun(np.asarray(P), np.asarray(O), ph, ev, reached, goals)

    # ---- pour: rotate about the tool's local x
    ev.append((len(ph), "pour"))
    R0 = O[-1]
    target = np.radians(pour_angle)
    rate = np.radians(check_positive(pour_rate, "pour_rate"))
    ang = 0.0
    ok = False
    for _ in range(max_steps):
        if ang >= target - 1e-12:
            ok = True
            break
        ang = min(ang + rate, target)
        O.append(R0 @ _rx(ang))
        P.append(x.copy())
        ph.append("pour")
    Rf = O[-1]
    tilt_f = float(np.degrees(np.arccos(np.clip(Rf[:, 2] @ n, -1.0, 1.0))))
    reached["pour"] = ok
    goals["pour"] = {"angle_deg": float(np.degrees(ang)), "tool_tilt_deg": tilt_f}
    return TaskRun(np.asarray(P), np.asarray(O), ph, ev, reached, goals)


def piece_report(cloud, keypoints=None, *, warn: bool = True) -> dict:
    """Disconnected pieces of a cloud (its symmetric k-NN graph) and where the keypoints are.

    Args:
        cloud: a :class:`~heatfields.PointCloud`.
        keypoints: optional point indices (start and goal, any array) to locate.
        warn: emit a :class:`HeatfieldsWarning` when there are several pieces.

    Returns:
        ``{"n_pieces", "sizes" (largest first), "keypoint_pieces", "unreachable_points",
        "split_keypoints" (start and goal on different pieces: no field joins them)}``.
    """
    from ..geometry.pointcloud import PointCloud

    if not isinstance(cloud, PointCloud):
        raise InputError(f"piece_report takes a PointCloud, got {type(cloud).__name__}")
    n, labels = cloud.components
    sizes = np.bincount(labels, minlength=n)
    order = np.argsort(-sizes)
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    out = {"n_pieces": int(n), "sizes": sizes[order].tolist()}
    if keypoints is not None:
        kp = [np.atleast_1d(np.asarray(k, dtype=np.int64)) for k in (keypoints if isinstance(keypoints, tuple)
                                                                       else (keypoints,))]
        for k in kp:
            if k.size and (k.min() < 0 or k.max() >= cloud.n_points):
                raise InputError(f"keypoint indices must be in [0, {cloud.n_points}), got {k.tolist()[:5]}")
        pieces = [sorted({int(rank[labels[i]]) for i in k}) for k in kp]
        held = sorted({p for ps in pieces for p in ps})
        out["keypoint_pieces"] = pieces
        out["unreachable_points"] = int(sizes[order][[p for p in range(n) if p not in held]].sum())
        out["split_keypoints"] = bool(len(kp) >= 2 and not set(pieces[0]) & set(pieces[1]))
    if warn and n > 1:
        msg = f"the cloud has {n} disconnected pieces (sizes {out['sizes'][:8]})"
        if out.get("split_keypoints"):
            msg += "; start and goal keypoints lie on different pieces, so no diffused field joins them (an occluder " \
                   "cutting the object? segment the pieces or change the viewpoint, App. B.2.4)"
        elif out.get("unreachable_points"):
            msg += f"; {out['unreachable_points']} points are on pieces without keypoints and get no field"
        warnings.warn(msg, HeatfieldsWarning, stacklevel=2)
    return out
