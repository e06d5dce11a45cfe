"""Input validation at the public boundary (never ``assert``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import InputError

__all__ = [
    "as_points",
    "as_finite_array",
    "as_index_array",
    "as_rng",
    "raise_first",
    "check_positive",
    "check_nonnegative",
    "check_int",
]


def as_finite_array(x: Any, name: str, *, shape: tuple | None = None, dtype=np.float64) -> np.ndarray:
    """Convert ``x`` to a float array, checking finiteness and (optionally) its shape.

    ``shape`` entries may be ``None`` for "any size"; a leading ``...`` is not supported,
    check batch shapes at the call site.
    """
    if x is None:
        raise InputError(f"{name} must be numeric, got {type(x).__name__} ({x!r:.40})")
    try:
        arr = np.asarray(x, dtype=dtype)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(f"{name} must be numeric, got {type(x).__name__}: {exc}") from None
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
            want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
            raise InputError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise InputError(f"{name} contains {bad} NaN or infinite value(s); remove or repair them first")
    return arr


def as_points(x: Any, name: str = "points", *, min_points: int = 1) -> np.ndarray:
    """Return ``x`` as a C-contiguous finite ``(N, 3)`` float64 array with N >= min_points.

    A single point of shape ``(3,)`` is promoted to ``(1, 3)``.
    """
    arr = as_finite_array(x, name)
    if arr.ndim == 1 and arr.shape[0] == 3:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3) in metres, got {arr.shape}")
    if arr.shape[0] < min_points:
        raise InputError(f"{name} needs at least {min_points} point(s), got {arr.shape[0]}")
    return np.ascontiguousarray(arr)


def as_index_array(idx: Any, n: int, name: str = "indices") -> np.ndarray:
    """Return ``idx`` as a 1-D int64 array, each entry in ``[0, n)`` (negatives refused)."""
    arr = np.atleast_1d(np.asarray(idx))
    if arr.size == 0:
        raise InputError(f"{name} is empty; give at least one index")
    if arr.dtype.kind == "b":
        if arr.shape != (n,):
            raise InputError(f"boolean {name} must have length {n}, got {arr.shape}")
        return np.flatnonzero(arr)
    if arr.dtype.kind not in "iu":
        if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
            arr = arr.astype(np.int64)
        else:
            raise InputError(f"{name} must be integers, got dtype {arr.dtype}")
    arr = arr.astype(np.int64).ravel()
    bad = (arr < 0) | (arr >= n)
    if np.any(bad):
        raise InputError(
            f"{name} out of range: {arr[bad][:5].tolist()} not in [0, {n}) (the geometry has {n} points)"
        )
    return arr


def check_positive(value: Any, name: str) -> float:
    """Return ``value`` as a float, requiring it finite and > 0."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a positive number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise InputError(f"{name} must be finite and > 0, got {value!r}")
    return v


def check_nonnegative(value: Any, name: str) -> float:
    """Return ``value`` as a float, requiring it finite and >= 0."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a non-negative number, got {value!r}") from None
    if not np.isfinite(v) or v < 0:
        raise InputError(f"{name} must be finite and >= 0, got {value!r}")
    return v


def check_int(value: Any, name: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """Return ``value`` as an int within ``[minimum, maximum]`` (integral floats accepted)."""
    if isinstance(value, bool):
        raise InputError(f"{name} must be an integer, got {value!r}")
    try:
        v = int(value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name} must be an integer, got {value!r}") from None
    if v != value:
        raise InputError(f"{name} must be an integer, got {value!r}")
    if minimum is not None and v < minimum:
        raise InputError(f"{name} must be >= {minimum}, got {v}")
    if maximum is not None and v > maximum:
        raise InputError(f"{name} must be <= {maximum}, got {v}")
    return v


def as_rng(rng: Any = None) -> np.random.Generator:
    """Return a ``numpy.random.Generator`` from a Generator, an int seed, or ``None``.

    ``None`` gives a fresh unseeded generator; pass a seed for reproducible numbers.
    """
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise InputError(f"rng must be a numpy.random.Generator, an int seed or None, got {type(rng).__name__}")


def raise_first(mask: Any, make_error) -> None:
    """If the bool ``mask`` has a True entry, raise ``make_error(i, count)``: ``i`` the first
    True index, ``count`` the number of True entries (the one pattern of "N bad items, e.g. #i")."""
    m = np.asarray(mask, dtype=bool).ravel()
    if m.any():
        raise make_error(int(np.flatnonzero(m)[0]), int(m.sum()))
