r"""Exact treatment of the unbounded exterior: return probability and harmonic measure of the
exterior of a ball.

Let the whole scene lie inside the ball ``B(c, a)`` and let a walker be at ``x`` with
``rho = |x - c| > a``. Outside the ball there is no boundary, so what happens next is the path
of a Brownian motion from ``x`` in the exterior of ``B``:

* It ever reaches the sphere ``|y - c| = a`` with probability ``a / rho``: the function
  ``P(x) = a / |x - c|`` is harmonic outside the ball, equals 1 on the sphere and vanishes at
  infinity, so it is that hitting probability. With probability ``1 - a / rho`` the walker
  *escapes* to infinity: it then contributes the value at infinity (0 for the usual exterior
  problems) to a scalar or vector estimate and is left out of normalised (rotation) averages.
* Where it first reaches the sphere is distributed by the exterior Poisson kernel

  .. math:: H(x, y) = \frac{\rho^2 - a^2}{4 \pi a \, |x - y|^3}, \qquad |y - c| = a,

  (a density w.r.t. surface area whose total mass is ``a / rho``; it is the Kelvin transform
  of the interior Poisson kernel seen from the inverse point ``c + a^2 (x - c) / rho^2``).
  Conditioned on returning, the density is ``H * rho / a``. With ``t = cos`` of the angle
  between ``y - c`` and ``x - c`` and ``D(t) = sqrt(rho^2 + a^2 - 2 a rho t) = |x - y|`` it is
  rotationally symmetric about ``x - c`` and

  .. math:: p(t) = \frac{\rho (\rho^2 - a^2)}{2 D(t)^3}, \qquad
            F(t) = \int_{-1}^{t} p = \frac{\rho^2 - a^2}{2 a}
                   \left(\frac{1}{D(t)} - \frac{1}{\rho + a}\right),

  using ``d/dt D^{-1} = a rho D^{-3}``; ``F(-1) = 0`` and ``F(1) = 1``. Inverting
  ``F(t) = U`` for a uniform ``U``:

  .. math:: \frac{1}{D} = \frac{2 a U}{\rho^2 - a^2} + \frac{1}{\rho + a}, \qquad
            t = \frac{\rho^2 + a^2 - D^2}{2 a \rho},

  and the azimuth about ``x - c`` is uniform. This is an exact sampler (no rejection).
  Moments for the tests: for every Legendre polynomial ``E[P_l(t) | return] = (a / rho)^l``
  (the exterior harmonic ``P_l(cos) / r^{l+1}`` is reproduced by the measure), in particular
  ``E[t | return] = a / rho``.

A re-entering walker is placed at radius ``a (1 - 1e-12)`` rather than exactly ``a`` so that
floating-point rounding cannot make it look outside again (that would cost an extra jump and
make the compiled and numpy walkers consume different random numbers); the change of the
hitting distribution is of relative size 1e-12.

The walk then continues from the sphere with ordinary sphere steps, so escaping costs one jump
instead of the hundreds of sphere steps a finite "escape radius" needs (measured: ~300 steps
for an escape radius of 10x the object size).
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, as_points, as_rng, check_positive
from ..errors import InputError

__all__ = ["sample_exterior_return", "exterior_return_cos_cdf"]

_SHRINK = 1.0 - 1e-12


def onb_np(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal ``(e1, e2)`` ``(M, 3)`` completing unit vectors ``z`` (M, 3) (Duff et al.)."""
    z0, z1, z2 = z[:, 0], z[:, 1], z[:, 2]
    sgn = np.where(z2 >= 0.0, 1.0, -1.0)
    a = -1.0 / (sgn + z2)
    b = z0 * z1 * a
    e1 = np.stack([1.0 + sgn * z0 * z0 * a, sgn * b, -sgn * z0], axis=1)
    e2 = np.stack([b, sgn + z1 * z1 * a, -z1], axis=1)
    return e1, e2


