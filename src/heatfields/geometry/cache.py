"""The hook through which :mod:`heatfields.operators` serves the geometry classes.

Geometry sits below operators in the layer order, so :class:`~heatfields.PointCloud`,
:class:`~heatfields.geometry.Mesh` and :class:`~heatfields.geometry.Grid` never import them.
Operators are built by :mod:`heatfields.operators` (``laplacian(geom)``,
``surface_gradient_operator(cloud)``) and stored in the geometry's per-object
``operator_cache`` dict; the convenience methods (``cloud.laplacian()``,
``cloud.gradient_operator``) look the builder up here by name. The operators package
registers its builders when it is imported; if it has not been imported yet, :func:`operator`
imports it by name first (a run-time plug-in lookup, not a static dependency).
"""

from __future__ import annotations

import importlib
from typing import Callable

from ..errors import HeatfieldsError

__all__ = ["register_operator", "operator"]

_BUILDERS: dict[str, Callable] = {}


def register_operator(name: str, builder: Callable) -> None:
    """Register ``builder(geom, **kwargs)`` under ``name`` (called by :mod:`heatfields.operators`)."""
    _BUILDERS[name] = builder


def operator(name: str) -> Callable:
    """The builder registered under ``name`` (``"laplacian"``, ``"surface_gradient"``)."""
    fn = _BUILDERS.get(name)
    if fn is None:
        importlib.import_module("heatfields.operators")  # registers its builders on import
        fn = _BUILDERS.get(name)
    if fn is None:
        raise HeatfieldsError(f"no operator builder is registered under {name!r}; known: {sorted(_BUILDERS)}")
    return fn
