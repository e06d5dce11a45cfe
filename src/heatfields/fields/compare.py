"""Workspace comparisons on a planar grid slice (Table B.1, Fig. B.2 and B.5): orientation
diffusion (ours: Markley mean of the walks' frames) against orthonormalised vector diffusion
(SVD and Gram-Schmidt with z fixed, from the same walks) and the nearest-frame baseline."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import as_finite_array, check_positive
from ..errors import InputError
from .alternatives import vector_diffusion_frames
from .smoothness import grid_deviation_map, grid_slice, grid_smoothness

__all__ = ["SliceComparison", "compare_on_slice"]


@dataclass
class SliceComparison:
    """Frames of several methods on one grid slice and their Table B.1 statistics.

    Attributes:
        points: ``(H, W, 3)`` grid points [m].
        mask: ``(H, W)`` bool, points outside every object (inside points are skipped).
        plane: ``(e1, e2)`` the slice's in-plane axes (angles are measured in this plane).
        frames: method name -> ``(H, W, 3, 3)`` frames (identity where masked).
        stats: method name -> :class:`SmoothnessStats`.
        maps: method name -> ``(H, W)`` per-point neighbour deviation [deg].
    """

    points: np.ndarray
    mask: np.ndarray
    plane: tuple
    frames: dict
    stats: dict
    maps: dict

    def table(self) -> dict:
        return {k: v.as_dict() for k, v in self.stats.items()}

    def ratio(self, method: str, reference: str = "orientation diffusion") -> float:
        """Mean neighbour angle of ``method`` over that of ``reference``."""
        return float(self.stats[method].mean / self.stats[reference].mean)


def compare_on_slice(
    field,
    center,
    u_axis,
    v_axis,
    extent,
    n: int = 32,
    *,
    n_walks: int = 256,
    rng=0,
    methods=("orientation diffusion", "vector diffusion (SVD)", "vector diffusion (Z-fixed)", "nearest frame"),
    min_distance: float | None = None,
) -> SliceComparison:
    """Evaluate ``methods`` on the grid :func:`grid_slice` ``(center, u_axis, v_axis, extent, n)``.

    ``field`` is an :class:`OrientationField` or :class:`FieldScene`. Grid points inside an
    object or closer than ``min_distance`` [m] (default: the WoS epsilon of the first
    boundary) to a surface are masked. The WoS-based methods use the same walks (same
    ``rng`` seed), so their differences come from the averaging alone.
    """
    from .scene import FieldScene
    from .surface import OrientationField

    if isinstance(field, OrientationField):
        scene = field.scene
    elif isinstance(field, FieldScene):
        scene = field
    else:
        raise InputError(f"field must be an OrientationField or FieldScene, got {type(field).__name__}")
    G = grid_slice(center, u_axis, v_axis, extent, n)
    H, W = G.shape[:2]
    X = G.reshape(-1, 3)
    sd, _ = scene.signed_distance(X)
    dmin = float(scene.wos.epsilon.min()) if min_distance is None else check_positive(min_distance, "min_distance")
    mask = (sd > dmin).reshape(H, W)
    if mask.sum() < 2:
        raise InputError("the slice has fewer than two grid points outside the objects; move or enlarge it")
    Xv = X[mask.ravel()]
    seed = int(np.random.default_rng(rng).integers(0, 2**31 - 1))
    out_frames = {}
    need_cols = any(m.startswith("vector diffusion") for m in methods)
    cols = scene.column_means(Xv, n_walks=n_walks, rng=seed) if need_cols else None
    for m in methods:
        if m == "orientation diffusion":
            Fv = scene.query(Xv, n_walks=n_walks, rng=seed).frames
        elif m == "vector diffusion (SVD)":
            Fv = vector_diffusion_frames(cols, "svd")
        elif m == "vector diffusion (Z-fixed)":
            Fv = vector_diffusion_frames(cols, "gram_schmidt_z")
        elif m == "nearest frame":
            Fv = _nearest(scene, Xv)
        else:
            raise InputError(
                f"unknown method {m!r}; choose from 'orientation diffusion', 'vector diffusion (SVD)', "
                "'vector diffusion (Z-fixed)', 'nearest frame'"
            )
        F = np.tile(np.eye(3), (H * W, 1, 1))
        F[mask.ravel()] = Fv
        out_frames[m] = F.reshape(H, W, 3, 3)
    u = as_finite_array(u_axis, "u_axis", shape=(3,))
    v = as_finite_array(v_axis, "v_axis", shape=(3,))
    e1 = u / np.linalg.norm(u)
    e2 = v - (v @ e1) * e1
    e2 = e2 / np.linalg.norm(e2)
    plane = (e1, e2)
    stats = {m: grid_smoothness(F, mask, plane=plane) for m, F in out_frames.items()}
    maps = {m: grid_deviation_map(F, mask, plane=plane) for m, F in out_frames.items()}
    return SliceComparison(points=G, mask=mask, plane=plane, frames=out_frames, stats=stats, maps=maps)


def _nearest(scene, X) -> np.ndarray:
    """Nearest-frame baseline over a scene: the frame of the nearest surface point of any field."""
    best = np.full(X.shape[0], np.inf)
    F = np.tile(np.eye(3), (X.shape[0], 1, 1))
    for f in scene.fields:
        d, i = f.cloud.nearest(X)
        closer = d < best
        F[closer] = f.surface_frames[i[closer]]
        best = np.minimum(best, d)
    return F
