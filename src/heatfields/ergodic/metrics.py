"""Ergodic metrics on weight vectors with masses (grids, point clouds, meshes alike).

Coverage convention (stated once, used by every method in heatfields): a target and a
coverage are given as non-negative values per sample (grid cell, cloud point) together with
the sample masses ``m`` (cell volumes, Voronoi areas; default all ones). Both are turned into
**probability masses**::

    p_i = q_i m_i / sum_j q_j m_j,        c_i = cov_i m_i / sum_j cov_j m_j

so the raw accumulation scale of a coverage (footprint peak, number of steps, number of agents)
never changes the metric. Only the *normalised* coverage is compared with the target; the raw
coverage is what the HEDAC source term ``q exp(-c)`` (Eq. 2.27) uses.

Normalised ergodicity (thesis Eq. 3.14)::

    eps = || max(p - c, 0) ||_2 / sum_i p_i          (sum_i p_i = 1 here)

It lies in ``[0, ||p||_2]`` and is 0 exactly when ``c = p``: with both summing to one,
``c >= p`` everywhere forces equality. An empty coverage gives ``eps = ||p||_2``.

Fourier ergodic metric (Mathew & Mezic, the SMC objective)::

    E = sum_k Lambda_k (c_k - phi_k)^2,     Lambda_k = (1 + |k|^2)^(-(d + 1) / 2)

with ``k`` the integer multi-index of the cosine basis (:mod:`heatfields.ergodic.smc`).
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array
from ..errors import InputError

__all__ = ["probability_masses", "normalized_ergodicity", "sobolev_weights", "fourier_ergodic_metric"]


def probability_masses(values, mass=None, *, name: str = "values", allow_zero: bool = False) -> np.ndarray:
    """Probability masses ``values * mass / sum(values * mass)`` of a non-negative weight vector.

    Args:
        values: ``(N,)`` (or any shape, flattened) non-negative finite weights (density or mass
            per sample, unnormalised).
        mass: ``(N,)`` positive sample masses (cell volume, point area) or a scalar; default 1.
        name: argument name used in error messages.
        allow_zero: return zeros instead of raising when all weights are zero (an empty coverage).

    Returns:
        ``(N,)`` float64 array summing to 1 (or all zeros).
    """
    v = as_finite_array(values, name).ravel()
    if np.any(v < 0):
        raise InputError(
            f"{name} must be non-negative, got {int(np.count_nonzero(v < 0))} negative value(s) "
            f"(min {v.min():.3g}); a density or coverage has no negative mass"
        )
    if mass is not None:
        m = as_finite_array(mass, "mass")
        if m.ndim == 0:
            m = np.full(v.shape, float(m))
        m = m.ravel()
        if m.shape != v.shape:
            raise InputError(f"mass must have {v.shape[0]} entries like {name}, got {m.shape[0]}")
        if np.any(m <= 0):
            raise InputError("mass must be positive everywhere (cell volumes / point areas)")
        v = v * m
    total = v.sum()
    if total <= 0:
        if allow_zero:
            return np.zeros_like(v)
        raise InputError(f"{name} has zero total mass; give at least one positive weight")
    return v / total


def normalized_ergodicity(target, coverage, mass=None) -> float:
    """Normalised ergodicity ``||max(p - c, 0)||_2 / sum(p)`` of Eq. 3.14 (lower is better).

    Args:
        target: ``(N,)`` non-negative target weights ``q`` per sample (need not be normalised).
        coverage: ``(N,)`` non-negative coverage per sample (raw accumulated footprints are
            fine: both are normalised to probability masses first, see the module docstring).
        mass: ``(N,)`` sample masses or a scalar (cell volume); default 1.
    """
    p = probability_masses(target, mass, name="target")
    c = probability_masses(coverage, mass, name="coverage", allow_zero=True)
    if c.shape != p.shape:
        raise InputError(f"target and coverage must have the same size, got {p.shape[0]} and {c.shape[0]}")
    return float(np.linalg.norm(np.maximum(p - c, 0.0)) / p.sum())


def sobolev_weights(k, dim: int | None = None) -> np.ndarray:
    """Sobolev weights ``(1 + |k|^2)^(-(d + 1) / 2)`` for integer multi-indices ``k`` ``(K, d)``.

    ``dim`` defaults to ``k.shape[1]``. (Note ``|k|^2``, not ``|k|``: the squared norm.)
    """
    kk = as_finite_array(k, "k")
    if kk.ndim != 2:
        raise InputError(f"k must have shape (K, d), got {kk.shape}")
    d = kk.shape[1] if dim is None else int(dim)
    return (1.0 + np.sum(kk**2, axis=1)) ** (-(d + 1) / 2.0)


def fourier_ergodic_metric(coverage_coeffs, target_coeffs, weights) -> float:
    """``sum_k Lambda_k (c_k - phi_k)^2`` for coefficient vectors ``(K,)`` and weights ``(K,)``."""
    c = as_finite_array(coverage_coeffs, "coverage_coeffs").ravel()
    phi = as_finite_array(target_coeffs, "target_coeffs").ravel()
    w = as_finite_array(weights, "weights").ravel()
    if not (c.shape == phi.shape == w.shape):
        raise InputError(f"coefficient and weight vectors must match, got {c.shape}, {phi.shape}, {w.shape}")
    return float(np.sum(w * (c - phi) ** 2))
