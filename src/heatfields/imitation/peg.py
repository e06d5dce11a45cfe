"""SE(3) peg-in-hole insertion with position and orientation mismatch (thesis Fig. 5.10).

Two versions share the interface ``reset() -> X``, ``step(X, twist, dt) -> X``,
``inserted(X) -> bool``, ``errors(X) -> dict``:

* :class:`KinematicPegInHole` (always available): a kinematic contact model. Commands are
  first limited to the robot's safety workspace (a lateral radius around the nominal hole
  axis, a maximum height and a maximum tilt of the peg axis). The hole frame
  ``T_world_hole`` has its origin at the centre of the hole's entrance and its z axis along
  the hole, pointing out of it; the peg pose is that of its tip, with the peg axis along the
  tip frame's z axis. A commanded step ``X' = X Exp(u dt)`` is accepted above the entrance
  plane; below it, the peg may enter only when its tip lies within the chamfer's capture
  radius and its axis within the capture tilt of the hole axis (otherwise the tip rests on
  the surface: its depth is clamped to 0 while it may slide and turn). Inside the hole the
  walls project the tip onto the clearance disc and the axis into the tilt tolerance (the
  compliance a chamfer gives a real peg). Insertion succeeds at ``success_depth``.
* :class:`MujocoPegInHole`: the same task simulated with MuJoCo (optional extra,
  ``pip install 'heatfields[sim]'``); a mocap body drives a free square peg through a weld
  constraint into a square hole built from four boxes, bevelled at the entrance by a 45-degree
  chamfer as wide as the kinematic model's capture radius (``chamfer=False``: a sharp opening).

Demonstrations (:func:`peg_demonstrations`) are collected against the nominal hole; at test
time the hole is displaced and tilted (:func:`mismatched_hole`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import as_rng, check_int, check_nonnegative, check_positive
from ..errors import InputError, MissingDependencyError
from ..lie import as_poses, make_pose, se3_exp, se3_inverse, so3_exp
from .dataset import DemonstrationSet

__all__ = ["PegConfig", "KinematicPegInHole", "MujocoPegInHole", "peg_demonstrations", "mismatched_hole",
           "workspace_limit"]


@dataclass(frozen=True)
class PegConfig:
    """Geometry of the insertion task [m, rad].

    Attributes:
        clearance: radial play of the peg in the hole.
        capture_radius: tip offset from the hole axis still guided in by the chamfer.
        capture_tilt: axis tilt still guided in by the chamfer.
        tilt_tolerance: axis tilt allowed inside the hole.
        success_depth: insertion depth counted as success.
        hole_depth: depth of the hole (bottom).
        start_height: tip height above the entrance at the start.
        workspace_radius: safety limit of the robot: the tip stays within this lateral distance
            of the nominal hole axis (world x, y).
        workspace_tilt: safety limit on the peg axis tilt from the world z axis.
        workspace_height: safety limit on the tip height above the nominal entrance.
    """

    clearance: float = 0.0005
    capture_radius: float = 0.002
    capture_tilt: float = np.deg2rad(3.0)
    tilt_tolerance: float = np.deg2rad(1.0)
    success_depth: float = 0.02
    hole_depth: float = 0.03
    start_height: float = 0.03
    workspace_radius: float = 0.012
    workspace_tilt: float = np.deg2rad(15.0)
    workspace_height: float = 0.04

    def __post_init__(self):
        for name in ("clearance", "capture_radius", "capture_tilt", "tilt_tolerance", "success_depth", "hole_depth",
                     "start_height", "workspace_radius", "workspace_tilt", "workspace_height"):
            check_positive(getattr(self, name), name)
        if self.success_depth > self.hole_depth:
            raise InputError("success_depth must not exceed hole_depth")


def mismatched_hole(offset: Any = (0.0, 0.0), tilt: Any = (0.0, 0.0)) -> np.ndarray:
    """Hole pose ``T_world_hole`` displaced laterally by ``offset`` (dx, dy) [m] and tilted by the
    rotation vector ``(tilt_x, tilt_y, 0)`` [rad] from the nominal hole at the origin."""
    off = np.asarray(offset, dtype=np.float64).reshape(-1)
    tl = np.asarray(tilt, dtype=np.float64).reshape(-1)
    if off.shape != (2,) or tl.shape != (2,) or not (np.all(np.isfinite(off)) and np.all(np.isfinite(tl))):
        raise InputError(f"offset and tilt must be finite pairs, got {offset!r}, {tilt!r}")
    return make_pose(so3_exp(np.array([tl[0], tl[1], 0.0])), np.array([off[0], off[1], 0.0]))


def workspace_limit(X: np.ndarray, config: PegConfig) -> np.ndarray:
    """Robot safety limits around the nominal hole (world frame), shared by both contact models:
    the tip is pulled back to ``workspace_radius`` from the world z axis and below
    ``workspace_height``, and the peg axis is rotated back to ``workspace_tilt`` from world z."""
    c = config
    Xn = np.array(X, dtype=np.float64)
    r = float(np.hypot(Xn[0, 3], Xn[1, 3]))
    if r > c.workspace_radius:
        Xn[:2, 3] *= c.workspace_radius / r
    Xn[2, 3] = min(Xn[2, 3], c.workspace_height)
    a = Xn[:3, 2]
    tilt_w = float(np.arctan2(np.hypot(a[0], a[1]), a[2]))
    if tilt_w > c.workspace_tilt:
        n = np.cross(a, [0.0, 0.0, 1.0])
        n /= np.linalg.norm(n)
        Xn[:3, :3] = so3_exp(n * (tilt_w - c.workspace_tilt)) @ Xn[:3, :3]
    return Xn


class KinematicPegInHole:
    """Kinematic SE(3) insertion (see the module docstring).

    Args:
        T_world_hole: ``(4, 4)`` hole pose (default the nominal hole at the origin).
        config: :class:`PegConfig`.
    """

    def __init__(self, T_world_hole: Any | None = None, config: PegConfig | None = None):
        self.T_world_hole = np.eye(4) if T_world_hole is None else as_poses(T_world_hole, "T_world_hole")
        if self.T_world_hole.shape != (4, 4):
            raise InputError(f"T_world_hole must be one (4, 4) pose, got {self.T_world_hole.shape}")
        self.config = config or PegConfig()
        self._T_hole_world = se3_inverse(self.T_world_hole)

    def start_pose(self) -> np.ndarray:
        """Start above the *nominal* hole (the robot does not know the mismatch)."""
        return make_pose(p=[0.0, 0.0, self.config.start_height])

    def reset(self) -> np.ndarray:
        return self.start_pose()

    def _relative(self, X: np.ndarray) -> np.ndarray:
        return self._T_hole_world @ X

    def errors(self, X: Any) -> dict:
        """Tip position in the hole frame (lateral offset, depth) [m] and axis tilt [rad]."""
        q = self._relative(as_poses(X, "X"))
        a = q[:3, 2]
        return {"lateral": float(np.hypot(q[0, 3], q[1, 3])), "depth": float(-q[2, 3]),
                "tilt": float(np.arctan2(np.hypot(a[0], a[1]), a[2]))}

    def inserted(self, X: Any) -> bool:
        return self.errors(X)["depth"] >= self.config.success_depth - 1e-12

    def step(self, X: Any, twist: Any, dt: float) -> np.ndarray:
        """Apply the body twist ``twist`` (v, omega) for ``dt`` [s] with the contact model."""
        A = as_poses(X, "X")
        u = np.asarray(twist, dtype=np.float64).reshape(6)
        dt = check_positive(dt, "dt")
        c = self.config
        q_old = self._relative(A)
        Xn = A @ se3_exp(u * dt)
        Xn = workspace_limit(Xn, c)
        q = self._T_hole_world @ Xn
        if q[2, 3] < 0.0:
            inside = q_old[2, 3] < -1e-9  # below the entrance (not just resting on it, up to round-off)
            a = q[:3, 2]
            tilt = float(np.arctan2(np.hypot(a[0], a[1]), a[2]))
            lateral = float(np.hypot(q[0, 3], q[1, 3]))
            if inside or (lateral <= c.capture_radius and tilt <= c.capture_tilt):
                if lateral > c.clearance:  # walls / chamfer push the tip onto the clearance disc
                    q[:2, 3] *= c.clearance / lateral
                if tilt > c.tilt_tolerance:  # and align the axis within the tolerance
                    n = np.cross(a, [0.0, 0.0, 1.0])
                    n /= np.linalg.norm(n)
                    q[:3, :3] = so3_exp(n * (tilt - c.tilt_tolerance)) @ q[:3, :3]
                q[2, 3] = max(q[2, 3], -c.hole_depth)
            else:
                q[2, 3] = 0.0  # resting on the surface around the hole
        return self.T_world_hole @ q


def peg_demonstrations(n_demos: int = 5, config: PegConfig | None = None, *, step: float = 0.001,
                       jitter: float = 0.002, tilt_jitter: float = np.deg2rad(2.0), rng: Any = None) -> DemonstrationSet:
    """Demonstrated insertions into the nominal hole (at the origin, axis +z).

    Each starts at a jittered pose above the hole, moves onto the hole axis while descending
    and aligning its axis, and pushes down to the success depth plus 2 mm; sampled every
    ``step`` [m] of descent. Observations are the tip positions.
    """
    n_demos = check_int(n_demos, "n_demos", minimum=1)
    step = check_positive(step, "step")
    check_nonnegative(jitter, "jitter")
    cfg = config or PegConfig()
    gen = as_rng(rng)
    demos = []
    z_end = -(cfg.success_depth + 0.002)
    n = int(np.ceil((cfg.start_height - z_end) / step)) + 1
    z = np.linspace(cfg.start_height, z_end, n)
    for _ in range(n_demos):
        p0 = np.array([gen.uniform(-jitter, jitter), gen.uniform(-jitter, jitter)])
        w0 = np.array([gen.uniform(-tilt_jitter, tilt_jitter), gen.uniform(-tilt_jitter, tilt_jitter), 0.0])
        # converge laterally / rotationally over the approach above the entrance
        a = np.clip(z / cfg.start_height, 0.0, 1.0)
        P = np.zeros((n, 3))
        P[:, :2] = a[:, None] * p0
        P[:, 2] = z
        demos.append(make_pose(so3_exp(a[:, None] * w0), P))
    return DemonstrationSet(demos)


class MujocoPegInHole:
    """The insertion task in MuJoCo (optional extra ``heatfields[sim]``).

    A square peg (half-width ``w``, clearance ``config.clearance``) is attached to a mocap body
    through a weld constraint; :meth:`step` moves the mocap target by the commanded twist (the
    position from the peg's measured pose, the orientation integrated from the commanded one)
    and advances the physics by ``dt``, so contacts with the hole (four
    boxes around a square opening, posed at ``T_world_hole``) stop, slide and tilt the peg.

    ``chamfer=True`` (default) bevels the opening at 45 degrees so that it is
    ``config.capture_radius - config.clearance`` wider on each side at the entrance plane: a peg
    whose tip is within ``capture_radius`` of the axis lands on the bevel and slides in, as in the
    kinematic model (whose chamfer is the capture radius and tilt). ``chamfer=False`` is a sharp
    opening: the peg must arrive within the 0.5 mm clearance.
    Raises :class:`MissingDependencyError` when MuJoCo is not installed.
    """

    def __init__(self, T_world_hole: Any | None = None, config: PegConfig | None = None, *, half_width: float = 0.01,
                 chamfer: bool = True):
        try:
            import mujoco  # noqa: F401
        except ImportError:
            raise MissingDependencyError(
                "MujocoPegInHole needs MuJoCo: install the optional extra with pip install 'heatfields[sim]' "
                "(or use KinematicPegInHole, which needs no simulator)"
            ) from None
        import mujoco

        self._mj = mujoco
        self.config = config or PegConfig()
        self.T_world_hole = np.eye(4) if T_world_hole is None else as_poses(T_world_hole, "T_world_hole")
        self.half_width = check_positive(half_width, "half_width")
        self.chamfer = bool(chamfer)
        self.model = mujoco.MjModel.from_xml_string(self._xml())
        self.data = mujoco.MjData(self.model)
        self._kin = KinematicPegInHole(self.T_world_hole, self.config)
        self._cmd_R = np.eye(3)

    def _xml(self) -> str:
        from scipy.spatial.transform import Rotation

        c, w = self.config, self.half_width
        hw = w + c.clearance  # half-width of the opening
        L = 0.05  # block half-size around the opening
        d = 0.5 * c.hole_depth
        R = self.T_world_hole[:3, :3]
        pos = self.T_world_hole[:3, 3]
        qx, qy, qz, qw = Rotation.from_matrix(R).as_quat()
        cw = max(c.capture_radius - c.clearance, 0.0) if self.chamfer else 0.0  # bevel width = depth (45 deg)

        def walls(opening, z_top, z_bot):
            side, dz, zc = 0.5 * (L - opening), 0.5 * (z_top - z_bot), 0.5 * (z_top + z_bot)
            return [f'<geom type="box" pos="{sx} {sy} {zc}" size="{hx} {hy} {dz}" rgba=".6 .6 .7 1"/>'
                    for sx, sy, hx, hy in ((opening + side, 0.0, side, L), (-(opening + side), 0.0, side, L),
                                           (0.0, opening + side, opening, side), (0.0, -(opening + side), opening, side))]

        if cw > 0:
            boxes = walls(hw, -cw, -2 * d) + walls(hw + cw, 0.0, -cw)
            # four bevels: thin boxes whose inner face is the 45-degree plane from (hw, -cw) to (hw + cw, 0)
            t = 0.002
            half = 0.5 * np.sqrt(2.0) * cw
            for ex, ey in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                m = hw + 0.5 * cw  # slope midpoint (across), at depth -cw / 2
                n = np.array([-ex, -ey, 1.0]) / np.sqrt(2.0)  # inward-up normal of the bevel
                ctr = np.array([ex * m, ey * m, -0.5 * cw]) - t * n
                # the box's local z is the bevel normal; its local x runs down the slope, y along the side
                euler = (0.0, -ex * 45.0, 0.0) if ex else (ey * 45.0, 0.0, 0.0)
                size = (half, hw + cw, t) if ex else (hw + cw, half, t)
                boxes.append(f'<geom type="box" pos="{ctr[0]} {ctr[1]} {ctr[2]}" euler="{euler[0]} {euler[1]} {euler[2]}" '
                             f'size="{size[0]} {size[1]} {size[2]}" rgba=".5 .5 .8 1"/>')
        else:
            boxes = walls(hw, 0.0, -2 * d)
        boxes.append(f'<geom type="box" pos="0 0 {-c.hole_depth - 0.005}" size="{L} {L} 0.005" rgba=".6 .6 .7 1"/>')
        return f"""
<mujoco model="peg_in_hole">
  <compiler angle="degree"/>
  <option timestep="0.002" gravity="0 0 0"/>
  <default><geom solref="0.004 1" solimp="0.95 0.99 0.001"/></default>
  <worldbody>
    <body name="hole" pos="{pos[0]} {pos[1]} {pos[2]}" quat="{qw} {qx} {qy} {qz}">
      {''.join(boxes)}
    </body>
    <body name="target" mocap="true" pos="0 0 {c.start_height}"/>
    <body name="peg" pos="0 0 {c.start_height}">
      <freejoint/>
      <geom type="box" pos="0 0 0.03" size="{w} {w} 0.03" mass="0.1" rgba=".9 .5 .2 1"/>
    </body>
  </worldbody>
  <equality>
    <weld body1="target" body2="peg" solref="0.02 1"/>
  </equality>
</mujoco>"""

    def reset(self) -> np.ndarray:
        self._mj.mj_resetData(self.model, self.data)
        self._mj.mj_forward(self.model, self.data)
        self._cmd_R = np.eye(3)
        return self.pose()

    def pose(self) -> np.ndarray:
        """Current peg tip pose ``(4, 4)``."""
        from scipy.spatial.transform import Rotation

        q = self.data.qpos[:7]
        R = Rotation.from_quat([q[4], q[5], q[6], q[3]]).as_matrix()
        return make_pose(R, q[:3])

    def step(self, X: Any, twist: Any, dt: float) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        A = as_poses(X, "X")
        dt = check_positive(dt, "dt")
        step = se3_exp(np.asarray(twist, dtype=np.float64).reshape(6) * dt)
        target = A @ step
        # the commanded orientation is integrated on its own (contact torques do not rotate the
        # set point), the commanded position follows the measured one (no wind-up against contacts)
        self._cmd_R = self._cmd_R @ step[:3, :3]
        target[:3, :3] = self._cmd_R
        # the same robot safety limits as the kinematic model (on the set point)
        target = workspace_limit(target, self.config)
        self._cmd_R = target[:3, :3].copy()
        x, y, z, w = Rotation.from_matrix(target[:3, :3]).as_quat()
        self.data.mocap_pos[0] = target[:3, 3]
        self.data.mocap_quat[0] = [w, x, y, z]
        for _ in range(max(1, int(round(dt / self.model.opt.timestep)))):
            self._mj.mj_step(self.model, self.data)
        return self.pose()

    def errors(self, X: Any) -> dict:
        return self._kin.errors(X)

    def inserted(self, X: Any) -> bool:
        return self._kin.inserted(X)
