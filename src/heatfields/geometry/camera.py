"""A virtual depth camera: single-view scans of meshes and procedural shapes.

A :class:`DepthCamera` is a pinhole camera (OpenCV convention: camera x right, y down, z
forward along the optical axis) with intrinsics ``fx, fy, cx, cy`` [px] (or a horizontal field
of view). Pixel ``(i, j)`` (row, column) looks along the camera-frame ray

    d_ij = ((j - cx) / fx, (i - cy) / fy, 1),

and :meth:`DepthCamera.capture` intersects every ray with the triangles of a :class:`Mesh`
(z-buffer: exact Moller-Trumbore ray-triangle tests for the pixels inside each projected
triangle's bounding box, nearest hit kept, so back faces and occluded parts are never
returned). A real range sensor then

* drops returns at grazing incidence: a hit is kept only when the angle ``theta`` between the
  ray and the (two-sided) face normal satisfies ``theta <= max_incidence_deg`` (default 78);
* adds depth noise along the ray: ``p = o + (r + sigma e) u`` with ``u`` the unit ray, ``r``
  the true range and ``e ~ N(0, 1)`` drawn from the explicit ``rng``;
* optionally quantises the depth ``z`` (along the optical axis) to multiples of
  ``depth_resolution`` [m].

The result is a :class:`~heatfields.PointCloud` whose ``viewpoint`` is the camera centre, so its
estimated normals face the camera (the single-view rule of
:func:`~heatfields.geometry.pointcloud.orient_normals`).

Procedural shapes: :func:`shape_mesh` builds a fine triangle mesh of the shapes of
:mod:`heatfields.geometry.shapes` from their parametric form (surfaces of revolution, canal
surfaces, height fields: concave shapes such as the bowl and the cup come out right, unlike a
convex hull), plus ``"bumpy"``, a star-shaped blob with smooth bumps. :func:`virtual_scan`
makes an open, noisy single-view scan of about ``n_points`` points of a shape or mesh from a
named or given view direction: the test bed for controllers on partial scans (issue 9).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._numba import HAVE_NUMBA, njit
from .._validation import as_finite_array, as_rng, check_int, check_nonnegative, check_positive
from ..errors import GeometryError, InputError
from .mesh import Mesh
from .pointcloud import PointCloud

__all__ = ["DepthCamera", "DepthScan", "look_at", "shape_mesh", "virtual_scan", "SCAN_SHAPES", "raycast_numpy"]


# ====================================================================== poses
def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera pose ``T_world_camera`` ``(4, 4)`` of a camera at ``eye`` ``(3,)`` [m] looking at
    ``target`` ``(3,)`` [m] (OpenCV axes: z forward, x right, y down, so ``up`` ``(3,)``
    appears upward in the image): ``z = (target - eye) / |.|``, ``x = z x up / |.|``,
    ``y = z x x``; ``p_world = R p_camera + eye``.

    Raises:
        InputError: ``eye == target``, or ``up`` parallel to the viewing direction.
    """
    e = as_finite_array(eye, "eye", shape=(3,))
    t = as_finite_array(target, "target", shape=(3,))
    u = as_finite_array(up, "up", shape=(3,))
    z = t - e
    nz = float(np.linalg.norm(z))
    if nz == 0.0:
        raise InputError("look_at: eye and target coincide; the viewing direction is undefined")
    z = z / nz
    x = np.cross(z, u)
    nx = float(np.linalg.norm(x))
    if nx < 1e-9 * max(float(np.linalg.norm(u)), 1e-300):
        raise InputError(f"look_at: up {u.tolist()} is parallel to the viewing direction {z.tolist()}; pass another up")
    x = x / nx
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, e
    return T


def _as_pose(T) -> tuple[np.ndarray, np.ndarray]:
    T = as_finite_array(T, "T_world_camera", shape=(4, 4))
    R, t = T[:3, :3], T[:3, 3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-8) or np.linalg.det(R) < 0:
        raise InputError("T_world_camera[:3, :3] must be a proper rotation (orthonormal, det = +1); use look_at")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise InputError(f"T_world_camera's last row must be (0, 0, 0, 1), got {T[3].tolist()}")
    return R, t


