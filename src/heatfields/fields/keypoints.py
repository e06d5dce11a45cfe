"""Keypoints of an orientation field: user-given, automatic ends (App. B.1.1), boundary sets.

A :class:`Keypoints` object is the initial condition of the surface diffusion (Eq. 6.2 with
heatfields' sign): ``u0 = -1`` on the *start* set, ``+1`` on the *goal* set (or any signed
weights), ``0`` elsewhere. The gradient of the diffused field then points from start
towards goal, and becomes the local x-axis.

Positions are snapped to the nearest surface point; a position farther from the surface
than a tolerance, coincident start and goal points, and start / goal sets on different
disconnected pieces of the cloud are refused with a :class:`~heatfields.errors.HeatfieldsError`
that says what was received.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .._validation import as_finite_array, raise_first
from ..errors import GeometryError, InputError
from ..operators import laplacian

__all__ = [
    "Keypoints",
    "resolve_keypoints",
    "auto_keypoints",
    "AutoKeypoints",
    "boundary_keypoints",
    "elongation",
    "snap_to_surface",
    "BOUNDARY_NEIGHBORS",
]


@dataclass(frozen=True, eq=False)
class Keypoints:
    """Signed point sources on a surface: the initial condition ``u0`` of Eq. 6.2.

    Attributes:
        indices: ``(K,)`` int64 surface point indices (unique).
        values: ``(K,)`` float initial values; negative = start side (x points away),
            positive = goal side (x points towards). ``(start, goal)`` pairs use -1 / +1.
        kind: "pair" (start, goal), "boundary" (the open boundary as the start set),
            "auto" (two-stage automatic ends, App. B.1.1) or "weighted".
    """

    indices: np.ndarray
    values: np.ndarray
    kind: str = "weighted"

    def __post_init__(self):
        idx = np.asarray(self.indices, dtype=np.int64).ravel()
        val = np.asarray(self.values, dtype=np.float64).ravel()
        if idx.shape != val.shape:
            raise InputError(f"keypoint indices {idx.shape} and values {val.shape} must have the same length")
        if idx.size == 0:
            raise InputError("no keypoints given: an orientation field needs at least one start or goal point")
        if not np.all(np.isfinite(val)):
            raise InputError("keypoint values must be finite")
        if np.any(val == 0):
            raise InputError("keypoint values must be non-zero (negative = start side, positive = goal side)")
        uniq, counts = np.unique(idx, return_counts=True)
        if np.any(counts > 1):
            dup = uniq[counts > 1][:5].tolist()
            raise InputError(
                f"keypoints coincide: surface point(s) {dup} are given more than once (e.g. start and goal snap "
                "to the same point); move them apart or use distinct indices"
            )
        idx.setflags(write=False)
        val.setflags(write=False)
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "values", val)

    @classmethod
    def pair(cls, start, goal) -> Keypoints:
        """Start set (-1) and goal set (+1) given as index arrays."""
        s = np.atleast_1d(np.asarray(start, dtype=np.int64)).ravel()
        g = np.atleast_1d(np.asarray(goal, dtype=np.int64)).ravel()
        common = np.intersect1d(s, g)
        if common.size:
            raise InputError(
                f"start and goal keypoints coincide at surface point(s) {common[:5].tolist()}; "
                "a field needs distinct start and goal points"
            )
        return cls(np.concatenate([s, g]), np.concatenate([-np.ones(s.size), np.ones(g.size)]), kind="pair")

    @property
    def start(self) -> np.ndarray:
        """``(S,)`` indices with negative value."""
        return self.indices[self.values < 0]

    @property
    def goal(self) -> np.ndarray:
        """``(G,)`` indices with positive value."""
        return self.indices[self.values > 0]

    def initial_condition(self, n: int) -> np.ndarray:
        """``(n,)`` initial field ``u0`` (Eq. 6.2)."""
        u0 = np.zeros(n)
        u0[self.indices] = self.values
        return u0

    def __len__(self) -> int:
        return int(self.indices.size)

    def __repr__(self) -> str:
        return f"Keypoints(kind={self.kind!r}, start={self.start.size} point(s), goal={self.goal.size} point(s))"


def snap_to_surface(points: np.ndarray, tree, spec, n: int, *, tolerance: float, name: str,
                    rows=None) -> np.ndarray:
    """Indices of the surface points given by ``spec``: an int, an int array, a ``(3,)``
    position or an ``(m, 3)`` array of positions [m] (snapped to the nearest point).

    Positions farther than ``tolerance`` [m] from every surface point raise :class:`InputError`.
    ``rows``: for a cloud loaded from a file, its ``rows_to_indices`` (integers are then file
    rows, translated through the map of dropped / merged rows).
    """
    arr = np.asarray(spec)
    if arr.dtype == object:
        raise InputError(f"{name} must be an index, an index array or positions (m, 3), got {spec!r:.80}")
    if rows is not None and arr.dtype.kind in "iu":
        return np.asarray(rows(arr, name), dtype=np.int64).ravel()
    if arr.dtype.kind in "iu" or (arr.dtype.kind == "b"):
        from .._validation import as_index_array

        try:
            return as_index_array(arr, n, name)
        except InputError as exc:
            if arr.shape[-1:] == (3,):
                raise InputError(f"{exc}. Integers are read as point indices; give a position as floats, e.g. "
                                 f"{np.asarray(arr, dtype=float).tolist()}") from None
            raise
    pos = as_finite_array(arr, name)
    if pos.ndim == 0 or (pos.ndim == 1 and pos.shape[0] != 3):
        # integral floats given as indices
        if np.all(pos == np.round(pos)):
            from .._validation import as_index_array

            return as_index_array(pos.astype(np.int64), n, name)
        raise InputError(f"{name} must be integer indices or positions of shape (3,) / (m, 3), got {pos.shape}")
    pos = np.atleast_2d(pos)
    if pos.shape[1] != 3:
        raise InputError(f"{name} positions must have shape (m, 3) [m], got {pos.shape}")
    d, i = tree.query(pos, k=1)
    d = np.atleast_1d(d)
    i = np.atleast_1d(i)
    raise_first(d > tolerance, lambda j, _: InputError(
        f"{name} position {np.round(pos[j], 6).tolist()} is {d[j]:.4g} m from the nearest surface point "
        f"(tolerance {tolerance:.3g} m): keypoints must lie on the surface. Check units and frames, or "
        "pass a larger snap_tolerance"
    ))
    return np.asarray(i, dtype=np.int64)


def resolve_keypoints(spec, points: np.ndarray, tree, *, tolerance: float, rows=None) -> Keypoints:
    """Turn a user keypoint specification into :class:`Keypoints` (see :class:`OrientationField`).

    ``rows``: see :func:`snap_to_surface` (integer keypoints of a loaded cloud are file rows).

    ``spec`` is a :class:`Keypoints`, a ``(start, goal)`` pair (each an index, index array,
    position or positions) or a dict with keys ``"start"`` / ``"goal"`` or
    ``"indices"`` / ``"weights"``. The strings "auto" and "boundary" are handled by the caller.
    """
    n = points.shape[0]
    if isinstance(spec, Keypoints):
        if np.any(spec.indices >= n):
            raise InputError(f"keypoint indices {spec.indices[spec.indices >= n][:5].tolist()} out of range [0, {n})")
        return spec
    if isinstance(spec, dict):
        if "indices" in spec:
            idx = snap_to_surface(points, tree, spec["indices"], n, tolerance=tolerance, name="keypoints['indices']",
                                  rows=rows)
            w = as_finite_array(spec.get("weights", np.ones(idx.size)), "keypoints['weights']")
            if w.shape != idx.shape:
                raise InputError(f"keypoint weights must have shape {idx.shape}, got {w.shape}")
            return Keypoints(idx, w, kind="weighted")
        unknown = set(spec) - {"start", "goal"}
        if unknown or not spec:
            raise InputError(f"keypoint dict keys must be 'start'/'goal' or 'indices'/'weights', got {sorted(spec)}")
        parts = []
        vals = []
        for key, sign in (("start", -1.0), ("goal", 1.0)):
            if key in spec and spec[key] is not None:
                ii = snap_to_surface(points, tree, spec[key], n, tolerance=tolerance, name=f"keypoints['{key}']",
                                     rows=rows)
                parts.append(ii)
                vals.append(np.full(ii.size, sign))
        if len(parts) == 2:
            return Keypoints.pair(parts[0], parts[1])
        return Keypoints(np.concatenate(parts), np.concatenate(vals), kind="weighted")
    if isinstance(spec, (tuple, list)) and len(spec) == 2:
        s = snap_to_surface(points, tree, spec[0], n, tolerance=tolerance, name="start keypoint", rows=rows)
        g = snap_to_surface(points, tree, spec[1], n, tolerance=tolerance, name="goal keypoint", rows=rows)
        return Keypoints.pair(s, g)
    raise InputError(
        "keypoints must be (start, goal), 'auto', 'boundary', a dict {'start': ..., 'goal': ...} or "
        f"{{'indices': ..., 'weights': ...}}, or a Keypoints object; got {type(spec).__name__}"
    )


def check_pieces(labels: np.ndarray, kp: Keypoints) -> None:
    """Refuse start and goal sets that lie on different disconnected pieces."""
    n_comp = int(labels.max()) + 1
    if n_comp <= 1 or kp.kind == "boundary":
        return
    sizes = np.bincount(labels)
    s_pieces = np.unique(labels[kp.start]) if kp.start.size else np.array([], dtype=int)
    g_pieces = np.unique(labels[kp.goal]) if kp.goal.size else np.array([], dtype=int)
    if s_pieces.size and g_pieces.size and not np.intersect1d(s_pieces, g_pieces).size:
        raise GeometryError(
            f"the cloud has {n_comp} disconnected pieces (sizes {sizes.tolist()[:8]}); the start keypoint is on piece "
            f"{s_pieces.tolist()} ({sizes[s_pieces].tolist()} points) but the goal is on piece {g_pieces.tolist()} "
            f"({sizes[g_pieces].tolist()} points): diffusion cannot cross between pieces. Put both keypoints on one "
            "piece or repair the gap in the scan"
        )


def elongation(points: np.ndarray) -> float:
    """Elongation of a point set: ``sqrt(lambda_1 / lambda_2)`` of its covariance (1 for a
    sphere, about 4 for a straight banana)."""
    P = np.asarray(points, dtype=np.float64)
    ev = np.linalg.eigvalsh(np.cov((P - P.mean(axis=0)).T))
    return float(np.sqrt(ev[-1] / max(ev[-2], 1e-300)))


@dataclass(frozen=True)
class AutoKeypoints:
    """Result of :func:`auto_keypoints`: ``start`` and ``goal`` indices, the centre point used
    as the first source, and the cloud's :func:`elongation`."""

    start: int
    goal: int
    center: int
    elongation: float

    def as_keypoints(self) -> Keypoints:
        k = Keypoints.pair(self.start, self.goal)
        return Keypoints(k.indices, k.values, kind="auto")


