"""Serial kinematic chains from Denavit-Hartenberg parameters (revolute joints).

Conventions (both supported, chosen by ``convention``):

- ``"standard"`` (Denavit-Hartenberg): ``T_{i-1,i} = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``;
  joint ``i`` turns about ``z_{i-1}`` through the origin of frame ``i-1``.
- ``"modified"`` (Craig): ``T_{i-1,i} = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)``; joint
  ``i`` turns about ``z_i`` through the origin of frame ``i``. Row ``i`` of the parameter arrays
  holds ``(a_{i-1}, d_i, alpha_{i-1})``, as in the Franka Panda's published table.

``theta_i = q_i + offset_i``. Link ``i`` (``i = 1..n``) is the body carrying frame ``i``; it is
moved by joints ``1..i``. Link 0 is the base. Frames are ``(..., 4, 4)`` homogeneous transforms
``T_world_link`` (``world = R @ local + p``). All methods take a leading batch of
configurations ``q`` ``(..., n)`` [rad].

Geometric Jacobians (:meth:`SerialChain.jacobian`) map ``qdot`` [rad/s] to the twist
``[v; omega]`` of a point rigidly attached to a link: rows 0-2 the linear velocity [m/s] of
the point, rows 3-5 the angular velocity [rad/s] of the link, both in world coordinates;
columns of joints beyond the link are zero.
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, as_rng
from ..errors import InputError

__all__ = ["SerialChain", "manipulability", "damped_pinv"]


def _rate_limit(value, name: str, n: int) -> np.ndarray:
    """``(n,)`` positive limits (``inf`` allowed: unlimited); None gives ``inf``."""
    if value is None:
        return np.full(n, np.inf)
    arr = np.array(value, dtype=np.float64).reshape(-1)
    if arr.shape != (n,) or np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise InputError(f"{name} must be ({n},) positive limits (inf for none), got {value!r}")
    return arr


class SerialChain:
    """A serial chain of revolute joints described by DH parameters.

    Args:
        a: ``(n,)`` link lengths [m] (``a_i`` standard, ``a_{i-1}`` modified).
        d: ``(n,)`` link offsets [m].
        alpha: ``(n,)`` link twists [rad] (``alpha_i`` standard, ``alpha_{i-1}`` modified).
        convention: ``"standard"`` or ``"modified"``.
        offset: ``(n,)`` joint angle offsets [rad], default zeros.
        lower, upper: ``(n,)`` joint limits [rad]; default unlimited (``-inf, inf``).
        velocity_limit: ``(n,)`` joint speed limits [rad/s]; default ones.
        acceleration_limit, jerk_limit: ``(n,)`` [rad/s^2], [rad/s^3]; default unlimited (inf).
        base: ``(4, 4)`` ``T_world_base``; default identity.
        link_names: ``n + 1`` names for links ``0..n``; default ``"link0" .. "link{n}"``.
    """

    def __init__(self, a, d, alpha, *, convention: str = "standard", offset=None, lower=None, upper=None,
                 velocity_limit=None, acceleration_limit=None, jerk_limit=None, base=None, link_names=None):
        self.a = as_finite_array(a, "a", shape=(None,)).copy()
        n = self.a.shape[0]
        if n < 1:
            raise InputError("a serial chain needs at least one joint")
        self.d = as_finite_array(d, "d", shape=(n,)).copy()
        self.alpha = as_finite_array(alpha, "alpha", shape=(n,)).copy()
        if convention not in ("standard", "modified"):
            raise InputError(f"convention must be 'standard' or 'modified', got {convention!r}")
        self.convention = convention
        self.offset = np.zeros(n) if offset is None else as_finite_array(offset, "offset", shape=(n,)).copy()
        self._setup(n, lower, upper, velocity_limit, acceleration_limit, jerk_limit, base, link_names)
        for arr in (self.a, self.d, self.alpha, self.offset):
            arr.setflags(write=False)

    def _setup(self, n, lower, upper, velocity_limit, acceleration_limit, jerk_limit, base, link_names) -> None:
        """Validate and store the limits, the base transform and the link names (shared by all chains)."""
        self._n = int(n)
        self.lower = np.full(n, -np.inf) if lower is None else np.asarray(lower, dtype=np.float64).copy()
        self.upper = np.full(n, np.inf) if upper is None else np.asarray(upper, dtype=np.float64).copy()
        if self.lower.shape != (n,) or self.upper.shape != (n,) or np.any(np.isnan(self.lower)) or np.any(np.isnan(self.upper)):
            raise InputError(f"lower and upper must be ({n},) joint limits without NaN")
        if np.any(self.lower > self.upper):
            raise InputError(f"joint limits must satisfy lower <= upper, got lower={self.lower} upper={self.upper}")
        self.velocity_limit = np.ones(n) if velocity_limit is None else as_finite_array(velocity_limit, "velocity_limit", shape=(n,)).copy()
        if np.any(self.velocity_limit <= 0):
            raise InputError("velocity_limit must be positive")
        self.acceleration_limit = _rate_limit(acceleration_limit, "acceleration_limit", n)
        self.jerk_limit = _rate_limit(jerk_limit, "jerk_limit", n)
        self.base = np.eye(4) if base is None else as_finite_array(base, "base", shape=(4, 4)).copy()
        names = [f"link{i}" for i in range(n + 1)] if link_names is None else [str(s) for s in link_names]
        if len(names) != n + 1 or len(set(names)) != n + 1:
            raise InputError(f"link_names must be {n + 1} unique names (links 0..{n}), got {link_names!r}")
        self.link_names = names
        for arr in (self.lower, self.upper, self.velocity_limit, self.acceleration_limit, self.jerk_limit, self.base):
            arr.setflags(write=False)

    # ------------------------------------------------------------------ basics
    #: joint kinds, ``"revolute"`` or ``"prismatic"`` per joint (DH chains are all revolute)
    @property
    def joint_types(self) -> tuple[str, ...]:
        return ("revolute",) * self.n_joints

    @property
    def n_joints(self) -> int:
        return self._n

    def __repr__(self) -> str:
        return f"SerialChain({self.n_joints} joints, {self.convention} DH)"

    def link_index(self, link) -> int:
        """Index ``0..n`` of a link given by name or index (errors list the valid names)."""
        if isinstance(link, (int, np.integer)) and not isinstance(link, bool):
            if 0 <= int(link) <= self.n_joints:
                return int(link)
            raise InputError(f"link index {link} out of range 0..{self.n_joints}")
        if isinstance(link, str) and link in self.link_names:
            return self.link_names.index(link)
        raise InputError(f"unknown link {link!r}; valid links are {self.link_names} (or indices 0..{self.n_joints})")

    def check_q(self, q, name: str = "q") -> np.ndarray:
        """``q`` as a finite float array ``(..., n)``."""
        arr = as_finite_array(q, name)
        if arr.ndim == 0 or arr.shape[-1] != self.n_joints:
            raise InputError(f"{name} must have shape (..., {self.n_joints}) [rad], got {arr.shape}")
        return arr

    def within_limits(self, q, tol: float = 0.0) -> np.ndarray:
        """Boolean ``(...,)``: all joints within ``[lower - tol, upper + tol]``."""
        q = self.check_q(q)
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=-1)

    def clamp(self, q) -> np.ndarray:
        """``q`` clipped to the joint limits (the thesis's joint-limit strategy)."""
        return np.clip(self.check_q(q), self.lower, self.upper)

    def random_configurations(self, n: int, rng=None, margin: float = 0.0) -> np.ndarray:
        """``(n, n_joints)`` configurations uniform within the limits shrunk by ``margin`` [rad].

        Unlimited joints are sampled in ``[-pi, pi]``.
        """
        rng = as_rng(rng)
        lo = np.where(np.isfinite(self.lower), self.lower + margin, -np.pi)
        hi = np.where(np.isfinite(self.upper), self.upper - margin, np.pi)
        if np.any(hi < lo):
            raise InputError(f"margin {margin} leaves no room inside the joint limits")
        return lo + rng.random((int(n), self.n_joints)) * (hi - lo)

    # ------------------------------------------------------------------ kinematics
    def _joint_transforms(self, q: np.ndarray) -> np.ndarray:
        """``(..., n, 4, 4)`` transforms ``T_{i-1,i}``."""
        th = q + self.offset
        ct, st = np.cos(th), np.sin(th)
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        a, d = self.a, self.d
        T = np.zeros(q.shape + (4, 4))
        one = np.ones_like(th)
        if self.convention == "standard":
            # Rz(th) Tz(d) Tx(a) Rx(al)
            T[..., 0, 0] = ct
            T[..., 0, 1] = -st * ca
            T[..., 0, 2] = st * sa
            T[..., 0, 3] = a * ct
            T[..., 1, 0] = st
            T[..., 1, 1] = ct * ca
            T[..., 1, 2] = -ct * sa
            T[..., 1, 3] = a * st
            T[..., 2, 1] = sa * one
            T[..., 2, 2] = ca * one
            T[..., 2, 3] = d * one
        else:
            # Rx(al) Tx(a) Rz(th) Tz(d)
            T[..., 0, 0] = ct
            T[..., 0, 1] = -st
            T[..., 0, 3] = a * one
            T[..., 1, 0] = st * ca
            T[..., 1, 1] = ct * ca
            T[..., 1, 2] = -sa * one
            T[..., 1, 3] = -sa * d
            T[..., 2, 0] = st * sa
            T[..., 2, 1] = ct * sa
            T[..., 2, 2] = ca * one
            T[..., 2, 3] = ca * d
        T[..., 3, 3] = 1.0
        return T

    def fk(self, q) -> np.ndarray:
        """``(..., n + 1, 4, 4)`` world transforms of link frames ``0..n`` at ``q`` ``(..., n)``."""
        q = self.check_q(q)
        A = self._joint_transforms(q)
        out = np.empty(q.shape[:-1] + (self.n_joints + 1, 4, 4))
        out[..., 0, :, :] = self.base
        for i in range(self.n_joints):
            out[..., i + 1, :, :] = out[..., i, :, :] @ A[..., i, :, :]
        return out

    def link_transform(self, q, link) -> np.ndarray:
        """``(..., 4, 4)`` ``T_world_link`` of one link."""
        return self.fk(q)[..., self.link_index(link), :, :]

    def points_world(self, q, link, points_local, frames: np.ndarray | None = None) -> np.ndarray:
        """World positions ``(..., P, 3)`` of points ``(P, 3)`` given in a link's frame [m]."""
        i = self.link_index(link)
        P = as_finite_array(points_local, "points_local")
        if P.ndim == 1:
            P = P[None, :]
        if P.ndim != 2 or P.shape[1] != 3:
            raise InputError(f"points_local must have shape (P, 3) in metres, got {P.shape}")
        F = self.fk(q) if frames is None else frames
        T = F[..., i, :, :]
        return np.einsum("...ij,pj->...pi", T[..., :3, :3], P) + T[..., None, :3, 3]

    def joint_axes(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint axes ``(..., n, 3)`` and points on them ``(..., n, 3)`` in world coordinates."""
        if self.convention == "standard":
            F = frames[..., :-1, :, :]  # joint i about z_{i-1}
        else:
            F = frames[..., 1:, :, :]  # joint i about z_i
        return F[..., :3, 2], F[..., :3, 3]

    def jacobian(self, q, link, points_local=None, frames: np.ndarray | None = None) -> np.ndarray:
        """Geometric Jacobian of points attached to ``link``.

        Args:
            q: ``(..., n)`` configuration(s) [rad].
            link: link name or index.
            points_local: ``(P, 3)`` points in the link frame [m]; default the frame origin.
            frames: precomputed ``fk(q)`` to avoid recomputation.

        Returns:
            ``(..., P, 6, n)`` (``(..., 6, n)`` when ``points_local`` is None): rows ``[v; omega]``.
        """
        q = self.check_q(q)
        i = self.link_index(link)
        F = self.fk(q) if frames is None else frames
        single = points_local is None
        pts = np.zeros((1, 3)) if single else points_local
        p = self.points_world(q, i, pts, frames=F)  # (..., P, 3)
        z, o = self.joint_axes(F)  # (..., n, 3)
        n = self.n_joints
        mask = (np.arange(1, n + 1) <= i).astype(np.float64)  # joints moving link i
        zm = z * mask[:, None]
        # linear: z_j x (p - o_j)
        r = p[..., :, None, :] - o[..., None, :, :]  # (..., P, n, 3)
        lin = np.cross(np.broadcast_to(zm[..., None, :, :], r.shape), r)  # (..., P, n, 3)
        J = np.empty(p.shape[:-1] + (6, n))
        J[..., :3, :] = np.swapaxes(lin, -1, -2)
        J[..., 3:, :] = np.swapaxes(np.broadcast_to(zm[..., None, :, :], r.shape), -1, -2)
        return J[..., 0, :, :] if single else J

    def point_jacobian(self, frames: np.ndarray, link, points_world) -> np.ndarray:
        """Linear Jacobians ``(P, 3, n)`` of world points ``(P, 3)`` [m] rigidly attached to ``link``
        at the configuration of ``frames`` ``(n + 1, 4, 4)`` (``v = J qdot``, columns of joints
        beyond the link are zero)."""
        i = self.link_index(link)
        z, o = self.joint_axes(frames)
        p = np.atleast_2d(np.asarray(points_world, dtype=np.float64))
        J = np.zeros((p.shape[0], 3, self.n_joints))
        for j in range(i):
            if self.joint_types[j] == "prismatic":
                J[:, :, j] = z[j]
            else:
                r = p - o[j]
                J[:, 0, j] = z[j, 1] * r[:, 2] - z[j, 2] * r[:, 1]
                J[:, 1, j] = z[j, 2] * r[:, 0] - z[j, 0] * r[:, 2]
                J[:, 2, j] = z[j, 0] * r[:, 1] - z[j, 1] * r[:, 0]
        return J

    def reach(self) -> float:
        """Upper bound [m] on the distance of any link origin from the base origin."""
        return float(np.sum(np.abs(self.a)) + np.sum(np.abs(self.d)))


def manipulability(J, rows=None) -> np.ndarray:
    """Yoshikawa manipulability ``sqrt(det(J J^T))`` of Jacobians ``(..., m, n)`` (Eq. 3.10).

    ``rows`` selects task rows first (e.g. ``(0, 1, 5)`` for a planar arm). It is zero when the
    selected rows are rank deficient, e.g. the full 6-row Jacobian of a link moved by fewer
    than 6 joints. Tiny negative determinants from rounding are clipped to 0.
    """
    J = as_finite_array(J, "J")
    if J.ndim < 2:
        raise InputError(f"J must have shape (..., m, n), got {J.shape}")
    if rows is not None:
        J = J[..., list(rows), :]
    det = np.linalg.det(J @ np.swapaxes(J, -1, -2))
    return np.sqrt(np.maximum(det, 0.0))


def damped_pinv(A: np.ndarray, b: np.ndarray, eps: float = 1e-2, lam_max: float = 1e-1) -> tuple[np.ndarray, float]:
    """Damped least-squares solution ``x = argmin |A x - b|^2 + lam^2 |x|^2`` via the SVD.

    ``lam`` is 0 while the smallest singular value exceeds ``eps`` (then ``x = A^+ b``, the
    minimum-norm least-squares solution), and grows smoothly to ``lam_max`` as it goes to 0
    (``lam^2 = lam_max^2 (1 - (s_min / eps)^2)``, Nakamura & Hanafusa / Maciejewski), which
    bounds ``|x|`` near singular configurations.

    Returns:
        ``(x, lam)``.
    """
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    smin = s[-1] if s.size else 0.0
    lam2 = 0.0 if smin >= eps else lam_max**2 * (1.0 - (smin / eps) ** 2)
    # the minimum-norm pseudoinverse drops exactly-null directions (s == 0) instead of amplifying
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(s**2 + lam2 > 0, s / (s**2 + lam2), 0.0)
    x = Vt.T @ (f * (U.T @ b))
    return x, float(np.sqrt(lam2))
