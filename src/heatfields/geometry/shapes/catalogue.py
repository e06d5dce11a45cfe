"""The shape catalogue: spheres, tori, capsules, fruit, kitchenware, dimple plates and T-shapes."""

from __future__ import annotations

import numpy as np

from ..._validation import as_finite_array, as_rng, check_int, check_nonnegative, check_positive
from ...errors import InputError
from .cloud import ShapeCloud
from .sampling import _GOLDEN, _Arc, _canal_ends, _canal_patches, _Patch, _revolution, _sample_shape
from .targets import _make_target

__all__ = ["sphere", "torus", "capsule", "bent_capsule", "banana", "pear", "bowl", "plate", "cup", "hemisphere", "gaussian_dimple", "t_shape"]


def _finish(
    P,
    N,
    *,
    shape: str,
    params: dict,
    landmarks: dict,
    target,
    rng,
    closed: bool,
    flip_normals: bool = False,
    view=(0.0, 0.0, 1.0),
    center=None,
    **kwargs,
) -> ShapeCloud:
    if flip_normals:
        N = -N
    if center is not None:
        c = as_finite_array(center, "center", shape=(3,))
        P = P + c
        landmarks = {k: np.asarray(v, dtype=np.float64) + c for k, v in landmarks.items()}
    w = _make_target(target, P, N, rng, closed=closed, view=view)
    params = dict(params, shape=shape, closed=closed, flip_normals=bool(flip_normals))
    kwargs.setdefault("name", shape)
    return ShapeCloud(P, normals=N, target=w, landmarks=landmarks, params=params, **kwargs)


_TARGET_DOC = """target: None, "x" (binary X band seen from +z, one side only on closed shapes), "blobs"
            (three Gaussian blobs at far-apart points), a callable ``f(points, normals) -> (N,)``
            or an ``(N,)`` array; weights in [0, 1], stored in ``.target`` and the red channel."""


