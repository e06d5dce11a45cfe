"""Signed distance and progress that stay meaningful past the open boundary of a partial scan
(issue 9, Ch. 6 contact on real scans).

A single-view scan is an open surface: beyond its rim there is no surface, and the signed
distance of :meth:`~heatfields.fields.FieldScene.signed_distance` used to take its sign from
the nearest sample's normal there. Past the rim the query offset ``v = x - p`` is nearly
tangent at the rim sample ``p``, so ``s = v . n`` is close to zero and its sign flips with
every small move (measured on ``bun270_X.ply``: a sign change every few steps), while the
geodesic progress of the nearest sample freezes (the nearest sample stays the same rim
point). This module gives

* the **outward rim direction** ``b_i`` of each boundary sample: the unit tangent vector
  pointing away from its neighbours, ``b_i = -P_t(mean_j (p_j - p_i)) / |.|`` with ``P_t`` the
  projection on the tangent plane; samples with a boundary sample among their ``k`` nearest
  take that one's direction (the boundary mask of a noisy scan has gaps along the rim); zero
  for the other samples;
* the **open signed distance**: with ``s = v . n`` and lateral offset ``l = |v - s n|``,
  ``d = sign(s) sqrt(s^2 + max(l - h, 0)^2)`` as before, except past the rim -- the nearest
  sample is a rim sample, ``v . b > h / 2`` (the sampled surface reaches about half a
  spacing beyond its last samples) and ``v . b > |s|`` (the query is more beside the rim than
  above or below it) -- where it is the *unsigned* distance ``sqrt(s^2 + max(l - h, 0)^2)``:
  the query is beside the scanned surface, not behind it, and the value grows with the
  distance from the rim whichever side of the tangent plane it is on. Below the rim (``s <
  -v . b``) the sign of ``s`` is kept: a tool dipping under the edge is pushed back up. The
  sign changes only on the cone ``v . b = -s`` below the rim, where ``|d|`` is the distance
  to the rim, so it is small where a contact controller works;
* the **extrapolated progress** ``p(x) = clip(p_i + g_i . P_t v, 0, 1)`` with ``g_i`` the
  tangent gradient of the progress at the nearest sample, so the progress keeps changing when
  the tool moves on past the rim (it used to freeze at the rim sample's value) and is smooth
  over the surface (piecewise constant before).
"""

from __future__ import annotations

import numpy as np

__all__ = ["rim_directions", "open_signed_distance", "extrapolated_progress", "progress_gradient"]


def rim_directions(cloud) -> np.ndarray:
    """``(N, 3)`` outward unit tangent at the boundary samples of ``cloud`` (``cloud.boundary``)
    and their neighbours, zero rows elsewhere (module docstring)."""
    P, Nrm = cloud.points, cloud.normals
    out = np.zeros_like(P)
    bi = np.flatnonzero(cloud.boundary)
    if bi.size == 0:
        return out
    idx = cloud.knn[1][bi, 1:]
    d = P[idx] - P[bi, None, :]
    m = d.mean(axis=1)
    n = Nrm[bi]
    m = m - np.einsum("ij,ij->i", m, n)[:, None] * n
    ln = np.linalg.norm(m, axis=1)
    ok = ln > 1e-12
    out[bi[ok]] = -m[ok] / ln[ok, None]
    # the boundary mask of a noisy scan has gaps along the rim: samples next to a boundary
    # sample take its direction, so a rim sample missed by the mask still counts
    idx = cloud.knn[1]
    isb = cloud.boundary[idx]
    near = ~cloud.boundary & isb.any(axis=1)
    first = np.argmax(isb[near], axis=1)
    out[near] = out[idx[near, first]]
    return out


def open_signed_distance(v: np.ndarray, normals: np.ndarray, rim: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance ``(Q,)`` [m] of queries with offsets ``v`` ``(Q, 3)`` from their nearest
    samples (normals ``(Q, 3)``, outward rim directions ``rim`` ``(Q, 3)``, zero for interior
    samples; spacing ``h`` [m]) and the ``(Q,)`` mask of queries past the rim (module docstring)."""
    s = np.einsum("ij,ij->i", v, normals)
    lat = np.sqrt(np.maximum(np.einsum("ij,ij->i", v, v) - s * s, 0.0))
    mag = np.sqrt(s * s + np.maximum(lat - h, 0.0) ** 2)
    out = np.einsum("ij,ij->i", v, rim)
    past = (out > 0.5 * h) & (out > np.abs(s))
    return np.where(past, mag, np.sign(s) * mag), past


def progress_gradient(field) -> np.ndarray:
    """``(N, 3)`` tangent gradient of ``field.progress`` [1/m] at the samples (least-squares
    surface gradient of :mod:`heatfields.operators.gradient`)."""
    return field.cloud.gradient_operator.apply(np.asarray(field.progress, dtype=np.float64))


def extrapolated_progress(progress: np.ndarray, grad: np.ndarray, v: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``clip(p_i + g_i . (v - (v . n_i) n_i), 0, 1)`` for ``(Q,)`` sample progress, ``(Q, 3)``
    gradients, offsets and normals (module docstring)."""
    vt = v - np.einsum("ij,ij->i", v, normals)[:, None] * normals
    return np.clip(progress + np.einsum("ij,ij->i", grad, vt), 0.0, 1.0)
