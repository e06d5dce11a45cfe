"""The one message for operator builders that moved out of the geometry classes."""

from __future__ import annotations

from ..errors import RenamedArgumentError


def laplacian_moved(self, *args, **kwargs):
    """Moved: operators are built by :func:`heatfields.laplacian` (``heatfields.operators``),
    which caches them in ``operator_cache``; geometry never imports operators."""
    name = type(self).__name__
    raise RenamedArgumentError(
        f"{name}.laplacian() moved to heatfields.laplacian({name.lower()}, ...) "
        "(heatfields.operators.laplacian); it takes the same options and caches on this object"
    )