def sphere(n: int = 2000, radius: float = 0.05, *, center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Sphere of ``radius`` [m] sampled by the spherical Fibonacci lattice
    (``z_i = 1 - (2i + 1)/n``, azimuth ``i * 2 pi / phi^2``), which is area-uniform and evenly
    spaced; with ``rng`` the lattice is randomly rotated and jittered within its strata.

    Landmarks: ``center``, ``ends`` (the poles along z). Normals ``(p - c) / radius``.
    """
    n = check_int(n, "n", minimum=2)
    R = check_positive(radius, "radius")
    i = np.arange(n, dtype=np.float64)
    g = None if rng is None else as_rng(rng)
    off = 0.0 if g is None else (g.random(n) - 0.5) * 0.5
    z = 1.0 - (2.0 * (i + 0.5 + off)) / n
    phi = i * 2.0 * np.pi * _GOLDEN**2 + (0.0 if g is None else 2.0 * np.pi * g.random())
    rho = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    U = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    if g is not None:
        from scipy.spatial.transform import Rotation

        U = Rotation.random(random_state=g).apply(U)
    lm = {"center": np.zeros((1, 3)), "ends": np.array([[0.0, 0.0, -R], [0.0, 0.0, R]])}
    return _finish(R * U, U, shape="sphere", params={"radius": R}, landmarks=lm, target=target, rng=rng,
                   closed=True, center=center, **kwargs)


def torus(n: int = 2000, major_radius: float = 0.05, minor_radius: float = 0.02, *, center=None, rng=None,
          target=None, **kwargs) -> ShapeCloud:
    """Torus about the z axis: tube of radius ``minor_radius`` around a circle of radius
    ``major_radius`` [m]. Normals point away from the tube's centre circle."""
    Rr = check_positive(major_radius, "major_radius")
    a = check_positive(minor_radius, "minor_radius")
    if a >= Rr:
        raise InputError(f"minor_radius ({a}) must be smaller than major_radius ({Rr}) for a ring torus")

    def prof(t):
        return Rr + a * np.cos(t), a * np.sin(t), -a * np.sin(t), a * np.cos(t)

    P, N = _sample_shape([_revolution(0.0, 2 * np.pi, prof)], n, rng)
    lm = {"center": np.zeros((1, 3))}
    return _finish(P, N, shape="torus", params={"major_radius": Rr, "minor_radius": a}, landmarks=lm,
                   target=target, rng=rng, closed=True, center=center, **kwargs)


def _elongated(name, n, length, kappa, rfun, drfun, params, center, rng, target, kwargs):
    arc = _Arc(length, kappa)
    P, N = _sample_shape(_canal_patches(arc, rfun, drfun), n, rng)
    s = np.linspace(-length / 2, length / 2, 65)
    lm = {"ends": _canal_ends(arc, rfun), "centerline": arc(s)[0], "center": arc(np.zeros(1))[0]}
    return _finish(P, N, shape=name, params=params, landmarks=lm, target=target, rng=rng, closed=True,
                   view=(1.0, 0.0, 0.0) if kappa == 0 else (0.0, 1.0, 0.0), center=center, **kwargs)


def capsule(n: int = 2000, radius: float = 0.02, length: float = 0.1, *, center=None, rng=None, target=None,
            **kwargs) -> ShapeCloud:
    """Capsule along z: the points at distance ``radius`` [m] from the segment
    ``[(0, 0, -length/2), (0, 0, length/2)]`` (``length`` is the segment length, the total
    length is ``length + 2 radius``). Landmarks: ``ends`` (the two tips), ``centerline``."""
    r = check_positive(radius, "radius")
    L = check_positive(length, "length")
    return _elongated("capsule", n, L, 0.0, lambda s: np.full(np.shape(s), r), lambda s: np.zeros(np.shape(s)),
                      {"radius": r, "length": L}, center, rng, target, kwargs)


def bent_capsule(n: int = 2000, radius: float = 0.02, length: float = 0.15, curvature: float = 8.0, *,
                 center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Capsule whose axis is a circular arc of arclength ``length`` [m] and ``curvature``
    [1/m] (bending toward +x in the x-z plane; 0 gives :func:`capsule`), the bent-capsule
    peeling benchmark of Fig. B.4. Requires ``radius * curvature < 1``."""
    r = check_positive(radius, "radius")
    L = check_positive(length, "length")
    k = check_nonnegative(curvature, "curvature")
    if r * k >= 1.0:
        raise InputError(f"radius * curvature must be < 1 (the tube would self-intersect), got {r * k:.3g}")
    return _elongated("bent_capsule", n, L, k, lambda s: np.full(np.shape(s), r), lambda s: np.zeros(np.shape(s)),
                      {"radius": r, "length": L, "curvature": k}, center, rng, target, kwargs)


def banana(n: int = 3000, length: float = 0.18, radius: float = 0.018, tip_radius: float = 0.006,
           curvature: float = 6.0, *, center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Banana-like canal surface: centreline an arc of arclength ``length`` [m] and
    ``curvature`` [1/m]; radius ``r(s) = r_tip + (radius - r_tip) cos(pi s / length)``, so the
    ends are narrow (spherical caps). ``ends[0]`` is the stem end, ``ends[1]`` the tip."""
    L = check_positive(length, "length")
    R = check_positive(radius, "radius")
    rt = check_positive(tip_radius, "tip_radius")
    k = check_nonnegative(curvature, "curvature")
    if rt > R:
        raise InputError(f"tip_radius ({rt}) must not exceed radius ({R})")
    if R * k >= 1.0 or (R - rt) * np.pi / L >= 1.0:
        raise InputError("the banana self-intersects: need radius * curvature < 1 and (radius - tip_radius) pi / length < 1")

    def rf(s):
        return rt + (R - rt) * np.cos(np.pi * np.asarray(s) / L)

    def drf(s):
        return -(R - rt) * np.pi / L * np.sin(np.pi * np.asarray(s) / L)

    return _elongated("banana", n, L, k, rf, drf,
                      {"length": L, "radius": R, "tip_radius": rt, "curvature": k}, center, rng, target, kwargs)


def pear(n: int = 3000, height: float = 0.1, radius: float = 0.035, neck_radius: float = 0.016, *, center=None,
         rng=None, target=None, **kwargs) -> ShapeCloud:
    """Pear-like surface of revolution about z, ``height`` [m] tall: with ``zeta = -cos t``
    (``t in [0, pi]``), ``z = height/2 * zeta`` and ``r = sin t * g(zeta)`` where ``g`` blends
    from ``radius`` (bottom bulb) to ``neck_radius`` (top) with a logistic step at
    ``zeta = 0.15`` (width 0.25). ``ends[0]`` is the bottom (blossom end), ``ends[1]`` the stem."""
    H = check_positive(height, "height")
    Rb = check_positive(radius, "radius")
    Rt = check_positive(neck_radius, "neck_radius")
    z0, w = 0.15, 0.25

    def g(zeta):
        sig = 1.0 / (1.0 + np.exp(-(zeta - z0) / w))
        return Rb + (Rt - Rb) * sig, (Rt - Rb) * sig * (1.0 - sig) / w

    def prof(t):
        zeta = -np.cos(t)
        gv, dg = g(zeta)
        r = np.sin(t) * gv
        dr = np.cos(t) * gv + np.sin(t) ** 2 * dg
        return r, 0.5 * H * zeta, dr, 0.5 * H * np.sin(t)

    P, N = _sample_shape([_revolution(0.0, np.pi, prof)], n, rng)
    lm = {"ends": np.array([[0.0, 0.0, -H / 2], [0.0, 0.0, H / 2]]), "center": np.zeros((1, 3)),
          "centerline": np.stack([np.zeros(65), np.zeros(65), np.linspace(-H / 2, H / 2, 65)], axis=1)}
    return _finish(P, N, shape="pear", params={"height": H, "radius": Rb, "neck_radius": Rt}, landmarks=lm,
                   target=target, rng=rng, closed=True, view=(1.0, 0.0, 0.0), center=center, **kwargs)


def bowl(n: int = 2000, radius: float = 0.08, depth: float = 0.04, *, flip_normals: bool = False, center=None,
         rng=None, target=None, **kwargs) -> ShapeCloud:
    """Open bowl: the spherical cap of rim ``radius`` and ``depth`` [m] (``depth <= radius``),
    bottom at the origin, opening toward +z. The sphere has radius ``Rs = (radius^2 + depth^2)
    / (2 depth)`` and centre ``landmarks["center"] = (0, 0, Rs)``; outward normals
    ``(p - c) / Rs`` point to the convex (under) side."""
    a = check_positive(radius, "radius")
    d = check_positive(depth, "depth")
    if d > a:
        raise InputError(f"depth ({d}) must not exceed radius ({a}); the cap would close beyond a hemisphere")
    Rs = (a * a + d * d) / (2.0 * d)
    tmax = float(np.arcsin(min(a / Rs, 1.0))) if d < Rs else np.pi / 2

    def prof(t):
        return Rs * np.sin(t), Rs * (1.0 - np.cos(t)), Rs * np.cos(t), Rs * np.sin(t)

    P, N = _sample_shape([_revolution(0.0, tmax, prof)], n, rng)
    lm = {"center": np.array([[0.0, 0.0, Rs]]), "bottom": np.zeros((1, 3))}
    return _finish(P, N, shape="bowl", params={"radius": a, "depth": d, "sphere_radius": Rs}, landmarks=lm,
                   target=target, rng=rng, closed=False, flip_normals=flip_normals, center=center, **kwargs)


def _smoothstep5(x):
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x), 30.0 * x * x * (1.0 - x) ** 2


def plate(n: int = 3000, radius: float = 0.12, flat_radius: float = 0.07, rim_height: float = 0.02, *,
          flip_normals: bool = False, center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Open dinner plate: a flat disc of ``flat_radius`` [m] at z = 0 rising smoothly (quintic
    smoothstep, C^2) to ``rim_height`` at ``radius``. Outward normals point down (the underside)."""
    R = check_positive(radius, "radius")
    a = check_positive(flat_radius, "flat_radius")
    H = check_positive(rim_height, "rim_height")
    if a >= R:
        raise InputError(f"flat_radius ({a}) must be smaller than radius ({R})")

    def prof(t):
        s, ds = _smoothstep5((t - a) / (R - a))
        return t, H * s, np.ones_like(t), H * ds / (R - a)

    P, N = _sample_shape([_revolution(0.0, R, prof)], n, rng)
    lm = {"center": np.zeros((1, 3))}
    return _finish(P, N, shape="plate", params={"radius": R, "flat_radius": a, "rim_height": H}, landmarks=lm,
                   target=target, rng=rng, closed=False, flip_normals=flip_normals, center=center, **kwargs)


def cup(n: int = 3000, radius: float = 0.04, height: float = 0.09, fillet: float = 0.008, *,
        flip_normals: bool = False, center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Open cup: flat bottom disc at z = 0, a quarter-circle ``fillet`` [m], and a cylindrical
    wall of ``radius`` up to ``height`` (open top). Outward normals point away from the inside."""
    R = check_positive(radius, "radius")
    H = check_positive(height, "height")
    f = check_positive(fillet, "fillet")
    if f >= min(R, H):
        raise InputError(f"fillet ({f}) must be smaller than radius ({R}) and height ({H})")
    l1, l2 = R - f, 0.5 * np.pi * f
    total = l1 + l2 + (H - f)

    def prof(s):
        s = np.asarray(s, dtype=np.float64)
        al = np.clip((s - l1) / f, 0.0, np.pi / 2)
        r = np.where(s < l1, s, np.where(s < l1 + l2, R - f + f * np.sin(al), R))
        z = np.where(s < l1, 0.0, np.where(s < l1 + l2, f - f * np.cos(al), f + (s - l1 - l2)))
        dr = np.where(s < l1, 1.0, np.where(s < l1 + l2, np.cos(al), 0.0))
        dz = np.where(s < l1, 0.0, np.where(s < l1 + l2, np.sin(al), 1.0))
        return r, z, dr, dz

    P, N = _sample_shape([_revolution(0.0, total, prof)], n, rng)
    lm = {"center": np.array([[0.0, 0.0, H / 2]]), "bottom": np.zeros((1, 3))}
    return _finish(P, N, shape="cup", params={"radius": R, "height": H, "fillet": f}, landmarks=lm,
                   target=target, rng=rng, closed=False, flip_normals=flip_normals, center=center, **kwargs)


def hemisphere(n: int = 3000, radius: float = 0.06, *, flip_normals: bool = False, center=None, rng=None,
               target=None, **kwargs) -> ShapeCloud:
    """Hemisphere phantom (Sec. 4.4.2): the open dome ``|p| = radius``, ``z >= 0`` [m] (no base),
    breast-like. Landmarks: ``center`` (origin), ``apex``. See :func:`phantom_stiffness`."""
    R = check_positive(radius, "radius")

    def prof(t):
        return R * np.cos(t), R * np.sin(t), -R * np.sin(t), R * np.cos(t)

    P, N = _sample_shape([_revolution(0.0, np.pi / 2, prof)], n, rng)
    lm = {"center": np.zeros((1, 3)), "apex": np.array([[0.0, 0.0, R]])}
    return _finish(P, N, shape="hemisphere", params={"radius": R}, landmarks=lm, target=target, rng=rng,
                   closed=False, flip_normals=flip_normals, center=center, **kwargs)


def gaussian_dimple(n: int = 3000, size: float = 0.1, depth: float = 0.015, sigma: float = 0.012, *,
                    flip_normals: bool = False, center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """Gaussian-dimple phantom (Sec. 4.4.1-4.4.2): the square plate ``|x|, |y| <= size/2`` [m]
    with a dent ``z = -depth exp(-(x^2 + y^2) / (2 sigma^2))``. The default normals point to
    the underside, ``(z_x, z_y, -1) / |.|`` (the dent bulges that way, so this is "outward" by
    the centroid rule); pass ``flip_normals=True`` for the top side a probe touches.
    Landmarks: ``center`` (bottom of the dent)."""
    S = check_positive(size, "size")
    D = check_positive(depth, "depth")
    sg = check_positive(sigma, "sigma")

    def fn(u, v):
        x = (u - 0.5) * S
        y = (v - 0.5) * S
        e = np.exp(-(x * x + y * y) / (2.0 * sg * sg))
        z = -D * e
        zx, zy = D * e * x / sg**2, D * e * y / sg**2
        Nn = np.stack([zx, zy, -np.ones_like(x)], axis=1)
        return np.stack([x, y, z], axis=1), Nn / np.linalg.norm(Nn, axis=1, keepdims=True)

    P, N = _sample_shape([_Patch(fn)], n, rng)
    lm = {"center": np.array([[0.0, 0.0, -D]])}
    return _finish(P, N, shape="gaussian_dimple", params={"size": S, "depth": D, "sigma": sg}, landmarks=lm,
                   target=target, rng=rng, closed=False, flip_normals=flip_normals, center=center, **kwargs)


def _segment_distance(P, a, b):
    ab = b - a
    t = np.clip((P - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(P - (a + t[:, None] * ab), axis=1)


def t_shape(n: int = 3000, radius: float = 0.015, bar_length: float = 0.12, stem_length: float = 0.1, *,
            center=None, rng=None, target=None, **kwargs) -> ShapeCloud:
    """T-shaped solid (Fig. B.7): the surface of the union of a horizontal capsule (axis
    ``[(-bar/2, 0, 0), (bar/2, 0, 0)]``) and a vertical one (axis ``[(0, 0, -stem), (0, 0, 0)]``),
    both of ``radius`` [m]; the crease where they meet is the concave region. Landmarks:
    ``tips`` ``(3, 3)`` (left, right, bottom), ``ends`` (left and right bar tips)."""
    r = check_positive(radius, "radius")
    Lb = check_positive(bar_length, "bar_length")
    Ls = check_positive(stem_length, "stem_length")
    if Lb <= 2 * r or Ls <= r:
        raise InputError("bar_length must exceed 2 radius and stem_length must exceed radius")

    a_bar, b_bar = np.array([-Lb / 2, 0, 0.0]), np.array([Lb / 2, 0, 0.0])
    a_stem, b_stem = np.array([0.0, 0, -Ls]), np.array([0.0, 0, 0.0])

    def capsule_patches(a, b):
        L = float(np.linalg.norm(b - a))
        z = (b - a) / L
        x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        Rm = np.stack([x, y, z], axis=1)
        mid = 0.5 * (a + b)
        base = _canal_patches(_Arc(L, 0.0), lambda s: np.full(np.shape(s), r), lambda s: np.zeros(np.shape(s)))

        def wrap(p):
            def fn(u, v):
                P, N = p.fn(u, v)
                return P @ Rm.T + mid, N @ Rm.T

            return _Patch(fn)

        return [wrap(p) for p in base]

    patches = capsule_patches(a_bar, b_bar) + capsule_patches(a_stem, b_stem)

    def reject(P):
        # strictly inside the other capsule (a point on one capsule's surface inside the other)
        inside_bar = _segment_distance(P, a_bar, b_bar) < r * (1 - 1e-9)
        inside_stem = _segment_distance(P, a_stem, b_stem) < r * (1 - 1e-9)
        return inside_bar | inside_stem

    P, N = _sample_shape(patches, n, rng, reject=reject)
    tips = np.array([[-Lb / 2 - r, 0, 0], [Lb / 2 + r, 0, 0], [0, 0, -Ls - r]])
    lm = {"tips": tips, "ends": tips[:2], "center": np.zeros((1, 3))}
    return _finish(P, N, shape="t_shape", params={"radius": r, "bar_length": Lb, "stem_length": Ls}, landmarks=lm,
                   target=target, rng=rng, closed=True, view=(0.0, 1.0, 0.0), center=center, **kwargs)


for _f in (torus, capsule, bent_capsule, banana, pear, bowl, plate, cup, hemisphere, gaussian_dimple, t_shape, sphere):
    _f.__doc__ = (_f.__doc__ or "") + f"""

    Args:
        n: number of points.
        center: optional ``(3,)`` translation [m] of the whole shape.
        rng: ``numpy.random.Generator`` or seed for the jitter; None gives a deterministic lattice.
        {_TARGET_DOC}
        **kwargs: forwarded to :class:`ShapeCloud` / ``PointCloud`` (``k``, ``name``).
    """
