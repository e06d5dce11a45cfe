"""Coverage targets from colour: the real scans mark the target q in red (red = 255, else black)."""

from __future__ import annotations

import os

import numpy as np

from ...errors import InputError
from ..mesh import Mesh
from ..pointcloud import PointCloud
from ._common import GeometryData, _colors_to_float
from .api import load_data

__all__ = ["target_weights", "target_mask"]


def _colors_of(source) -> np.ndarray:
    if isinstance(source, (str, os.PathLike)):
        source = load_data(source)
    if isinstance(source, GeometryData):
        c = source.colors_float()
    elif isinstance(source, (PointCloud, Mesh)):
        c = source.colors
    else:
        c = _colors_to_float(np.asarray(source))
    if c is None:
        raise InputError("the geometry has no colours, so it carries no red target channel")
    c = np.asarray(c, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] < 3:
        raise InputError(f"colours must have shape (N, 3), got {c.shape}")
    return c


def target_weights(source, *, exclusive: bool = False) -> np.ndarray:
    """Target weights ``(N,)`` in [0, 1] from the red channel (the real scans mark the coverage
    target q with red = 255, everything else black).

    Args:
        source: a ``PointCloud`` / ``Mesh`` with colours, a :class:`GeometryData`, a file path,
            or an ``(N, 3)`` colour array (uint8 0-255 or float 0-1).
        exclusive: use "redness" ``clip(r - max(g, b), 0, 1)`` instead of ``r`` (so white or
            grey points are not targets, for scans with real colours).
    """
    c = _colors_of(source)
    if exclusive:
        return np.clip(c[:, 0] - np.maximum(c[:, 1], c[:, 2]), 0.0, 1.0)
    return np.clip(c[:, 0], 0.0, 1.0)


def target_mask(source, *, threshold: float = 0.5, exclusive: bool = False) -> np.ndarray:
    """Boolean target mask ``(N,)``: :func:`target_weights` ``> threshold``."""
    return target_weights(source, exclusive=exclusive) > float(threshold)