def reentry_cos_np(rho: np.ndarray, radius: float, u: np.ndarray) -> np.ndarray:
    """Inverse CDF of ``t = cos(theta)``; same arithmetic as the compiled kernel."""
    inv_d = 2.0 * radius * u / (rho * rho - radius * radius) + 1.0 / (rho + radius)
    D = 1.0 / inv_d
    t = (rho * rho + radius * radius - D * D) / (2.0 * radius * rho)
    return np.clip(t, -1.0, 1.0)


def reentry_points_np(r: np.ndarray, rho: np.ndarray, center: np.ndarray, radius: float, u_t: np.ndarray,
                      u_phi: np.ndarray, shrink: float = _SHRINK) -> np.ndarray:
    """Re-entry points ``(M, 3)`` for walkers at ``center + r`` (r (M, 3), rho = |r|) from
    the uniforms ``u_t`` (polar) and ``u_phi`` (azimuth); mirrors the compiled kernel."""
    t = reentry_cos_np(rho, radius, u_t)
    phi = 2.0 * np.pi * u_phi
    z = r / rho[:, None]
    e1, e2 = onb_np(z)
    sn = np.sqrt(np.maximum(0.0, 1.0 - t * t))
    cp = np.cos(phi)
    sp = np.sin(phi)
    rr = radius * shrink
    out = np.empty_like(r)
    for d in range(3):
        out[:, d] = center[d] + rr * (t * z[:, d] + sn * (cp * e1[:, d] + sp * e2[:, d]))
    return out


def exterior_return_cos_cdf(t, rho, radius) -> np.ndarray:
    """CDF ``F(t)`` of ``cos(theta)`` of the return point (conditioned on returning), for a
    walker at distance ``rho`` [m] from the centre of a ball of ``radius`` [m] (module doc)."""
    rho = check_positive(rho, "rho")
    radius = check_positive(radius, "radius")
    if rho <= radius:
        raise InputError(f"rho must exceed the ball radius ({radius:g} m), got {rho:g}")
    t = np.clip(np.asarray(t, dtype=np.float64), -1.0, 1.0)
    D = np.sqrt(rho * rho + radius * radius - 2.0 * radius * rho * t)
    return (rho * rho - radius * radius) / (2.0 * radius) * (1.0 / D - 1.0 / (rho + radius))


def sample_exterior_return(x, center, radius: float, rng=None) -> tuple[np.ndarray, np.ndarray]:
    """Sample what Brownian motion from ``x`` outside the ball ``B(center, radius)`` does next.

    Args:
        x: ``(M, 3)`` start points [m], each with ``|x - center| > radius``.
        center: ``(3,)`` ball centre [m].
        radius: ball radius ``a`` [m].
        rng: ``numpy.random.Generator`` or seed.

    Returns:
        ``(returned (M,) bool, points (M, 3))``: ``returned`` is True with probability
        ``a / |x - center|``; ``points`` are the first hitting points of the sphere for the
        returned walkers, drawn exactly from the exterior harmonic measure (module doc), and
        NaN for the escaped ones. Returned points lie at radius ``a (1 - 1e-12)``.
    """
    X = as_points(x, "x")
    c = as_finite_array(center, "center", shape=(3,))
    a = check_positive(radius, "radius")
    gen = as_rng(rng)
    r = X - c
    rho = np.sqrt(r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1] + r[:, 2] * r[:, 2])
    if np.any(rho <= a):
        raise InputError(
            f"{int(np.count_nonzero(rho <= a))} start point(s) are not outside the ball (radius {a:g} m); "
            "the exterior return is defined only for |x - center| > radius"
        )
    u = gen.random((X.shape[0], 3))
    returned = u[:, 0] * rho < a
    pts = np.full_like(X, np.nan)
    if np.any(returned):
        pts[returned] = reentry_points_np(r[returned], rho[returned], c, a, u[returned, 1], u[returned, 2])
    return returned, pts