# ====================================================================== ray casting
@njit
def _zbuffer_kernel(V, F, fx, fy, cx, cy, W, H, near, far):  # pragma: no cover - compiled
    """Nearest hit per pixel: ``(z (H*W,), face (H*W,))`` with ``z`` the depth along the optical
    axis (the ray parameter of ``d = (x, y, 1)``), ``inf`` / ``-1`` where nothing is hit."""
    n = H * W
    zbuf = np.full(n, np.inf)
    fbuf = np.full(n, -1, dtype=np.int64)
    for f in range(F.shape[0]):
        a = V[F[f, 0]]
        b = V[F[f, 1]]
        c = V[F[f, 2]]
        if a[2] < near and b[2] < near and c[2] < near:
            continue
        if a[2] > far and b[2] > far and c[2] > far:
            continue
        if a[2] >= near and b[2] >= near and c[2] >= near:
            ua, va = fx * a[0] / a[2] + cx, fy * a[1] / a[2] + cy
            ub, vb = fx * b[0] / b[2] + cx, fy * b[1] / b[2] + cy
            uc, vc = fx * c[0] / c[2] + cx, fy * c[1] / c[2] + cy
            j0 = int(np.floor(min(ua, ub, uc))) - 1
            j1 = int(np.ceil(max(ua, ub, uc))) + 1
            i0 = int(np.floor(min(va, vb, vc))) - 1
            i1 = int(np.ceil(max(va, vb, vc))) + 1
            j0, i0 = max(j0, 0), max(i0, 0)
            j1, i1 = min(j1, W - 1), min(i1, H - 1)
        else:  # crosses the near plane: no finite projection, test the whole image
            j0, i0, j1, i1 = 0, 0, W - 1, H - 1
        if j0 > j1 or i0 > i1:
            continue
        e1x, e1y, e1z = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        e2x, e2y, e2z = c[0] - a[0], c[1] - a[1], c[2] - a[2]
        tx, ty, tz = -a[0], -a[1], -a[2]
        # q = t x e1 does not depend on the ray
        qx = ty * e1z - tz * e1y
        qy = tz * e1x - tx * e1z
        qz = tx * e1y - ty * e1x
        tq = e2x * qx + e2y * qy + e2z * qz
        scale = (abs(e1x) + abs(e1y) + abs(e1z)) * (abs(e2x) + abs(e2y) + abs(e2z))
        for i in range(i0, i1 + 1):
            dy = (i - cy) / fy
            for j in range(j0, j1 + 1):
                dx = (j - cx) / fx
                # p = d x e2, det = e1 . p
                px = dy * e2z - e2y
                py = e2x - dx * e2z
                pz = dx * e2y - dy * e2x
                det = e1x * px + e1y * py + e1z * pz
                if abs(det) <= 1e-14 * scale:
                    continue
                inv = 1.0 / det
                u = (tx * px + ty * py + tz * pz) * inv
                if u < 0.0 or u > 1.0:
                    continue
                v = (dx * qx + dy * qy + qz) * inv
                if v < 0.0 or u + v > 1.0:
                    continue
                z = tq * inv
                k = i * W + j
                if z > near and z < far and z < zbuf[k]:
                    zbuf[k] = z
                    fbuf[k] = f
    return zbuf, fbuf


def raycast_numpy(dirs, V, F, near: float = 0.0, far: float = np.inf, chunk: int = 256):
    """Reference ray caster (pure numpy, brute force over all triangles) for rays from the
    origin along ``dirs`` ``(R, 3)`` (ray ``t d``) against triangles ``V[F]``: returns the ray
    parameter ``t`` ``(R,)`` of the nearest hit with ``near < t < far`` (``inf`` if none) and its
    face ``(R,)`` (``-1``). ``O(R F)``: for tests and small meshes."""
    D = np.asarray(dirs, dtype=np.float64)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = B - A, C - A
    tv = -A
    q = np.cross(tv, e1)
    scale = np.abs(e1).sum(axis=1) * np.abs(e2).sum(axis=1)
    t_out = np.full(D.shape[0], np.inf)
    f_out = np.full(D.shape[0], -1, dtype=np.int64)
    for s in range(0, D.shape[0], chunk):
        d = D[s : s + chunk, None, :]
        p = np.cross(d, e2[None])
        det = np.einsum("fk,rfk->rf", e1, p)
        ok = np.abs(det) > 1e-14 * scale[None]
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        u = np.einsum("fk,rfk->rf", tv, p) * inv
        v = np.einsum("rk,fk->rf", d[:, 0], q) * inv
        t = np.einsum("fk,fk->f", e2, q)[None] * inv
        hit = ok & (u >= 0) & (u <= 1) & (v >= 0) & (u + v <= 1) & (t > near) & (t < far)
        t = np.where(hit, t, np.inf)
        j = np.argmin(t, axis=1)
        t_out[s : s + chunk] = t[np.arange(t.shape[0]), j]
        f_out[s : s + chunk] = np.where(np.isfinite(t_out[s : s + chunk]), j, -1)
    return t_out, f_out


# ====================================================================== camera
@dataclass
class DepthScan:
    """One capture of a :class:`DepthCamera`.

    Attributes:
        cloud: the scan as a :class:`~heatfields.PointCloud` (``viewpoint`` = camera centre).
        depth: ``(H, W)`` depth image [m] along the optical axis (noise and quantisation
            included), NaN where there is no return.
        pixels: ``(N, 2)`` (row, column) of each point of ``cloud``.
        faces: ``(N,)`` mesh face hit by each point's ray.
        true_points: ``(N, 3)`` exact hit points on the mesh [m] (before noise).
        true_normals: ``(N, 3)`` face normals at the hits, turned to face the camera.
        incidence_deg: ``(N,)`` angle between each ray and the surface normal [deg].
        eye: ``(3,)`` camera centre [m]; T_world_camera: ``(4, 4)``.
        n_hits: rays that hit the mesh before the grazing drop-out.
    """

    cloud: PointCloud
    depth: np.ndarray
    pixels: np.ndarray
    faces: np.ndarray
    true_points: np.ndarray
    true_normals: np.ndarray
    incidence_deg: np.ndarray
    eye: np.ndarray
    T_world_camera: np.ndarray
    n_hits: int


