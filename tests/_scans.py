"""Virtual single-view scans of procedural shapes for the surface-control tests.

A stand-in for a depth camera: keep the points of a densely sampled shape that face a pinhole
camera at ``eye`` (incidence below ``max_incidence``) and are not occluded (a depth test in the
image plane), then add depth noise along the viewing ray. What is left is an open patch of
the shape with the artefacts of a real single-view scan: an open boundary (silhouette and
grazing cut-off), density falling off toward grazing incidence, and noisy depth.
"""

from __future__ import annotations

import numpy as np

from heatfields.geometry import PointCloud, shapes


def _camera_frame(eye: np.ndarray, look_at: np.ndarray) -> np.ndarray:
    z = look_at - eye
    z /= np.linalg.norm(z)
    a = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)  # columns: image x, image y, optical axis


def single_view_scan(points, normals, eye, *, two_sided: bool = False, max_incidence_deg: float = 80.0,
                     noise: float = 0.0007, rng=0) -> tuple[np.ndarray, np.ndarray]:
    """Points of ``(N, 3)`` ``points`` seen from ``eye`` (3,) [m], with depth noise.

    A point is kept when it faces the camera, ``n . (eye - p) / |eye - p| > cos(max_incidence)``
    (``|n . ...|`` for ``two_sided`` open sheets such as a cup, seen from either side), and no
    other surface lies in front of it: its depth is at most the nearest depth within the 3x3
    image pixels around it (pixels of about one sample spacing) plus a tolerance of one spacing
    plus the depth change of its own surface across that window (large at grazing incidence).
    Noise ``N(0, noise^2)`` [m] is added along the viewing ray. Returns ``(scan, kept)`` with
    ``kept`` the indices of the kept points.
    """
    P = np.asarray(points, dtype=float)
    Nrm = np.asarray(normals, dtype=float)
    eye = np.asarray(eye, dtype=float)
    rng = np.random.default_rng(rng)
    R = _camera_frame(eye, P.mean(axis=0))
    d = P - eye
    depth = d @ R[:, 2]
    ray = d / np.linalg.norm(d, axis=1, keepdims=True)
    cosi = -(Nrm * ray).sum(axis=1)
    if two_sided:
        cosi = np.abs(cosi)
    facing = cosi > np.cos(np.radians(max_incidence_deg))
    spacing = _median_spacing(P)
    f = float(np.median(depth))
    uv = (d @ R[:, :2]) / depth[:, None] * f  # image coordinates at the median depth [m]
    pix = np.floor((uv - uv.min(axis=0)) / spacing).astype(np.int64) + 1
    W, H = pix.max(axis=0) + 2
    zbuf = np.full((W, H), np.inf)
    np.minimum.at(zbuf, (pix[facing, 0], pix[facing, 1]), depth[facing])
    near = zbuf.copy()
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            near[1:-1, 1:-1] = np.minimum(near[1:-1, 1:-1], zbuf[1 + dx: W - 1 + dx, 1 + dy: H - 1 + dy])
    tan_i = np.sqrt(np.clip(1.0 - cosi**2, 0.0, None)) / np.maximum(cosi, 1e-3)
    tol = spacing * (1.0 + 1.5 * tan_i)
    visible = facing & (depth <= near[pix[:, 0], pix[:, 1]] + tol)
    kept = np.flatnonzero(visible)
    scan = P[kept] + ray[kept] * rng.normal(0.0, noise, (kept.size, 1))
    return scan, kept


def _median_spacing(P: np.ndarray) -> float:
    """Median nearest-neighbour distance [m] (on a subsample)."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(P).query(P[:: max(1, len(P) // 2000)], k=2)
    return float(np.median(d[:, 1]))


def bumpy_sphere(n: int, radius: float = 0.05, amplitude: float = 0.004, waves: int = 5, rng=0):
    """Sphere with radial bumps ``r = R (1 + a sin(k x) sin(k y) sin(k z))``; ``(points, normals)``
    with the normals of the implicit surface (exact)."""
    base = shapes.sphere(n, radius=1.0, rng=rng)
    U = np.asarray(base.points)
    k = waves * np.pi
    a = amplitude / radius
    s = np.sin(k * U)
    c = np.cos(k * U)
    b = s[:, 0] * s[:, 1] * s[:, 2]
    P = radius * (1.0 + a * b)[:, None] * U
    # F(p) = |p| - R (1 + a b(p / |p|)); its gradient is the normal
    db = k * np.stack([c[:, 0] * s[:, 1] * s[:, 2], s[:, 0] * c[:, 1] * s[:, 2], s[:, 0] * s[:, 1] * c[:, 2]], axis=1)
    db_t = db - (db * U).sum(axis=1, keepdims=True) * U  # tangential part (the chain rule of p / |p|)
    r = np.linalg.norm(P, axis=1, keepdims=True)
    G = U - radius * a * db_t / r
    return P, G / np.linalg.norm(G, axis=1, keepdims=True)


def x_band_target(scan: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """The "X" of the real scans, projected from the camera onto the scan (binary)."""
    view = eye - scan.mean(axis=0)
    return shapes.x_target(scan, view=view / np.linalg.norm(view))


_DENSE = {"banana": 14000, "cup": 10000, "bowl": 6000, "pear": 14000, "bumpy": 22000}  # ~5-6k points seen


def scan_case(name: str, scale: float = 1.0, noise: float = 0.0007, rng=0):
    """One named test scan: ``(PointCloud, target (N,), eye (3,))``.

    ``banana`` (elongated), ``cup`` (concave, open rim, seen from above at an angle: inner wall,
    bottom and part of the outer wall), ``bowl`` (concave), ``bumpy`` (a bumpy sphere) and
    ``pear``; about ``scale`` x 5-6k points. The target is the projected X on the piece of the
    scan (connected component) that holds most of it: a single view often falls apart into
    pieces (the cup: inner and outer wall), and the agent cannot leave its piece."""
    n_dense = int(round(scale * _DENSE[name]))
    two_sided = False
    if name == "banana":
        s = shapes.banana(n_dense, rng=rng)
        eye = np.array([0.05, 0.35, 0.12])
    elif name == "cup":
        s = shapes.cup(n_dense, rng=rng)
        eye = np.array([0.18, 0.05, 0.3])
        two_sided = True
    elif name == "bowl":
        s = shapes.bowl(n_dense, rng=rng)
        eye = np.array([0.12, -0.08, 0.35])
        two_sided = True
    elif name == "pear":
        s = shapes.pear(n_dense, rng=rng)
        eye = np.array([0.3, 0.1, 0.05])
    elif name == "bumpy":
        P, N = bumpy_sphere(n_dense, rng=rng)
        eye = np.array([0.1, 0.3, 0.15])
    else:
        raise ValueError(name)
    if name != "bumpy":
        P, N = np.asarray(s.points), np.asarray(s.normals)
    scan, _ = single_view_scan(P, N, eye, two_sided=two_sided, noise=noise, rng=rng)
    cloud = PointCloud(scan)
    q = x_band_target(np.asarray(cloud.points), eye)
    n, lab = cloud.components
    q[lab != np.argmax(np.bincount(lab, weights=q, minlength=n))] = 0.0
    return cloud, q, eye
