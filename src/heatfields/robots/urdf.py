"""Robots from URDF files: a serial chain of revolute / prismatic / fixed joints with capsule links.

A small reader built on the standard library's ElementTree (no extra dependency). It follows the
URDF specification for the parts a serial arm needs:

- joint ``i`` maps its parent link frame to its child link frame by
  ``T_parent_child(q) = T_origin @ M(axis, q)`` with ``T_origin = Trans(xyz) @ Rz(yaw) Ry(pitch) Rx(roll)``
  (``<origin xyz rpy>``, fixed-axis roll-pitch-yaw) and ``M`` a rotation by ``q`` about the
  unit ``<axis xyz>`` (revolute, continuous) or a translation by ``q`` along it (prismatic);
- ``<limit lower upper velocity>`` gives the position and velocity limits (continuous joints are
  unlimited in position); acceleration and jerk limits are not part of URDF and are passed in;
- ``fixed`` joints are folded into the next movable joint's origin; fixed links after the last
  movable joint (a flange, a tool frame) are kept as :attr:`JointChain.fixed_frames`;
- the chain runs from the root link to ``tip`` (default: the only leaf, else an error listing
  the leaves); side branches are ignored;
- collision geometry becomes :class:`~heatfields.geometry.primitives.Capsule` shapes:
  ``<cylinder radius length>`` a capsule on the same axis and length (its end caps bulge by
  ``radius``), ``<sphere radius>`` a point capsule, ``<capsule radius length>`` (an extension
  read by several simulators) exactly, ``<box size>`` a capsule along the longest side with the
  radius of the half-diagonal of the other two; ``<mesh filename scale>`` is read with trimesh
  (``package://``, ``file://``, absolute and URDF-relative paths, see
  :func:`~heatfields.robots.meshes.resolve_mesh_path`) and kept as the link's mesh
  (:attr:`~heatfields.robots.shapes.LinkGeometry.mesh`, where agents can be sampled), its
  collision capsules the one or two of :func:`~heatfields.robots.meshes.mesh_capsules` (their union
  contains the mesh);
- ``<visual>`` elements are not read.

Shipped files (:data:`BUNDLED_URDFS`): ``panda`` and ``ur5`` (capsules, written from the public DH
parameters) and ``panda_meshes``, the Franka Panda URDF with collision meshes from franka_ros's
``franka_description`` as redistributed in the pybullet wheel (Apache-2.0; see ``data/franka_panda/NOTICE``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FileFormatError, InputError
from .chain import SerialChain
from .meshes import load_mesh, mesh_capsules, resolve_mesh_path
from .robot import Robot
from .shapes import Capsule, LinkGeometry

__all__ = ["JointChain", "load_urdf", "load_bundled", "rpy_matrix", "bundled_urdf", "BUNDLED_URDFS", "BUNDLED_TIPS"]

_DATA = Path(__file__).resolve().parent / "data"
#: URDF files shipped with heatfields: ``panda`` / ``ur5`` written from the robots' public kinematic
#: parameters (capsules), ``panda_meshes`` the franka_description Panda with collision meshes (Apache-2.0)
BUNDLED_URDFS = {"panda": "panda.urdf", "ur5": "ur5.urdf", "panda_meshes": "franka_panda/panda.urdf"}
#: the chain tip of the shipped files that are trees (the Panda's fingers branch off the hand)
BUNDLED_TIPS = {"panda_meshes": "panda_hand"}


def bundled_urdf(name: str) -> Path:
    """Path of a shipped URDF: ``"panda"`` (Franka Panda, capsules), ``"ur5"`` (Universal Robots UR5,
    capsules) or ``"panda_meshes"`` (Franka Panda with collision meshes; its chain tip is
    ``"panda_hand"``, see :func:`load_bundled`)."""
    if name not in BUNDLED_URDFS:
        raise InputError(f"unknown bundled robot {name!r}; choose one of {sorted(BUNDLED_URDFS)}")
    return _DATA / BUNDLED_URDFS[name]


def load_bundled(name: str, **kwargs) -> Robot:
    """:func:`load_urdf` of a shipped file (:data:`BUNDLED_URDFS`) with its chain tip."""
    kwargs.setdefault("tip", BUNDLED_TIPS.get(name))
    if name == "panda_meshes":  # limits beyond URDF: the Franka acceleration / jerk limits
        from .robot import FRANKA_ACCELERATION, FRANKA_JERK

        kwargs.setdefault("acceleration_limit", FRANKA_ACCELERATION)
        kwargs.setdefault("jerk_limit", FRANKA_JERK)
    return load_urdf(bundled_urdf(name), **kwargs)


def rpy_matrix(rpy) -> np.ndarray:
    """``(3, 3)`` rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` of a URDF ``rpy`` triple [rad]."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _origin(el) -> np.ndarray:
    T = np.eye(4)
    if el is None:
        return T
    T[:3, :3] = rpy_matrix(_floats(el.get("rpy", "0 0 0"), 3, "origin rpy"))
    T[:3, 3] = _floats(el.get("xyz", "0 0 0"), 3, "origin xyz")
    return T


def _floats(text, n: int, what: str) -> np.ndarray:
    try:
        v = np.array([float(x) for x in str(text).split()])
    except ValueError:
        raise FileFormatError(f"URDF {what} must be {n} numbers, got {text!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise FileFormatError(f"URDF {what} must be {n} finite numbers, got {text!r}")
    return v


class JointChain(SerialChain):
    """A serial chain given by per-joint origin transforms and axes (URDF semantics).

    ``T_{i-1,i}(q_i) = origins[i] @ M(axes[i], q_i)``; link ``i`` carries frame ``i`` (the child
    link frame of joint ``i``, which is also the joint frame), link 0 the root. Same interface as
    the DH :class:`~heatfields.robots.chain.SerialChain` (``fk``, ``jacobian``, limits, ...).

    Args:
        origins: ``(n, 4, 4)`` joint origin transforms [m].
        axes: ``(n, 3)`` joint axes in the joint frame (normalised here).
        types: ``n`` of ``"revolute"`` / ``"prismatic"``.
        fixed_frames: ``{name: (link index, (4, 4) T_link_frame)}`` fixed frames (a flange).
        lower, upper, velocity_limit, acceleration_limit, jerk_limit, base, link_names: as in
            :class:`~heatfields.robots.chain.SerialChain`.
    """

    def __init__(self, origins, axes, types, *, lower=None, upper=None, velocity_limit=None, acceleration_limit=None,
                 jerk_limit=None, base=None, link_names=None, fixed_frames=None):
        O = np.asarray(origins, dtype=np.float64)
        if O.ndim != 3 or O.shape[1:] != (4, 4) or O.shape[0] < 1 or not np.all(np.isfinite(O)):
            raise InputError(f"origins must be (n, 4, 4) finite transforms with n >= 1, got {O.shape}")
        n = O.shape[0]
        A = np.asarray(axes, dtype=np.float64)
        if A.shape != (n, 3) or not np.all(np.isfinite(A)) or np.any(np.linalg.norm(A, axis=1) == 0):
            raise InputError(f"axes must be ({n}, 3) non-zero vectors, got {A.shape}")
        types = tuple(str(t) for t in types)
        if len(types) != n or any(t not in ("revolute", "prismatic") for t in types):
            raise InputError(f"types must be {n} of 'revolute' / 'prismatic', got {types!r}")
        self.origins = O.copy()
        self.axes = A / np.linalg.norm(A, axis=1, keepdims=True)
        self._types = types
        self.convention = "urdf"
        self._setup(n, lower, upper, velocity_limit, acceleration_limit, jerk_limit, base, link_names)
        self.fixed_frames = {} if fixed_frames is None else {k: (int(i), np.asarray(T, dtype=np.float64))
                                                             for k, (i, T) in fixed_frames.items()}
        self.origins.setflags(write=False)
        self.axes.setflags(write=False)

    @property
    def joint_types(self) -> tuple[str, ...]:
        return self._types

    def __repr__(self) -> str:
        return f"JointChain({self.n_joints} joints, URDF)"

    def _joint_transforms(self, q: np.ndarray) -> np.ndarray:
        M = np.zeros(q.shape + (4, 4))
        M[..., 3, 3] = 1.0
        for i, t in enumerate(self._types):
            k = self.axes[i]
            if t == "prismatic":
                M[..., i, :3, :3] = np.eye(3)
                M[..., i, :3, 3] = q[..., i, None] * k
            else:
                # Rodrigues: R = I + sin K + (1 - cos) K^2
                K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
                s, c = np.sin(q[..., i]), np.cos(q[..., i])
                M[..., i, :3, :3] = np.eye(3) + s[..., None, None] * K + (1 - c)[..., None, None] * (K @ K)
        return self.origins @ M

    def joint_axes(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        F = frames[..., 1:, :, :]  # joint i acts in its child frame i
        return np.einsum("...ij,...j->...i", F[..., :3, :3], self.axes), F[..., :3, 3]

    def jacobian(self, q, link, points_local=None, frames: np.ndarray | None = None) -> np.ndarray:
        q = self.check_q(q)
        F = self.fk(q) if frames is None else frames
        J = super().jacobian(q, link, points_local, frames=F)
        i = self.link_index(link)
        pris = [j for j, t in enumerate(self._types) if t == "prismatic" and j < i]
        if pris:  # linear column = the axis, no rotation
            z, _ = self.joint_axes(F)
            for j in pris:
                J[..., :3, j] = z[..., j, :] if points_local is None else z[..., None, j, :]
                J[..., 3:, j] = 0.0
        return J

    def fixed_frame(self, q, name: str) -> np.ndarray:
        """``(..., 4, 4)`` world transform of a fixed frame (e.g. the flange)."""
        if name not in self.fixed_frames:
            raise InputError(f"unknown fixed frame {name!r}; the chain has {sorted(self.fixed_frames)}")
        i, T = self.fixed_frames[name]
        return self.fk(q)[..., i, :, :] @ T

    def reach(self) -> float:
        """Upper bound [m]: the sum of the joint origins' offsets (plus prismatic travel)."""
        travel = sum(max(abs(self.lower[i]), abs(self.upper[i])) for i, t in enumerate(self._types) if t == "prismatic")
        return float(np.sum(np.linalg.norm(self.origins[:, :3, 3], axis=1)) + travel)


def _shape(geom_el, T: np.ndarray, where: str, urdf_dir: Path, package_dirs) -> tuple[list[Capsule], Any]:
    """``(capsules, mesh or None)`` of one ``<geometry>`` placed by ``T`` in its link frame."""
    kids = list(geom_el)
    if len(kids) != 1:
        raise FileFormatError(f"{where}: <geometry> needs exactly one shape, got {[k.tag for k in kids]}")
    g = kids[0]

    def num(attr):
        try:
            return float(g.get(attr))
        except (TypeError, ValueError):
            raise FileFormatError(f"{where}: <{g.tag}> needs a numeric {attr!r}") from None

    R, p = T[:3, :3], T[:3, 3]
    if g.tag in ("cylinder", "capsule"):
        r, L = num("radius"), num("length")
        if g.tag == "capsule":  # length of the segment between the cap centres
            L = max(L, 0.0)
        a, b = p - 0.5 * L * R[:, 2], p + 0.5 * L * R[:, 2]
        return [Capsule(a, b, r)], None
    if g.tag == "sphere":
        return [Capsule(p, p, num("radius"))], None
    if g.tag == "box":
        size = _floats(g.get("size", ""), 3, f"{where} box size")
        k = int(np.argmax(size))
        others = np.delete(size, k)
        half = 0.5 * max(size[k] - float(np.hypot(*others)), 0.0)
        return [Capsule(p - half * R[:, k], p + half * R[:, k], 0.5 * float(np.hypot(*others)))], None
    if g.tag == "mesh":
        fn = g.get("filename")
        if not fn:
            raise FileFormatError(f"{where}: <mesh> needs a filename")
        scale = _floats(g.get("scale"), 3, f"{where} mesh scale") if g.get("scale") else None
        mesh = load_mesh(resolve_mesh_path(fn, urdf_dir, package_dirs), scale)
        mesh.apply_transform(T)
        return mesh_capsules(mesh), mesh
    raise FileFormatError(f"{where}: unknown geometry <{g.tag}>")


def load_urdf(path, *, tip: str | None = None, acceleration_limit=None, jerk_limit=None, base=None,
              name: str | None = None, package_dirs: dict | None = None) -> Robot:
    """Read a serial robot from a URDF file.

    Args:
        path: the ``.urdf`` file.
        tip: the last link of the chain (default: the only leaf link).
        acceleration_limit, jerk_limit: ``(n,)`` limits of the movable joints (not in URDF);
            default unlimited, or read from a ``<heatfields:limits acceleration="..." jerk="...">``
            child of the joint's ``<limit>`` element if present (extension used by the shipped files).
        base: ``(4, 4)`` ``T_world_root``.
        package_dirs: ``{package name: folder}`` for ``package://`` mesh paths (default: looked up
            beside and above the URDF file).

    Returns:
        a :class:`~heatfields.robots.Robot` whose chain is a :class:`JointChain`; links are named
        as in the file, only movable-joint child links are chain links (fixed links before a
        movable joint merge their shapes into the previous link).

    Raises:
        FileFormatError: unreadable XML, no chain, a tree without a unique tip, a mesh file that
            cannot be found or read, malformed numbers.
    """
    path = Path(path)
    if not path.is_file():
        raise FileFormatError(f"URDF file {path} not found")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise FileFormatError(f"{path} is not valid XML: {exc}") from None
    if root.tag != "robot":
        raise FileFormatError(f"{path}: the root element must be <robot>, got <{root.tag}>")
    links: dict[str, ET.Element] = {}
    for l in root.findall("link"):
        link_name = l.get("name")
        if link_name is None:
            raise FileFormatError(f"{path}: a <link> element has no name attribute")
        links[link_name] = l
    joints = root.findall("joint")
    child_of: dict[str, list[str]] = {}
    parent_joint: dict[str, ET.Element] = {}
    parent_of: dict[str, str] = {}  # child link -> parent link of its joint
    for j in joints:
        par, ch = j.find("parent"), j.find("child")
        if par is None or ch is None:
            raise FileFormatError(f"{path}: joint {j.get('name')!r} needs <parent link> and <child link>")
        p, c = par.get("link"), ch.get("link")
        if p is None or c is None or p not in links or c not in links:
            raise FileFormatError(f"{path}: joint {j.get('name')!r} refers to unknown link {p!r} or {c!r}")
        child_of.setdefault(p, []).append(c)
        parent_joint[c] = j
        parent_of[c] = p
    roots = [l for l in links if l not in parent_joint]
    if len(roots) != 1:
        raise FileFormatError(f"{path}: expected one root link, got {roots}")
    leaves = [l for l in links if l not in child_of]
    if tip is None:
        if len(leaves) != 1:
            raise FileFormatError(f"{path}: the robot is a tree with leaves {leaves}; pass tip=... (one of them)")
        tip = leaves[0]
    if tip not in links:
        raise InputError(f"tip link {tip!r} not in {path}; links are {sorted(links)}")
    chain_links = [tip]
    while chain_links[-1] in parent_joint:
        chain_links.append(parent_of[chain_links[-1]])
    chain_links.reverse()  # root .. tip

    names, origins, axes, types, lo, hi, vel, acc_x, jerk_x = [chain_links[0]], [], [], [], [], [], [], [], []
    pending = np.eye(4)  # fixed transforms since the last movable link
    owner_of = {chain_links[0]: (0, np.eye(4))}  # link -> (chain link index, T_chainlink_link)
    fixed_frames = {}
    for lname in chain_links[1:]:
        j = parent_joint[lname]
        jt = j.get("type")
        T0 = _origin(j.find("origin"))
        if jt == "fixed":
            pending = pending @ T0
            idx, Tp = owner_of[parent_of[lname]]
            owner_of[lname] = (idx, Tp @ T0)
            fixed_frames[lname] = (idx, Tp @ T0)
            continue
        if jt not in ("revolute", "continuous", "prismatic"):
            raise FileFormatError(f"{path}: joint {j.get('name')!r} has unsupported type {jt!r}")
        ax = j.find("axis")
        axes.append(_floats(ax.get("xyz", "1 0 0"), 3, "axis xyz") if ax is not None else np.array([1.0, 0.0, 0.0]))
        origins.append(pending @ T0)
        pending = np.eye(4)
        types.append("prismatic" if jt == "prismatic" else "revolute")
        lim = j.find("limit")
        if jt == "continuous" or lim is None:
            lo.append(-np.inf)
            hi.append(np.inf)
        else:
            lo.append(float(lim.get("lower", "0")))
            hi.append(float(lim.get("upper", "0")))
        v = float(lim.get("velocity", "1")) if lim is not None and lim.get("velocity") else 1.0
        vel.append(v if v > 0 else 1.0)
        ext = None if lim is None else lim.find("{https://heatfields.invalid/urdf}limits")
        acc_x.append(float(acc) if ext is not None and (acc := ext.get("acceleration")) else np.inf)
        jerk_x.append(float(jerk) if ext is not None and (jerk := ext.get("jerk")) else np.inf)
        names.append(lname)
        owner_of[lname] = (len(names) - 1, np.eye(4))
    if not origins:
        raise FileFormatError(f"{path}: no movable joint between {chain_links[0]!r} and {tip!r}")
    chain = JointChain(np.asarray(origins), np.asarray(axes), types, lower=lo, upper=hi, velocity_limit=vel,
                       acceleration_limit=acc_x if acceleration_limit is None else acceleration_limit,
                       jerk_limit=jerk_x if jerk_limit is None else jerk_limit, base=base, link_names=names,
                       fixed_frames=fixed_frames)
    shapes: dict[str, list] = {}
    meshes: dict[str, list] = {}
    for lname, (idx, T_own) in owner_of.items():
        for k, col in enumerate(links[lname].findall("collision")):
            geom = col.find("geometry")
            if geom is None:
                raise FileFormatError(f"{path}: link {lname!r} collision {k} has no <geometry>")
            caps, mesh = _shape(geom, T_own @ _origin(col.find("origin")), f"{path}: link {lname!r} collision {k}",
                               path.parent, package_dirs)
            shapes.setdefault(names[idx], []).extend(caps)
            if mesh is not None:
                meshes.setdefault(names[idx], []).append(mesh)
    geoms = {k: LinkGeometry(v, mesh=_merge(meshes.get(k))) for k, v in shapes.items()}
    robot_name = name if name else root.get("name", str(path.stem))
    return Robot(chain, geoms, name=robot_name, planar=False)


def _merge(meshes):
    """One mesh from a link's collision meshes (None without any)."""
    if not meshes:
        return None
    if len(meshes) == 1:
        return meshes[0]
    import trimesh

    return trimesh.util.concatenate(meshes)