def auto_keypoints(
    cloud,
    solver=None,
    *,
    beta: float = 1000.0,
    min_elongation: float | None = 1.2,
    max_stages: int = 6,
) -> AutoKeypoints:
    """The two ends of an elongated object by iterated farthest-point diffusion (App. B.1.1).

    1. Source at the surface point nearest to the (mass-weighted) geometric centre; diffuse
       it (Eq. 2.15); the point with the smallest diffused value is the first end (far along
       the intrinsic geodesics from the centre).
    2. Source at that end; diffuse again; the smallest value is the second end.

    These are the thesis' two stages. From a centre on the side of a tube the farthest point
    lies off the far pole, so the stages are repeated (source at the newest end) until the
    last two ends are each other's farthest point or ``max_stages`` diffusions ran; measured on
    the procedural pear this moves the ends from 36 / 12 mm to 3 / 0.4 mm from the poles
    (``beta = 1000``). ``max_stages=2`` gives the thesis procedure exactly.

    Args:
        cloud: a :class:`~heatfields.PointCloud` (or anything with ``points``, ``tree``,
            ``laplacian()``).
        solver: a :class:`~heatfields.HeatSolver` on the cloud's Laplacian to reuse its
            cached factorisation (one solve per stage, ~1 ms at 12k points). Built with
            ``beta`` when None. Long diffusion times (beta ~ 1000) make the ends stable.
        beta: diffusion time factor, ``tau = beta * h**2``, when ``solver`` is None.
        min_elongation: refuse (:class:`GeometryError`) clouds whose :func:`elongation` is
            below this (default 1.2; a sphere has 1.0, the procedural pear 1.4, a banana
            3.8): on round objects the ends are ill-defined and the thesis recommends manual
            annotation. ``None`` disables the check.
        max_stages: at most this many diffusions (>= 2).

    Returns:
        :class:`AutoKeypoints` with ``start`` the end found last and ``goal`` the one before
        it. The order is arbitrary on symmetric shapes: swap them where direction matters.
    """
    from .._validation import check_int
    from ..diffusion.heat import HeatSolver

    max_stages = check_int(max_stages, "max_stages", minimum=2)
    P = cloud.points
    el = elongation(P)
    if min_elongation is not None and el < min_elongation:
        raise GeometryError(
            f"the cloud is not elongated (elongation sqrt(l1/l2) = {el:.2f} < {min_elongation}); the automatic "
            "end keypoints are unreliable on round objects (App. B.1.1). Give the keypoints by hand, e.g. "
            "keypoints=(start_index, goal_index) (--keypoints i,j on the command line), or pass "
            "min_elongation=None to force it"
        )
    if solver is None:
        solver = HeatSolver(laplacian(cloud), beta=beta)
    mass = solver.L.mass
    centre = (P * mass[:, None]).sum(axis=0) / mass.sum()
    _, c = cloud.tree.query(centre[None, :], k=1)
    c = int(np.atleast_1d(c)[0])
    n_comp, labels = getattr(cloud, "components", (1, np.zeros(P.shape[0], dtype=int)))
    piece = np.flatnonzero(labels == labels[c])
    ends = []
    src = c
    for _ in range(max_stages):
        u = solver.solve_sources([src])
        e = int(piece[np.argmin(u[piece])])
        ends.append(e)
        if len(ends) >= 3 and ends[-1] == ends[-3]:
            break  # the last two ends are mutually farthest
        src = e
    start, goal = ends[-1], ends[-2]
    if start == goal:
        raise GeometryError("automatic keypoints failed: two diffusion stages returned the same point")
    return AutoKeypoints(start=start, goal=goal, center=c, elongation=el)