class DepthCamera:
    """A pinhole depth camera (module docstring) with grazing drop-out, range noise and
    optional depth quantisation.

    Args:
        width, height: image size [px].
        fov_deg: horizontal field of view [deg] (default 60), used when ``fx`` is not given:
            ``fx = fy = (width / 2) / tan(fov / 2)``.
        fx, fy: focal lengths [px] (``fy`` defaults to ``fx``).
        cx, cy: principal point [px] (default the image centre, ``(width - 1) / 2``,
            ``(height - 1) / 2``; integer pixel coordinates are pixel centres).
        near, far: depth range [m] along the optical axis.
        max_incidence_deg: drop returns whose ray-to-normal angle exceeds this [deg] (90 keeps
            all; default 78, typical of structured-light and time-of-flight sensors).
        noise: default range-noise standard deviation ``sigma`` [m] along the ray (default 0).
        depth_resolution: quantisation step of the depth [m] (0 = none).
    """

    def __init__(self, width: int = 320, height: int = 240, *, fov_deg: float = 60.0, fx=None, fy=None, cx=None,
                 cy=None, near: float = 0.01, far: float = 10.0, max_incidence_deg: float = 78.0,
                 noise: float = 0.0, depth_resolution: float = 0.0):
        self.width = check_int(width, "width", minimum=1, maximum=1 << 14)
        self.height = check_int(height, "height", minimum=1, maximum=1 << 14)
        if fx is None:
            fov = check_positive(fov_deg, "fov_deg")
            if fov >= 180.0:
                raise InputError(f"fov_deg must be below 180 for a pinhole camera, got {fov}")
            fx = 0.5 * self.width / np.tan(np.deg2rad(fov) / 2.0)
        self.fx = check_positive(fx, "fx")
        self.fy = self.fx if fy is None else check_positive(fy, "fy")
        self.cx = 0.5 * (self.width - 1) if cx is None else float(as_finite_array(cx, "cx", shape=()))
        self.cy = 0.5 * (self.height - 1) if cy is None else float(as_finite_array(cy, "cy", shape=()))
        self.near = check_positive(near, "near")
        self.far = check_positive(far, "far")
        if self.far <= self.near:
            raise InputError(f"far ({far}) must exceed near ({near})")
        self.max_incidence_deg = check_positive(max_incidence_deg, "max_incidence_deg")
        if self.max_incidence_deg > 90.0:
            raise InputError(f"max_incidence_deg must be in (0, 90], got {max_incidence_deg}")
        self.noise = check_nonnegative(noise, "noise")
        self.depth_resolution = check_nonnegative(depth_resolution, "depth_resolution")

    def __repr__(self) -> str:
        return (f"DepthCamera({self.width}x{self.height}, fx={self.fx:.4g}, fy={self.fy:.4g}, "
                f"max_incidence={self.max_incidence_deg:g} deg, noise={self.noise:g} m)")

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view [deg]."""
        return (float(np.rad2deg(2 * np.arctan(0.5 * self.width / self.fx))),
                float(np.rad2deg(2 * np.arctan(0.5 * self.height / self.fy))))

    def ray_directions(self) -> np.ndarray:
        """``(H * W, 3)`` camera-frame rays ``((j - cx) / fx, (i - cy) / fy, 1)``, row-major."""
        i, j = np.meshgrid(np.arange(self.height), np.arange(self.width), indexing="ij")
        return np.stack([(j.ravel() - self.cx) / self.fx, (i.ravel() - self.cy) / self.fy,
                         np.ones(i.size)], axis=1)

    def render(self, mesh: Mesh, T_world_camera, *, backend: str = "auto") -> tuple[np.ndarray, np.ndarray]:
        """Exact depth image ``(H, W)`` [m] (``inf`` = no hit) and face-index image ``(H, W)``
        (``-1``) of ``mesh`` seen from ``T_world_camera``: no drop-out, no noise.

        ``backend``: "auto" (numba z-buffer when available), "numba", or "numpy" (brute-force
        reference, ``O(pixels x faces)``)."""
        if not isinstance(mesh, Mesh):
            raise InputError(f"render needs a heatfields Mesh, got {type(mesh).__name__}")
        if backend not in ("auto", "numba", "numpy"):
            raise InputError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        R, t = _as_pose(T_world_camera)
        Vc = np.ascontiguousarray((mesh.vertices - t) @ R)
        F = np.ascontiguousarray(mesh.faces)
        use_numba = backend == "numba" or (backend == "auto" and HAVE_NUMBA)
        if use_numba:
            z, f = _zbuffer_kernel(Vc, F, self.fx, self.fy, self.cx, self.cy, self.width, self.height,
                                   self.near, self.far)
        else:
            z, f = raycast_numpy(self.ray_directions(), Vc, F, self.near, self.far)
        return z.reshape(self.height, self.width), f.reshape(self.height, self.width)

    def _count_returns(self, mesh: Mesh, T_world_camera, z: np.ndarray, f: np.ndarray) -> int:
        """Returns that survive the grazing drop-out in a rendered ``(z, f)`` pair (no noise)."""
        R, _ = _as_pose(T_world_camera)
        hit = np.flatnonzero(f.ravel() >= 0)
        u = self.ray_directions()[hit] @ R.T
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        cos_inc = np.abs(np.einsum("ij,ij->i", mesh.face_normals[f.ravel()[hit]], u))
        return int(np.sum(cos_inc >= np.cos(np.deg2rad(self.max_incidence_deg))))

    def capture(self, geometry, T_world_camera, *, rng=None, noise: float | None = None, k: int = 16,
                normals: str = "estimated", name: str | None = None, backend: str = "auto") -> DepthScan:
        """Scan ``geometry`` (a :class:`Mesh`, a procedural-shape name of :func:`shape_mesh` or a
        :class:`~heatfields.geometry.shapes.ShapeCloud`) from ``T_world_camera`` ``(4, 4)``.

        Args:
            rng: seed or Generator for the range noise (required when the noise is > 0 for
                reproducible scans; ``None`` draws fresh entropy).
            noise: range-noise sigma [m] (default the camera's ``noise``).
            k: neighbourhood size of the returned cloud.
            normals: "estimated" (PCA normals oriented to the camera, as for a real scan) or
                "exact" (the hit faces' normals, turned to face the camera).
            name: name of the cloud (default ``"<mesh name> scan"``).

        Raises:
            GeometryError: fewer than ``k + 1`` returns (the camera sees (almost) nothing:
                the object is outside the view, behind the camera, or seen only at grazing
                angles).
        """
        mesh = as_mesh(geometry)
        if normals not in ("estimated", "exact"):
            raise InputError(f"normals must be 'estimated' or 'exact', got {normals!r}")
        sigma = self.noise if noise is None else check_nonnegative(noise, "noise")
        k = check_int(k, "k", minimum=4)
        R, eye = _as_pose(T_world_camera)
        z, f = self.render(mesh, T_world_camera, backend=backend)
        z, f = z.ravel(), f.ravel()
        hit = np.flatnonzero(f >= 0)
        n_hits = int(hit.size)
        dirs_c = self.ray_directions()[hit]
        dirs_w = dirs_c @ R.T
        rng_len = np.linalg.norm(dirs_w, axis=1)
        u = dirs_w / rng_len[:, None]  # unit rays, world frame
        P_true = eye + z[hit, None] * dirs_w
        fn = mesh.face_normals[f[hit]]
        cos_inc = np.abs(np.einsum("ij,ij->i", fn, u))
        inc = np.rad2deg(np.arccos(np.clip(cos_inc, 0.0, 1.0)))
        keep = inc <= self.max_incidence_deg
        hit, u, P_true, fn, inc = hit[keep], u[keep], P_true[keep], fn[keep], inc[keep]
        r = z[hit] * rng_len[keep]  # true range [m]
        if sigma > 0:
            r = r + sigma * as_rng(rng).standard_normal(r.shape[0])
        zc = r / rng_len[keep]  # depth along the optical axis
        if self.depth_resolution > 0:
            zc = np.round(zc / self.depth_resolution) * self.depth_resolution
        ok = zc > self.near
        hit, u, P_true, fn, inc, zc = hit[ok], u[ok], P_true[ok], fn[ok], inc[ok], zc[ok]
        if hit.size <= k:
            raise GeometryError(
                f"the camera sees {hit.size} point(s) of {mesh.name or 'the mesh'} ({n_hits} rays hit it before the "
                f"grazing drop-out at {self.max_incidence_deg:g} deg); a scan needs more than k={k}. Point the camera at "
                "the object (look_at(eye, target)), move it closer, or widen the field of view"
            )
        P = eye + zc[:, None] * (u * rng_len[keep][ok][:, None])
        n_true = np.where((np.einsum("ij,ij->i", fn, u) > 0)[:, None], -fn, fn)
        cloud = PointCloud(P, normals=n_true if normals == "exact" else None, k=k, viewpoint=eye,
                           on_duplicates="merge", name=name or f"{mesh.name or 'mesh'} scan")
        ki = cloud.kept_index
        depth = np.full(self.height * self.width, np.nan)
        depth[hit] = zc
        pix = np.stack(np.divmod(hit, self.width), axis=1)
        return DepthScan(cloud=cloud, depth=depth.reshape(self.height, self.width), pixels=pix[ki],
                         faces=f[hit][ki], true_points=P_true[ki], true_normals=n_true[ki],
                         incidence_deg=inc[ki], eye=eye.copy(), T_world_camera=np.array(T_world_camera, dtype=float),
                         n_hits=n_hits)

    def scan(self, geometry, T_world_camera, *, rng=None, noise: float | None = None, **kwargs) -> PointCloud:
        """The point cloud of :meth:`capture` (same arguments)."""
        return self.capture(geometry, T_world_camera, rng=rng, noise=noise, **kwargs).cloud


# ====================================================================== procedural meshes
def _merge_vertices(V: np.ndarray, F: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Weld vertices closer than ``tol`` (seams, poles): faces that collapse are dropped by Mesh."""
    import scipy.sparse as sp

    from ..spatial import KDTree

    pairs = KDTree(V).query_pairs(tol)
    n = V.shape[0]
    if pairs.size == 0:
        return V, F
    G = sp.coo_matrix((np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, lab = sp.csgraph.connected_components(G, directed=False)
    rep = np.zeros(lab.max() + 1, dtype=np.int64)
    rep[lab[::-1]] = np.arange(n)[::-1]  # first vertex of each group
    F = rep[lab][F]
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])]
    return V, F


def _rows_mesh(rows: np.ndarray, name: str, *, periodic_v: bool = True, periodic_u: bool = False) -> Mesh:
    """Triangulate a grid of points ``rows`` ``(nu, nv, 3)`` (quads split along a diagonal);
    ``periodic_v`` closes each row, ``periodic_u`` joins the last row to the first. Coincident
    vertices (poles, seams) are welded."""
    nu, nv, _ = rows.shape
    idx = np.arange(nu * nv).reshape(nu, nv)
    if periodic_v:
        idx = np.concatenate([idx, idx[:, :1]], axis=1)
    if periodic_u:
        idx = np.concatenate([idx, idx[:1]], axis=0)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    # (u, v) -> wound so that the normal is X_v x X_u: outward for the profiles used here
    F = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    V = rows.reshape(-1, 3)
    scale = float(np.linalg.norm(np.ptp(V, axis=0)))
    V, F = _merge_vertices(V, F, 1e-9 * scale)
    return Mesh(V, F, name=name)


def _revolution_rows(t: np.ndarray, r: np.ndarray, z: np.ndarray, nv: int) -> np.ndarray:
    phi = 2.0 * np.pi * np.arange(nv) / nv
    return np.stack([r[:, None] * np.cos(phi)[None], r[:, None] * np.sin(phi)[None],
                     np.broadcast_to(z[:, None], (t.size, nv))], axis=-1)


def _canal_rows(length: float, kappa: float, rfun, drfun, nu: int, nv: int, ncap: int) -> np.ndarray:
    """Rows of the closed canal surface of :func:`heatfields.geometry.shapes.banana` /
    ``bent_capsule`` (centreline: arc in the x-z plane of arclength ``length``, curvature
    ``kappa``; normal ``-r' T + sqrt(1 - r'^2)(cos v N + sin v B)``; spherical end caps)."""

    def arc(s):
        th = kappa * s
        if kappa == 0.0:
            c = np.stack([np.zeros_like(s), np.zeros_like(s), s], axis=-1)
        else:
            c = np.stack([(1.0 - np.cos(th)) / kappa, np.zeros_like(s), np.sin(th) / kappa], axis=-1)
        T = np.stack([np.sin(th), np.zeros_like(s), np.cos(th)], axis=-1)
        N = np.stack([np.cos(th), np.zeros_like(s), -np.sin(th)], axis=-1)
        return c, T, N

    B = np.array([0.0, 1.0, 0.0])
    ang = 2.0 * np.pi * np.arange(nv) / nv
    ca, sa = np.cos(ang), np.sin(ang)
    s = np.linspace(-length / 2, length / 2, nu)
    c, T, N = arc(s)
    r, dr = rfun(s), drfun(s)
    sq = np.sqrt(np.clip(1.0 - dr * dr, 0.0, None))
    ring = ca[None, :, None] * N[:, None, :] + sa[None, :, None] * B[None, None, :]
    body = c[:, None, :] + r[:, None, None] * (-dr[:, None, None] * T[:, None, :] + sq[:, None, None] * ring)

    def cap(end, sign):
        dr_e = float(drfun(np.array([end]))[0])
        psi_max = float(np.arccos(np.clip(-dr_e if sign > 0 else dr_e, -1.0, 1.0)))
        r_e = float(rfun(np.array([end]))[0])
        ce, Te, Ne = arc(np.array([end]))
        psi = np.linspace(0.0, psi_max, ncap + 1)[:-1]  # pole ... up to (not incl.) the seam row
        ringe = ca[:, None] * Ne[0][None] + sa[:, None] * B[None]
        d = np.cos(psi)[:, None, None] * (sign * Te[0])[None, None] + np.sin(psi)[:, None, None] * ringe[None]
        return ce[0][None, None] + r_e * d

    return np.concatenate([cap(-length / 2, -1.0), body, cap(length / 2, 1.0)[::-1]], axis=0)


def _smoothstep5(x):
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def _bumpy_mesh(radius: float, amplitude: float, frequency: float, aspect: float, subdivisions: int) -> Mesh:
    from .shapes import icosphere

    ico = icosphere(1.0, subdivisions)
    U = ico.vertices
    bump = np.sin(frequency * U[:, 0]) * np.sin(frequency * U[:, 1]) * np.sin(frequency * U[:, 2])
    rr = radius * (1.0 + amplitude * bump / max(np.abs(bump).max(), 1e-300))
    V = U * rr[:, None] * np.array([1.0, 1.0, aspect])
    return Mesh(V, ico.faces, name="bumpy")


_DEFAULTS = {
    "sphere": dict(radius=0.05),
    "capsule": dict(radius=0.02, length=0.1),
    "bent_capsule": dict(radius=0.02, length=0.15, curvature=8.0),
    "banana": dict(length=0.18, radius=0.018, tip_radius=0.006, curvature=6.0),
    "pear": dict(height=0.1, radius=0.035, neck_radius=0.016),
    "torus": dict(major_radius=0.05, minor_radius=0.02),
    "bowl": dict(radius=0.08, depth=0.04),
    "plate": dict(radius=0.12, flat_radius=0.07, rim_height=0.02),
    "cup": dict(radius=0.04, height=0.09, fillet=0.008),
    "hemisphere": dict(radius=0.06),
    "gaussian_dimple": dict(size=0.1, depth=0.015, sigma=0.012),
    "bumpy": dict(radius=0.045, amplitude=0.08, frequency=6.0, aspect=1.8),
}
#: Names accepted by :func:`shape_mesh` and :func:`virtual_scan`.
SCAN_SHAPES = tuple(_DEFAULTS)


def shape_mesh(name: str, *, resolution: int = 96, **params) -> Mesh:
    """A fine triangle mesh of the procedural shape ``name`` (one of :data:`SCAN_SHAPES`) with the
    parameters of the matching :mod:`heatfields.geometry.shapes` function (defaults the same;
    ``bumpy`` is only here: radius ``r(u) = radius (1 + amplitude b(u) / max|b|)``, ``b(u) =
    sin(f u_x) sin(f u_y) sin(f u_z)`` on the unit sphere, then z scaled by ``aspect``).

    ``resolution`` vertices around each circumference (rows along the profile scale with it);
    the chordal error is about ``r pi^2 / (2 resolution^2)`` (0.01 mm for r = 2 cm at 96).
    Open shapes (bowl, plate, cup, hemisphere, dimple) give open meshes; concave ones stay concave.
    """
    if name not in _DEFAULTS:
        raise InputError(f"unknown shape {name!r}; choose one of {', '.join(SCAN_SHAPES)} or pass a Mesh")
    unknown = set(params) - set(_DEFAULTS[name])
    if unknown:
        raise InputError(f"shape {name!r} takes {sorted(_DEFAULTS[name])}, got unknown {sorted(unknown)}")
    p = {**_DEFAULTS[name], **{k: float(v) for k, v in params.items()}}
    for key, val in p.items():
        check_positive(val, key) if key != "curvature" else check_nonnegative(val, key)
    nv = check_int(resolution, "resolution", minimum=8)
    if name == "sphere":
        from .shapes import icosphere

        sub = int(np.clip(np.ceil(np.log2(max(nv / 5.0, 1.0))), 1, 6))
        m = icosphere(p["radius"], sub)
        return Mesh(m.vertices, m.faces, name="sphere")
    if name == "bumpy":
        sub = int(np.clip(np.ceil(np.log2(max(nv / 5.0, 1.0))), 2, 6))
        return _bumpy_mesh(p["radius"], p["amplitude"], p["frequency"], p["aspect"], sub)
    if name in ("capsule", "bent_capsule", "banana"):
        if name == "banana":
            L, R, rt, kap = p["length"], p["radius"], p["tip_radius"], p["curvature"]
            if rt > R or R * kap >= 1.0 or (R - rt) * np.pi / L >= 1.0:
                raise InputError("banana parameters self-intersect (see heatfields.geometry.shapes.banana)")

            def rf(s):
                return rt + (R - rt) * np.cos(np.pi * np.asarray(s) / L)

            def drf(s):
                return -(R - rt) * np.pi / L * np.sin(np.pi * np.asarray(s) / L)
        else:
            L, R = p["length"], p["radius"]
            kap = p.get("curvature", 0.0)
            if R * kap >= 1.0:
                raise InputError(f"radius * curvature must be < 1, got {R * kap:.3g}")

            def rf(s):
                return np.full(np.shape(s), R)

            def drf(s):
                return np.zeros(np.shape(s))

        nu = max(8, int(round(L / (2 * np.pi * R / nv))))
        rows = _canal_rows(L, kap, rf, drf, nu, nv, ncap=max(4, nv // 4))
        return _rows_mesh(rows, name)
    if name == "pear":
        H, Rb, Rt = p["height"], p["radius"], p["neck_radius"]
        t = np.linspace(0.0, np.pi, max(16, nv))
        zeta = -np.cos(t)
        sig = 1.0 / (1.0 + np.exp(-(zeta - 0.15) / 0.25))
        return _rows_mesh(_revolution_rows(t, np.sin(t) * (Rb + (Rt - Rb) * sig), 0.5 * H * zeta, nv), name)
    if name == "torus":
        Rr, a = p["major_radius"], p["minor_radius"]
        if a >= Rr:
            raise InputError(f"minor_radius ({a}) must be smaller than major_radius ({Rr})")
        t = 2 * np.pi * np.arange(nv) / nv
        return _rows_mesh(_revolution_rows(t, Rr + a * np.cos(t), a * np.sin(t), nv), name, periodic_u=True)
    if name == "bowl":
        a, d = p["radius"], p["depth"]
        if d > a:
            raise InputError(f"depth ({d}) must not exceed radius ({a})")
        Rs = (a * a + d * d) / (2.0 * d)
        tmax = float(np.arcsin(min(a / Rs, 1.0))) if d < Rs else np.pi / 2
        t = np.linspace(0.0, tmax, max(8, int(nv * tmax / np.pi)))
        return _rows_mesh(_revolution_rows(t, Rs * np.sin(t), Rs * (1.0 - np.cos(t)), nv), name)
    if name == "plate":
        R, a, H = p["radius"], p["flat_radius"], p["rim_height"]
        if a >= R:
            raise InputError(f"flat_radius ({a}) must be smaller than radius ({R})")
        t = np.concatenate([np.linspace(0.0, a, max(4, nv // 8), endpoint=False), np.linspace(a, R, max(8, nv // 3))])
        return _rows_mesh(_revolution_rows(t, t, H * _smoothstep5((t - a) / (R - a)), nv), name)
    if name == "cup":
        R, H, f = p["radius"], p["height"], p["fillet"]
        if f >= min(R, H):
            raise InputError(f"fillet ({f}) must be smaller than radius ({R}) and height ({H})")
        l1, l2 = R - f, 0.5 * np.pi * f
        dl = 2 * np.pi * R / nv
        s = np.unique(np.concatenate([np.linspace(0, l1, max(2, int(l1 / dl) + 1)),
                                      np.linspace(l1, l1 + l2, max(8, int(4 * l2 / dl) + 1)),
                                      np.linspace(l1 + l2, l1 + l2 + H - f, max(2, int((H - f) / dl) + 1))]))
        al = np.clip((s - l1) / f, 0.0, np.pi / 2)
        r = np.where(s < l1, s, np.where(s < l1 + l2, R - f + f * np.sin(al), R))
        z = np.where(s < l1, 0.0, np.where(s < l1 + l2, f - f * np.cos(al), f + (s - l1 - l2)))
        return _rows_mesh(_revolution_rows(s, r, z, nv), name)
    if name == "hemisphere":
        R = p["radius"]
        t = np.linspace(0.0, np.pi / 2, max(8, nv // 4))
        return _rows_mesh(_revolution_rows(t, R * np.cos(t), R * np.sin(t), nv), name)
    # gaussian_dimple: height field on the square
    S, D, sg = p["size"], p["depth"], p["sigma"]
    g = np.linspace(-S / 2, S / 2, max(16, nv))
    X, Y = np.meshgrid(g, g, indexing="ij")
    Z = -D * np.exp(-(X * X + Y * Y) / (2.0 * sg * sg))
    return _rows_mesh(np.stack([X, Y, Z], axis=-1), name, periodic_v=False)


def as_mesh(geometry) -> Mesh:
    """A :class:`Mesh` for ``geometry``: a Mesh as is; a shape name through :func:`shape_mesh`;
    a :class:`~heatfields.geometry.shapes.ShapeCloud` through its ``params`` (checked: its
    points must lie on the mesh, so moved or deformed shape clouds are refused)."""
    if isinstance(geometry, Mesh):
        return geometry
    if isinstance(geometry, str):
        return shape_mesh(geometry)
    params = getattr(geometry, "params", None)
    if isinstance(geometry, PointCloud) and params and params.get("shape") in _DEFAULTS:
        name = params["shape"]
        mesh = shape_mesh(name, **{k: v for k, v in params.items() if k in _DEFAULTS[name]})
        P = geometry.points[:: max(1, geometry.n_points // 500)]
        _, dist, _ = mesh.closest_point(P)
        if float(dist.max()) > 1e-3 * mesh.bbox_diagonal:
            raise GeometryError(
                f"this {name} cloud does not lie on the {name} mesh of its parameters (max distance "
                f"{dist.max():.3g} m): it was moved or deformed. Build a Mesh of it and scan that"
            )
        return mesh
    if isinstance(geometry, PointCloud):
        raise InputError(
            "a plain PointCloud has no surface to ray-cast against; pass a Mesh, a shape name "
            f"({', '.join(SCAN_SHAPES)}) or a procedural ShapeCloud"
        )
    raise InputError(f"cannot scan a {type(geometry).__name__}: pass a Mesh, a shape name or a ShapeCloud")


# ====================================================================== one-call scans
_VIEWS = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


def _view_vector(view, mesh: Mesh) -> np.ndarray:
    if isinstance(view, str):
        if view in _VIEWS:
            return np.array(_VIEWS[view], dtype=np.float64)
        if view in ("side", "oblique"):
            # across the longest axis of the object (elongated shapes show their length)
            V = mesh.vertices - mesh.vertices.mean(axis=0)
            _, _, Wt = np.linalg.svd(V, full_matrices=False)
            side = Wt[1] if view == "side" else Wt[1] + 0.6 * Wt[2]
            if side @ np.array([1.0, 1.0, 1.0]) < 0:  # deterministic sign
                side = -side
            return side / np.linalg.norm(side)
        raise InputError(f"view must be a direction (3,) or one of {sorted(_VIEWS) + ['side', 'oblique']}, got {view!r}")
    v = as_finite_array(view, "view", shape=(3,))
    n = float(np.linalg.norm(v))
    if n == 0:
        raise InputError("view must be a non-zero direction (from the object towards the camera)")
    return v / n


def virtual_scan(shape, *, view="oblique", n_points: int = 8000, noise: float = 0.0007, rng=None,
                 distance: float | None = None, max_incidence_deg: float = 78.0, fov_deg: float = 45.0,
                 k: int = 16, return_scan: bool = False, **shape_params):
    """A single-view depth-camera scan of about ``n_points`` points: open, partial (only the
    side facing the camera, no back faces, grazing parts dropped), with range noise.

    Args:
        shape: a name of :data:`SCAN_SHAPES` (e.g. "banana", "bent_capsule", "bowl", "cup",
            "bumpy"; ``shape_params`` go to :func:`shape_mesh`) or a :class:`Mesh`.
        view: direction ``(3,)`` from the object's centre towards the camera, "+x", "-x", ...,
            "side" (across the object's longest axis) or "oblique" (default: side, tilted
            along the third principal axis).
        n_points: target number of points; the image size is chosen to give about this many
            (within about 10 %).
        noise: range-noise sigma [m] along the rays (default 0.7 mm).
        rng: seed or Generator for the noise.
        distance: camera distance from the object's centre [m] (default: the object fills
            about 70 % of the field of view).
        max_incidence_deg, fov_deg: see :class:`DepthCamera`.
        return_scan: return the full :class:`DepthScan` instead of only the cloud.

    Returns:
        a :class:`~heatfields.PointCloud` with ``viewpoint`` at the camera (or a
        :class:`DepthScan` with ``return_scan=True``).
    """
    mesh = shape if isinstance(shape, Mesh) else shape_mesh(shape, **shape_params)
    if isinstance(shape, Mesh) and shape_params:
        raise InputError(f"shape parameters {sorted(shape_params)} only apply to a shape name, not a Mesh")
    n_target = check_int(n_points, "n_points", minimum=k + 1)
    fov = check_positive(fov_deg, "fov_deg")
    c = 0.5 * (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0))
    rad = float(np.linalg.norm(mesh.vertices - c, axis=1).max())
    v = _view_vector(view, mesh)
    dist = rad / np.sin(np.deg2rad(0.7 * fov) / 2) if distance is None else check_positive(distance, "distance")
    eye = c + dist * v
    up = np.array([0.0, 0.0, 1.0]) if abs(v[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    T = look_at(eye, c, up)
    # size the image: a coarse render gives the fraction of pixels that see the object
    w0 = 96
    cam0 = DepthCamera(w0, w0, fov_deg=fov, max_incidence_deg=max_incidence_deg)
    z0, f0 = cam0.render(mesh, T)
    frac = max(float(np.mean(f0 >= 0)), 1.0 / (w0 * w0))
    w = int(np.clip(np.ceil(np.sqrt(n_target / frac)), 16, 4096))
    for _ in range(2):  # the grazing drop-out removes a shape-dependent share: correct for it
        cam = DepthCamera(w, w, fov_deg=fov, max_incidence_deg=max_incidence_deg, noise=noise)
        z, f = cam.render(mesh, T)
        n_est = cam._count_returns(mesh, T, z, f)
        if abs(n_est - n_target) <= 0.05 * n_target or n_est == 0:
            break
        w = int(np.clip(np.round(w * np.sqrt(n_target / n_est)), 16, 4096))
    sc = cam.capture(mesh, T, rng=rng, k=k, name=f"{mesh.name} scan")
    return sc if return_scan else sc.cloud