#: neighbours of the boundary test of :func:`boundary_keypoints`. With the cloud's k = 16 an
#: interior point of a randomly sampled surface shows an angular gap > pi/2 about a quarter of
#: the time (15 uniform angles: P ~ 15 (3/4)^14 = 0.27; measured 27% of a random sphere), so a
#: closed sphere looked open; with 48 neighbours P ~ 48 (3/4)^47 ~ 1e-4 (measured: 0 of 4000
#: sphere points, 129 of 1986 on a hemisphere whose rim holds about 112)
BOUNDARY_NEIGHBORS = 48


def boundary_keypoints(cloud, *, min_group: int = 5) -> np.ndarray:
    """Indices of open-boundary points to use as keypoints for coverage (App. B.1.1).

    A point is on the boundary when the largest angular gap between its nearest neighbours,
    projected to its tangent plane, exceeds pi/2 (Sec. 2.3.1) both among the cloud's ``k`` and
    among :data:`BOUNDARY_NEIGHBORS` neighbours: the wide neighbourhood is large enough that
    random sampling does not open gaps inside the surface (a closed surface has none), the
    narrow one keeps the points nearest the edge. Isolated detections are dropped: boundary
    points are grouped by the k-NN graph and groups smaller than ``min_group`` points are removed.

    Raises:
        GeometryError: when no boundary is found (a closed surface): coverage fields need
            an open boundary; use a (start, goal) pair instead.
    """
    from ..geometry.pointcloud import boundary_mask

    k = int(min(BOUNDARY_NEIGHBORS, cloud.n_points - 1))
    _, nbr = cloud.query(cloud.points, k)
    # the wide test finds the boundary band (and nothing on a closed surface); the cloud's own
    # k-neighbour test, inside that band, keeps the points nearest the edge
    wide = np.asarray(boundary_mask(cloud.points, cloud.frames, nbr), dtype=bool)
    b = wide & np.asarray(cloud.boundary, dtype=bool)
    idx = np.flatnonzero(b)
    if idx.size:
        sub = nbr[idx][:, : int(getattr(cloud, "k", 16))]
        pos = -np.ones(b.size, dtype=np.int64)
        pos[idx] = np.arange(idx.size)
        rows = np.repeat(np.arange(idx.size), sub.shape[1])
        cols = pos[sub.ravel()]
        keep = cols >= 0
        G = sp.coo_matrix((np.ones(int(keep.sum())), (rows[keep], cols[keep])), shape=(idx.size, idx.size))
        _, lab = sp.csgraph.connected_components(G, directed=False)
        sizes = np.bincount(lab)
        idx = idx[sizes[lab] >= min_group]
    if idx.size == 0:
        raise GeometryError(
            f"no open boundary found on this cloud of {cloud.n_points} points: it looks like a closed surface "
            f"(no point has a tangent-plane gap > 90 degrees among its {k} nearest neighbours). Boundary keypoints "
            "need an open scan; give a (start, goal) pair instead (--keypoints i,j or x,y,z;x,y,z)"
        )
    return idx
