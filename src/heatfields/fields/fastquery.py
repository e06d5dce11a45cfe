"""Compiled one-point workspace queries for control loops (issue 16): :class:`CompiledQuery`
and the cached mode :class:`FrameGrid`.

:meth:`FieldScene.query <heatfields.fields.FieldScene.query>` is batch-first: for one point its
Python set-up (validation, a Generator, nearest-sample queries, per-walk gathers, the Markley
mean in numpy, the rim and progress look-ups) cost more than the walks themselves.
:class:`CompiledQuery` runs the whole per-query path in **one** compiled call with buffers
allocated once: the nearest sample and the open signed distance, the walks (the same kernel,
:func:`heatfields.wos.walk_range`, serially on the calling thread), the top-up of far queries,
and the aggregation (Markley mean of the exit frames by a 4 x 4 Jacobi eigen-solve, smoothed
distance, harmonic progress, extrapolated surface progress, rim direction). It is the same
estimator as :meth:`FieldScene.query`: with the same walk seed the walks are the same walks
(the first batch: ``seed`` with global walk ids from 0) and the result agrees to rounding;
top-up batches of far queries continue the walk ids (``FieldScene.query`` draws a new seed).

:class:`FrameGrid` is the cheaper control-loop mode: the compiled query evaluated once on the
nodes of a grid inside a band around the surfaces (``n_walks`` per node), and a query is the
trilinear interpolation of the node quaternions (hemisphere-aligned, normalised), smoothed
distances and progress, plus the exact signed distance, rim data and surface progress of the
nearest sample (those are cheap and exact). Its error against a 4,096-walk reference is the
node estimates' Monte-Carlo error (averaged over 8 nodes) plus the interpolation error
``O(spacing^2)``; :meth:`FrameGrid.error_against` measures it. Points outside the band fall
back to the compiled walks (flagged in :attr:`OnePointResult.cached`).

Only scenes of point-cloud fields are compiled (no primitives, meshes or enclosing
primitive); other scenes raise :class:`~heatfields.errors.InputError` and keep using
:meth:`FieldScene.query`.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from .._numba import njit
from .._smallmat import jacobi_eigen_inplace
from .._validation import check_int, check_positive
from ..errors import GeometryError, HeatfieldsWarning, InputError
from ..spatial import kd_nearest
from ..wos import WalkStatus, walk_range, walk_scratch

__all__ = ["CompiledQuery", "OnePointResult", "FrameGrid", "CachedErrorReport"]

TERMINATED = int(WalkStatus.TERMINATED)
ESCAPED = int(WalkStatus.ESCAPED)
CAPPED = int(WalkStatus.CAPPED)

_NODE_BATCH = 2048  # grid nodes per FieldScene.query batch when a FrameGrid is built
# slots of the scalar output buffer
S_DIST, S_SMOOTH, S_PROG, S_SPROG, S_SE, S_CONC, S_NTERM, S_NESC, S_NCAP, S_INSIDE, S_PAST, S_WHICH, S_CACHED = range(13)
N_SLOTS = 13
# return codes of the compiled query
OK, NOT_FINITE, TOO_FAR, NO_TERMINATED = 0, 1, 2, 3


# ---------------------------------------------------------------------------------------------
# small compiled helpers


@njit(inline="always")
def _jacobi4_top(S, V):
    """Largest eigenvalue of the symmetric 4 x 4 ``S`` (overwritten) and its unit eigenvector
    in ``V[:, k]`` (``V`` 4 x 4 scratch, overwritten): cyclic Jacobi rotations to machine
    precision; returns ``(lambda_max, k)``."""
    jacobi_eigen_inplace(S, V, True, 50, 1e-30)
    best = 0
    for k in range(1, 4):
        if S[k, k] > S[best, best]:
            best = k
    return S[best, best], best


@njit(inline="always")
def _quat_to_frame(x, y, z, w, R):
    """Rotation matrix of the unit quaternion (x, y, z, w) (scipy order) into ``R`` (3 x 3)."""
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - z * w)
    R[0, 2] = 2.0 * (x * z + y * w)
    R[1, 0] = 2.0 * (x * y + z * w)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - x * w)
    R[2, 0] = 2.0 * (x * z - y * w)
    R[2, 1] = 2.0 * (y * z + x * w)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit
def _nearest_open(x0, x1, x2, box, right, start, end, roots, pts, sample, off, anchors, normals, rim, hs,
                  stack_n, stack_d):
    """Open signed distance (:func:`heatfields.fields.openscan.open_signed_distance`) to the
    nearest cloud: ``(signed distance, cloud, global sample index, past the rim)``; ties keep
    the first cloud, like :meth:`FieldScene.signed_distance`."""
    best = np.inf
    bsd = np.nan
    bb = -1
    bg = -1
    bpast = False
    for b in range(roots.shape[0]):
        d2, j = kd_nearest(box, right, start, end, roots[b], pts, x0, x1, x2, np.int64(-1), stack_n, stack_d)
        g = off[b] + sample[j]
        v0 = x0 - anchors[g, 0]
        v1 = x1 - anchors[g, 1]
        v2 = x2 - anchors[g, 2]
        s = v0 * normals[g, 0] + v1 * normals[g, 1] + v2 * normals[g, 2]
        lat2 = v0 * v0 + v1 * v1 + v2 * v2 - s * s
        lat = np.sqrt(lat2) if lat2 > 0.0 else 0.0
        e = lat - hs[b]
        if e < 0.0:
            e = 0.0
        mag = np.sqrt(s * s + e * e)
        o = v0 * rim[g, 0] + v1 * rim[g, 1] + v2 * rim[g, 2]
        past = o > 0.5 * hs[b] and o > abs(s)
        if past:
            sd = mag
        else:
            sd = mag if s > 0.0 else (-mag if s < 0.0 else 0.0)
        if abs(sd) < best:
            best = abs(sd)
            bsd = sd
            bb = b
            bg = g
            bpast = past
    return bsd, bb, bg, bpast


@njit
def _one_query(x, n_walks, seed, gid0, min_term, max_walks, max_distance,
               f_box, f_right, f_start, f_end, f_roots, f_pts, f_sample, c_eps, c_delta,
               p_code, p_params, p_eps, f_fit, c_patch, c_fine, mesh, knn, use_grid, G, go, gs, gn, t_far, bounded,
               center, radius, max_steps,
               off, quats, points, normals, anchors, rim, grad, progress, has_prog, hs, prog_cloud,
               x0, status, steps, term_b, term_idx, term_pos, scratch, S, V, frame, out, rim_out, frac):
    """The whole one-point query (module doc) into the caller's buffers; returns a code."""
    p0 = x[0]
    p1 = x[1]
    p2 = x[2]
    if not (np.isfinite(p0) and np.isfinite(p1) and np.isfinite(p2)):
        return NOT_FINITE
    r0 = p0 - center[0]
    r1 = p1 - center[1]
    r2 = p2 - center[2]
    if np.sqrt(r0 * r0 + r1 * r1 + r2 * r2) > max_distance:
        return TOO_FAR
    stack_n = scratch[0]
    stack_d = scratch[1]
    sd, wb, wg, past = _nearest_open(p0, p1, p2, f_box, f_right, f_start, f_end, f_roots, f_pts, f_sample, off,
                                     anchors, normals, rim, hs, stack_n, stack_d)
    x0[0, 0] = p0
    x0[0, 1] = p1
    x0[0, 2] = p2
    nc1 = max(f_roots.shape[0], 1)
    for i in range(4):
        for j in range(4):
            S[i, j] = 0.0
    for b in range(frac.shape[0]):
        frac[b] = 0.0
    n_term = 0
    n_esc = 0
    n_cap = 0
    a_sum = 0.0  # sum over terminated walks of (x - foot) . n
    v0s = 0.0  # sum of (x - foot)
    v1s = 0.0
    v2s = 0.0
    pg_sum = 0.0
    n_pg = 0
    done = 0
    while True:
        walk_range(0, n_walks, x0, n_walks, seed, gid0 + done, nc1,
                   f_box, f_right, f_start, f_end, f_roots, f_pts, f_sample, c_eps, c_delta,
                   p_code, p_params, p_eps, f_fit, c_patch, c_fine, mesh, knn, use_grid, G, go, gs, gn, t_far, bounded,
                   center, radius, max_steps, status, steps, term_b, term_idx, term_pos, scratch)
        done += n_walks
        for w in range(n_walks):
            st = status[w]
            if st == TERMINATED:
                b = term_b[w]
                g = off[b] + term_idx[w]
                q0 = quats[g, 0]
                q1 = quats[g, 1]
                q2 = quats[g, 2]
                q3 = quats[g, 3]
                S[0, 0] += q0 * q0
                S[0, 1] += q0 * q1
                S[0, 2] += q0 * q2
                S[0, 3] += q0 * q3
                S[1, 1] += q1 * q1
                S[1, 2] += q1 * q2
                S[1, 3] += q1 * q3
                S[2, 2] += q2 * q2
                S[2, 3] += q2 * q3
                S[3, 3] += q3 * q3
                e0 = p0 - points[g, 0]
                e1 = p1 - points[g, 1]
                e2 = p2 - points[g, 2]
                a_sum += e0 * normals[g, 0] + e1 * normals[g, 1] + e2 * normals[g, 2]
                v0s += e0
                v1s += e1
                v2s += e2
                if has_prog[b]:
                    pg_sum += progress[g]
                    n_pg += 1
                frac[b] += 1.0
                n_term += 1
            elif st == ESCAPED:
                n_esc += 1
            elif st == CAPPED:
                n_cap += 1
        if n_term >= min_term or done >= max_walks:
            break
    if n_term == 0:
        return NO_TERMINATED
    S[1, 0] = S[0, 1]
    S[2, 0] = S[0, 2]
    S[3, 0] = S[0, 3]
    S[2, 1] = S[1, 2]
    S[3, 1] = S[1, 3]
    S[3, 2] = S[2, 3]
    lam, k = _jacobi4_top(S, V)
    sg = -1.0 if V[3, k] < 0.0 else 1.0
    qx = sg * V[0, k]
    qy = sg * V[1, k]
    qz = sg * V[2, k]
    qw = sg * V[3, k]
    nq = np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    _quat_to_frame(qx / nq, qy / nq, qz / nq, qw / nq, frame)
    conc = lam / n_term
    z0 = frame[0, 2]
    z1 = frame[1, 2]
    z2 = frame[2, 2]
    out[S_DIST] = sd
    out[S_SMOOTH] = 0.5 * (a_sum + z0 * v0s + z1 * v1s + z2 * v2s) / n_term
    if n_pg > 0:
        out[S_PROG] = pg_sum / n_pg
    elif prog_cloud >= 0:  # no walk reached a field with progress: its nearest sample's value
        d2, j = kd_nearest(f_box, f_right, f_start, f_end, f_roots[prog_cloud], f_pts, p0, p1, p2, np.int64(-1),
                           stack_n, stack_d)
        out[S_PROG] = progress[off[prog_cloud] + f_sample[j]]
    else:
        out[S_PROG] = np.nan
    # progress of the nearest sample, extrapolated along its tangent gradient (openscan)
    if wb >= 0 and has_prog[wb]:
        e0 = p0 - points[wg, 0]
        e1 = p1 - points[wg, 1]
        e2 = p2 - points[wg, 2]
        sn = e0 * normals[wg, 0] + e1 * normals[wg, 1] + e2 * normals[wg, 2]
        t0 = e0 - sn * normals[wg, 0]
        t1 = e1 - sn * normals[wg, 1]
        t2 = e2 - sn * normals[wg, 2]
        sp = progress[wg] + grad[wg, 0] * t0 + grad[wg, 1] * t1 + grad[wg, 2] * t2
        out[S_SPROG] = min(max(sp, 0.0), 1.0)
    else:
        out[S_SPROG] = np.nan
    c1 = 1.0 - conc
    out[S_SE] = 2.0 * np.sqrt((c1 if c1 > 0.0 else 0.0) / n_term)
    out[S_CONC] = conc
    out[S_NTERM] = n_term
    out[S_NESC] = n_esc
    out[S_NCAP] = n_cap
    out[S_INSIDE] = 1.0 if (wb >= 0 and sd < -c_eps[wb]) else 0.0
    out[S_PAST] = 1.0 if past else 0.0
    out[S_WHICH] = wb
    out[S_CACHED] = 0.0
    for i in range(3):
        rim_out[i] = rim[wg, i] if wg >= 0 else 0.0
    for b in range(frac.shape[0]):
        frac[b] /= n_term
    return OK


# ---------------------------------------------------------------------------------------------


class OnePointResult:
    """Result of :meth:`CompiledQuery.query` (and :meth:`FrameGrid.query`) at one point, read from
    the query object's buffers: **the next call overwrites them** (``copy()`` keeps one).

    Attributes (those of :class:`~heatfields.fields.FieldQuery` for one point): ``frame``
    ``(3, 3)``; floats ``distance`` (exact open signed distance [m]), ``smoothed_distance``
    [m], ``progress``, ``surface_progress``, ``angular_stderr`` [rad], ``concentration``; ints
    ``n_terminated``, ``n_escaped``, ``n_capped``; bools ``inside``, ``past_rim``, ``cached``
    (answered by the :class:`FrameGrid` interpolation); ``rim_direction`` ``(3,)``;
    ``boundary_fraction`` ``(B,)``. Answers interpolated by a :class:`FrameGrid` have NaN
    ``angular_stderr`` and ``concentration`` and zero walk counts (no walks ran), and
    ``boundary_fraction`` keeps the last live query's values.
    """

    __slots__ = ("frame", "_s", "rim_direction", "boundary_fraction")

    def __init__(self, frame: np.ndarray, s: np.ndarray, rim: np.ndarray, frac: np.ndarray):
        self.frame = frame
        self._s = s
        self.rim_direction = rim
        self.boundary_fraction = frac

    distance = property(lambda self: float(self._s[S_DIST]))
    smoothed_distance = property(lambda self: float(self._s[S_SMOOTH]))
    progress = property(lambda self: float(self._s[S_PROG]))
    surface_progress = property(lambda self: float(self._s[S_SPROG]))
    angular_stderr = property(lambda self: float(self._s[S_SE]))
    concentration = property(lambda self: float(self._s[S_CONC]))
    n_terminated = property(lambda self: int(self._s[S_NTERM]))
    n_escaped = property(lambda self: int(self._s[S_NESC]))
    n_capped = property(lambda self: int(self._s[S_NCAP]))
    inside = property(lambda self: bool(self._s[S_INSIDE]))
    past_rim = property(lambda self: bool(self._s[S_PAST]))
    cached = property(lambda self: bool(self._s[S_CACHED]))

    def copy(self) -> OnePointResult:
        return OnePointResult(self.frame.copy(), self._s.copy(), self.rim_direction.copy(),
                              self.boundary_fraction.copy())

    def __repr__(self) -> str:
        return (f"OnePointResult(distance={self.distance:.6g}, progress={self.progress:.4g}, "
                f"n_terminated={self.n_terminated}, cached={self.cached})")


class CompiledQuery:
    """One-point workspace queries of a :class:`~heatfields.fields.FieldScene` in one compiled
    call (module doc). Built once (all scene data gathered, buffers allocated, the kernel
    compiled or loaded from numba's cache and run once); :meth:`query` then allocates nothing
    but the returned floats.

    Args:
        scene: a FieldScene whose boundaries are all point-cloud fields (numba backend).
        n_walks: walks per query (256 as in Table B.3).
        min_terminated, max_walks: top-up of far queries, as in :meth:`FieldScene.query`
            (default ``max_walks = 64 n_walks``).
        seed: base seed of the default walk stream: call ``k`` without a ``seed`` uses walk
            ids ``k * max_walks ...`` of it, so successive calls are independent and the
            sequence is reproducible.

    Raises:
        InputError: a scene with primitives or meshes, or not on the numba backend.
    """

    def __init__(self, scene, n_walks: int = 256, *, min_terminated: int = 8, max_walks: int | None = None,
                 seed: int = 0):
        wos = scene.wos
        if wos.backend != "numba":
            raise InputError(f"CompiledQuery needs the numba WoS backend, the scene runs on {wos.backend!r}")
        kinds = [b.kind for b in scene.scene.boundaries]
        if any(k != "cloud" for k in kinds) or not scene.fields:
            raise InputError(
                "CompiledQuery supports scenes of point-cloud fields only (no primitives, meshes or enclosing "
                f"primitive); this scene has boundaries of kinds {kinds}. Use FieldScene.query"
            )
        self.scene = scene
        self.n_walks = check_int(n_walks, "n_walks", minimum=1)
        self.min_terminated = check_int(min_terminated, "min_terminated", minimum=1)
        self.max_walks = 64 * self.n_walks if max_walks is None else check_int(max_walks, "max_walks",
                                                                                minimum=self.n_walks)
        self.seed = check_int(seed, "seed", minimum=0, maximum=2**63 - 1)
        self._calls = 0
        self._kargs = wos.kernel_args()
        fields = scene.fields
        B = len(fields)
        sizes = [f.cloud.n_points for f in fields]
        off = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        quats = np.concatenate([np.asarray(scene.scene.boundaries[i].data, dtype=np.float64) for i in range(B)])
        opens = [scene.open_data(i) for i in range(B)]
        has_prog = np.array([f.keypoints is not None for f in fields], dtype=np.bool_)
        n_tot = int(sum(sizes))
        progress = np.full(n_tot, np.nan)
        grad = np.zeros((n_tot, 3))
        for i, f in enumerate(fields):
            if has_prog[i]:
                progress[off[i]:off[i] + sizes[i]] = f.progress
                grad[off[i]:off[i] + sizes[i]] = opens[i][1]
        cat = np.concatenate

        def c(a):
            return np.ascontiguousarray(a, dtype=np.float64)

        self._data = (off, c(quats), c(cat([f.cloud.points for f in fields])),
                      c(cat([f.cloud.normals for f in fields])), c(cat([o[2] for o in opens])),
                      c(cat([o[0] for o in opens])), c(grad), c(progress), has_prog,
                      np.array([f.cloud.h for f in fields], dtype=np.float64),
                      np.int64(int(np.argmax(has_prog)) if has_prog.any() else -1))
        W = self.n_walks
        self._x0 = np.zeros((1, 3))
        self._bufs = (np.zeros(W, dtype=np.int8), np.zeros(W, dtype=np.int32), np.zeros(W, dtype=np.int32),
                      np.zeros(W, dtype=np.int64), np.zeros((W, 3)))
        self._scratch = walk_scratch(B)
        self._S = np.zeros((4, 4))
        self._V = np.zeros((4, 4))
        self._frame = np.zeros((3, 3))
        self._out = np.zeros(N_SLOTS)
        self._rim = np.zeros(3)
        self._frac = np.zeros(B)
        self._max_distance = float(scene.max_distance)
        self.result = OnePointResult(self._frame, self._out, self._rim, self._frac)
        # compile (or load from numba's cache) and run once now, not at the first control step
        self._run(np.asarray(wos.center, dtype=np.float64) + 0.0, 0, 0)

    def _run(self, x, seed, gid0):
        return _one_query(x, self.n_walks, np.uint64(seed), np.int64(gid0), self.min_terminated, self.max_walks,
                          self._max_distance, *self._kargs, *self._data, self._x0, *self._bufs, self._scratch,
                          self._S, self._V, self._frame, self._out, self._rim, self._frac)

    def query(self, x, seed: int | None = None) -> OnePointResult:
        """Frame, distances and progress at one point ``x`` ``(3,)`` [m].

        Args:
            seed: walk seed; with ``s = numpy.random.default_rng(r).integers(0, 2**63 - 1)``
                the walks are those of ``FieldScene.query(x[None], rng=r)`` (first batch).
                Default: the next walks of this object's stream (class doc).

        Returns:
            :class:`OnePointResult` (buffers reused by the next call).

        Raises:
            InputError: ``x`` not a finite ``(3,)`` point or farther than ``max_distance``
                from the scene centre.
            GeometryError: no walk reached a surface within ``max_walks``.
        """
        xa = np.asarray(x, dtype=np.float64)
        if xa.shape != (3,):
            raise InputError(f"CompiledQuery.query takes one point of shape (3,), got shape {xa.shape}")
        if seed is None:
            gid0 = self._calls * self.max_walks
            self._calls += 1
            code = self._run(xa, self.seed, gid0)
        else:
            code = self._run(xa, seed, 0)
        if code != OK:
            self._raise(code, xa)
        if self._out[S_NCAP] > 0:
            warnings.warn(f"{int(self._out[S_NCAP])} walks hit the solver's max_steps cap and were left out of the "
                          "averages", HeatfieldsWarning, stacklevel=2)
        return self.result

    def _run_checked(self, x, seed: int, gid0: int) -> OnePointResult:
        """One query with an explicit seed and walk-id offset (the grid nodes)."""
        xa = np.asarray(x, dtype=np.float64)
        code = self._run(xa, seed, gid0)
        if code != OK:
            self._raise(code, xa)
        return self.result

    def _raise(self, code: int, x: np.ndarray):
        if code == NOT_FINITE:
            raise InputError(f"the query point must be finite, got {x.tolist()}")
        if code == TOO_FAR:
            raise InputError(
                f"the query point {x.tolist()} is far outside the scene (max_distance = {self._max_distance:.4g} m "
                f"from its centre); check units (metres) and frames, or build the scene with a larger max_distance"
            )
        raise GeometryError(f"no walk from {x.tolist()} reached a surface in {self.max_walks} walks; the point is "
                            "too far from the scene")


# ---------------------------------------------------------------------------------------------
# cached mode: interpolation from a precomputed grid in a band around the surfaces


@njit
def _grid_query(x, origin, spacing, dims, node_of, done, nq, nsm, npg, frame, out, box, right, start, end, roots,
                pts, sample, off, anchors, normals, rim, hs, points, grad, progress, has_prog, stack_n, stack_d,
                rim_out):
    """Trilinear interpolation at ``x`` from the band nodes (``node_of`` maps grid cells to rows
    of ``nq`` (quaternions), ``nsm`` (smoothed distance), ``npg`` (progress); -1 = no node),
    plus the exact nearest-sample quantities. Returns 1 when answered, 0 when a corner is
    missing (outside the band), 2 when a corner is a band node not evaluated yet
    (``done[k] == 0``, the lazy mode)."""
    f0 = (x[0] - origin[0]) / spacing
    f1 = (x[1] - origin[1]) / spacing
    f2 = (x[2] - origin[2]) / spacing
    if not (np.isfinite(f0) and np.isfinite(f1) and np.isfinite(f2)):
        return 0
    i0 = int(np.floor(f0))
    i1 = int(np.floor(f1))
    i2 = int(np.floor(f2))
    if i0 < 0 or i1 < 0 or i2 < 0 or i0 >= dims[0] - 1 or i1 >= dims[1] - 1 or i2 >= dims[2] - 1:
        return 0
    t0 = f0 - i0
    t1 = f1 - i1
    t2 = f2 - i2
    q0 = 0.0
    q1 = 0.0
    q2 = 0.0
    q3 = 0.0
    sm = 0.0
    pg = 0.0
    r0 = -1
    pending = False
    for a in range(2):
        wa = t0 if a == 1 else 1.0 - t0
        for b in range(2):
            wb = t1 if b == 1 else 1.0 - t1
            for c in range(2):
                wc = t2 if c == 1 else 1.0 - t2
                k = node_of[((i0 + a) * dims[1] + (i1 + b)) * dims[2] + (i2 + c)]
                if k < 0:
                    return 0
                if done[k] == 0:
                    pending = True
                if r0 < 0:
                    r0 = k
                w = wa * wb * wc
                # align hemispheres with the first corner (q and -q are the same rotation)
                dot = nq[k, 0] * nq[r0, 0] + nq[k, 1] * nq[r0, 1] + nq[k, 2] * nq[r0, 2] + nq[k, 3] * nq[r0, 3]
                if dot < 0.0:
                    w = -w
                q0 += w * nq[k, 0]
                q1 += w * nq[k, 1]
                q2 += w * nq[k, 2]
                q3 += w * nq[k, 3]
                ww = abs(w)
                sm += ww * nsm[k]
                pg += ww * npg[k]
    if pending:
        return 2
    nrm = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    _quat_to_frame(q0 / nrm, q1 / nrm, q2 / nrm, q3 / nrm, frame)
    sd, wb_, wg, past = _nearest_open(x[0], x[1], x[2], box, right, start, end, roots, pts, sample, off, anchors,
                                      normals, rim, hs, stack_n, stack_d)
    out[S_DIST] = sd
    out[S_SMOOTH] = sm
    out[S_PROG] = pg
    if wb_ >= 0 and has_prog[wb_]:
        e0 = x[0] - points[wg, 0]
        e1 = x[1] - points[wg, 1]
        e2 = x[2] - points[wg, 2]
        sn = e0 * normals[wg, 0] + e1 * normals[wg, 1] + e2 * normals[wg, 2]
        sp = progress[wg] + grad[wg, 0] * (e0 - sn * normals[wg, 0]) + grad[wg, 1] * (e1 - sn * normals[wg, 1]) \
            + grad[wg, 2] * (e2 - sn * normals[wg, 2])
        out[S_SPROG] = min(max(sp, 0.0), 1.0)
    else:
        out[S_SPROG] = np.nan
    for s in (S_SE, S_CONC, S_NTERM, S_NESC, S_NCAP):
        out[s] = np.nan if s in (S_SE, S_CONC) else 0.0
    out[S_INSIDE] = 0.0
    out[S_PAST] = 1.0 if past else 0.0
    out[S_WHICH] = wb_
    out[S_CACHED] = 1.0
    for i in range(3):
        rim_out[i] = rim[wg, i] if wg >= 0 else 0.0
    return 1


class CachedErrorReport(dict):
    """Errors of :meth:`FrameGrid.error_against` (a dict): ``angle_median_deg``,
    ``angle_p95_deg``, ``smoothed_distance_median_mm``, ``smoothed_distance_p95_mm``,
    ``progress_median``, ``progress_p95``, ``n_points``, ``n_reference_walks``, and those of the
    live compiled query (its ``n_walks``) for comparison: ``live_angle_median_deg``,
    ``live_angle_p95_deg``, ``live_smoothed_distance_median_mm``, ``live_smoothed_distance_p95_mm``,
    ``live_progress_p95``."""


class FrameGrid:
    """Cached control-loop mode (module doc): the compiled query precomputed on the nodes of a
    grid inside a band ``band = (d_min, d_max)`` [m] of distances from the surfaces, queries
    answered by trilinear interpolation.

    Args:
        compiled: a :class:`CompiledQuery` (its scene and walks are used for the nodes).
        spacing: node spacing [m] (default 4 h of the first field).
        band: distance band [m] (default ``(2 spacing, 8 spacing)``): nodes are placed
            outside the objects at signed distances in ``(max(d_min - spacing sqrt(3), spacing
            / 4), d_max + spacing sqrt(3))``, so every query outside the objects at a distance in
            ``[max(d_min, spacing (1/4 + sqrt(3))), d_max]`` has its 8 cell corners and is
            answered from the grid (no cell straddles a surface).
        n_walks: walks per node (default the compiled query's ``n_walks``).
        seed: walk seed of the nodes.
        lazy: evaluate a node only when a query first needs it (a cache of walk results around
            where the robot has been) instead of all of them now. A query in a cell with
            unevaluated corners evaluates them (up to 8 compiled queries of ``n_walks``, node
            ``k`` with walk ids ``k * max_walks ...`` of ``seed``, so the values do not depend on
            the order of the queries), then interpolates; later queries in the cell cost
            microseconds. :meth:`fill` evaluates the rest.
        prefetch: lazy mode: nodes of the surrounding 4 x 4 x 4 block (the cells next to the
            query's) evaluated per query after answering it, nearest first, so a path that
            moves on finds its next cells ready and no single tick pays for 8 nodes (the block
            is listed when the query enters a new cell). 0: no prefetch.

    Set-up cost: eager, one query per node, in batches on all numba threads (reported in
    :attr:`n_nodes`, :attr:`build_seconds`): thousands of nodes, seconds. Lazy: the node
    classification only (milliseconds), and :attr:`evaluate_seconds` accumulates the node
    evaluations done by queries.
    """

    def __init__(self, compiled: CompiledQuery, spacing: float | None = None, band: tuple | None = None,
                 n_walks: int | None = None, seed: int = 1, lazy: bool = False, prefetch: int = 0):
        t0 = time.perf_counter()
        self.compiled = compiled
        scene = compiled.scene
        f0 = scene.fields[0]
        self.spacing = check_positive(spacing if spacing is not None else 4.0 * f0.cloud.h, "spacing")
        lo, hi = (2.0 * self.spacing, 8.0 * self.spacing) if band is None else (float(band[0]), float(band[1]))
        if not (0.0 <= lo < hi):
            raise InputError(f"band must be (d_min, d_max) with 0 <= d_min < d_max [m], got {band!r}")
        if not isinstance(lazy, (bool, np.bool_)):
            raise InputError(f"lazy must be True or False, got {lazy!r}")
        self.band = (lo, hi)
        self.lazy = bool(lazy)
        self.prefetch = check_int(prefetch, "prefetch", minimum=0)
        self._last_cell: tuple | None = None
        self._pending: list[int] = []
        self.seed = check_int(seed, "seed", minimum=0, maximum=2**63 - 1)
        W = compiled.n_walks if n_walks is None else check_int(n_walks, "n_walks", minimum=1)
        pts_all = np.concatenate([f.cloud.points for f in scene.fields])
        g = self.spacing
        origin = pts_all.min(axis=0) - hi - 2 * g
        dims = (np.ceil((pts_all.max(axis=0) + hi + 2 * g - origin) / g).astype(np.int64) + 1)
        ax = [origin[i] + g * np.arange(dims[i]) for i in range(3)]
        nodes = np.stack(np.meshgrid(*ax, indexing="ij"), axis=-1).reshape(-1, 3)
        d = np.full(nodes.shape[0], np.inf)
        for f in scene.fields:
            np.minimum(d, f.cloud.tree.query(nodes, k=1)[0], out=d)
        slack = g * np.sqrt(3.0)
        near = np.flatnonzero(d < hi + slack)
        sd = np.full(nodes.shape[0], -np.inf)
        sd[near] = scene.signed_distance(nodes[near])[0]
        # nodes outside the objects only (a cell never straddles a surface), not in its shell
        keep = (sd > max(lo - slack, 0.25 * g)) & (sd < hi + slack)
        node_of = np.full(nodes.shape[0], -1, dtype=np.int64)
        node_of[keep] = np.arange(int(keep.sum()))
        self._X = np.ascontiguousarray(nodes[keep])
        self._cell_of = np.flatnonzero(keep)
        self.n_nodes = int(self._X.shape[0])
        self._q = np.zeros((self.n_nodes, 4))
        self._sm = np.zeros(self.n_nodes)
        self._pg = np.zeros(self.n_nodes)
        self._done = np.zeros(self.n_nodes, dtype=np.uint8)
        self._node_of = node_of
        self._origin = np.ascontiguousarray(origin, dtype=np.float64)
        self._dims = dims.astype(np.int64)
        self.n_walks = W
        self._node_cq: CompiledQuery | None = None
        self.evaluate_seconds = 0.0
        cq = compiled
        self.result = OnePointResult(cq._frame, cq._out, cq._rim, cq._frac)
        self._interp(self._origin - self.spacing)  # compile (or load) the interpolation now: outside, answers 0
        if self.lazy:
            self._node_query()  # built now (its buffers and the kernel run), not at the first query
        else:
            self._fill_batches()
        self.build_seconds = time.perf_counter() - t0

    @property
    def n_evaluated(self) -> int:
        """Band nodes evaluated so far (all of them unless ``lazy``)."""
        return int(self._done.sum())

    def _node_query(self) -> CompiledQuery:
        cq = self.compiled
        if self._node_cq is None:
            self._node_cq = cq if self.n_walks == cq.n_walks else CompiledQuery(
                cq.scene, self.n_walks, min_terminated=cq.min_terminated, seed=self.seed)
        return self._node_cq

    def _set_node(self, k: int, r: OnePointResult) -> None:
        from scipy.spatial.transform import Rotation

        self._q[k] = Rotation.from_matrix(r.frame).as_quat()
        self._sm[k] = r.smoothed_distance
        self._pg[k] = r.progress
        self._done[k] = 1

    def _drop_node(self, k: int) -> None:
        """A node no walk reached: its cells are answered by the live walks."""
        self._node_of[self._cell_of[k]] = -1

    def _evaluate(self, ks) -> None:
        """Evaluate band nodes ``ks`` one by one with the compiled walks (node ``k``: walk ids
        ``k * max_walks ...`` of :attr:`seed`)."""
        t0 = time.perf_counter()
        ncq = self._node_query()
        for k in ks:
            k = int(k)
            try:
                r = ncq._run_checked(self._X[k], self.seed, k * ncq.max_walks)
            except GeometryError:
                self._drop_node(k)
                continue
            self._set_node(k, r)
        self.evaluate_seconds += time.perf_counter() - t0

    def _fill_batches(self) -> None:
        """Evaluate every remaining node in batches through FieldScene.query (the parallel kernel;
        the same estimator), a batch with a node no walk reached node by node."""
        from scipy.spatial.transform import Rotation

        t0 = time.perf_counter()
        scene = self.compiled.scene
        todo = np.flatnonzero(self._done == 0)
        for c, i0 in enumerate(range(0, todo.size, _NODE_BATCH)):
            ks = todo[i0:i0 + _NODE_BATCH]
            try:
                res = scene.query(self._X[ks], n_walks=self.n_walks, rng=np.random.default_rng([self.seed, c]),
                                  min_terminated=self.compiled.min_terminated)
            except GeometryError:
                self._evaluate(ks)
                continue
            self._q[ks] = Rotation.from_matrix(res.frames).as_quat()
            self._sm[ks] = res.smoothed_distance
            self._pg[ks] = res.progress
            self._done[ks] = 1
        self.evaluate_seconds += time.perf_counter() - t0

    def fill(self, near=None, radius: float | None = None) -> FrameGrid:
        """Evaluate band nodes not evaluated yet; returns ``self``.

        Args:
            near: ``None``: every remaining node, in batches on all numba threads (the eager
                build's walk stream). Points ``(M, 3)`` [m] (a planned path, the tool's start
                pose): only the nodes within ``radius`` of one of them, each with its own
                per-node stream, so they get exactly the values lazy queries would compute
                (serially, about one compiled query per node), and a loop that then follows
                the path finds its cells ready.
            radius: [m], with ``near`` (default two node spacings).
        """
        if near is None:
            if radius is not None:
                raise InputError("fill(radius=...) needs the points near= it is measured from")
            self._fill_batches()
            return self
        from scipy.spatial import cKDTree

        from .._validation import as_points

        Q = as_points(near, "near")
        r = 2.0 * self.spacing if radius is None else check_positive(radius, "radius")
        todo = np.flatnonzero((self._done == 0) & (self._node_of[self._cell_of] >= 0))
        if todo.size:
            d = cKDTree(Q).query(self._X[todo], k=1)[0]
            self._evaluate(todo[d <= r])
        return self

    def _interp(self, xa: np.ndarray) -> int:
        cq = self.compiled
        k = cq._kargs
        d = cq._data
        return _grid_query(xa, self._origin, self.spacing, self._dims, self._node_of, self._done, self._q, self._sm,
                           self._pg, cq._frame, cq._out, k[0], k[1], k[2], k[3], k[4], k[5], k[6], d[0], d[4], d[3],
                           d[5], d[9], d[2], d[6], d[7], d[8], cq._scratch[0], cq._scratch[1], cq._rim)

    def _cell(self, xa: np.ndarray) -> tuple[int, int, int]:
        """Grid index of the cell containing ``xa`` (its lowest corner)."""
        g = self.spacing
        o = self._origin
        return math.floor((xa[0] - o[0]) / g), math.floor((xa[1] - o[1]) / g), math.floor((xa[2] - o[2]) / g)

    def _block_nodes(self, cell: tuple[int, int, int], lo: int, hi: int) -> np.ndarray:
        """Band-node rows (-1: none) of the grid nodes ``cell + (lo ... hi - 1)`` per axis,
        clipped to the grid: ``(0, 2)`` the 8 corners of the cell, ``(-1, 3)`` the block
        around it."""
        dims = self._dims
        ax = [np.arange(max(c + lo, 0), min(c + hi, int(dims[i]))) for i, c in enumerate(cell)]
        I0, I1, I2 = np.meshgrid(*ax, indexing="ij")
        return self._node_of[((I0 * dims[1] + I1) * dims[2] + I2).ravel()]

    def query(self, x, seed: int | None = None) -> OnePointResult:
        """One point ``x`` ``(3,)`` [m]: interpolated from the grid when its cell has all 8 nodes
        (``result.cached`` True; in the lazy mode, corners not evaluated yet are evaluated
        first), else the compiled walks (``seed`` as in :meth:`CompiledQuery.query`). Buffers
        are shared with the compiled query."""
        xa = np.asarray(x, dtype=np.float64)
        if xa.shape != (3,):
            raise InputError(f"FrameGrid.query takes one point of shape (3,), got shape {xa.shape}")
        hit = self._interp(xa)
        if hit == 2:
            ks = self._block_nodes(self._cell(xa), 0, 2)  # all band nodes: _grid_query checked
            self._evaluate(ks[self._done[ks] == 0])
            hit = self._interp(xa)
        if self.prefetch and self.lazy:
            self._prefetch(xa)
        if hit == 1:
            return self.result
        return self.compiled.query(xa, seed=seed)

    def _prefetch(self, xa: np.ndarray) -> None:
        """Evaluate up to :attr:`prefetch` nodes of the 4 x 4 x 4 block around the cell of
        ``xa`` (listed, nearest first, when ``xa`` enters a new cell). The answer of this query
        is already in the result buffers: save and restore them around the evaluations."""
        cell = self._cell(xa)
        if cell != self._last_cell:
            self._last_cell = cell
            ks = self._block_nodes(cell, -1, 3)
            ks = ks[ks >= 0]
            ks = ks[self._done[ks] == 0]
            order = np.argsort(np.einsum("ij,ij->i", self._X[ks] - xa, self._X[ks] - xa))
            self._pending = ks[order].tolist()
        todo: list[int] = []
        while self._pending and len(todo) < self.prefetch:
            k = self._pending.pop(0)
            if self._done[k] == 0 and self._node_of[self._cell_of[k]] >= 0:
                todo.append(k)
        if todo:
            r = self.result
            saved = (r.frame.copy(), r._s.copy(), r.rim_direction.copy(), r.boundary_fraction.copy())
            self._evaluate(todo)
            r.frame[...], r._s[...], r.rim_direction[...], r.boundary_fraction[...] = saved

    def error_against(self, X, n_reference: int = 4096, seed: int = 7) -> CachedErrorReport:
        """Errors of the grid answers at points ``X`` ``(M, 3)`` (those in the band) against
        ``n_reference``-walk compiled queries, with the live compiled query's (its own
        ``n_walks``) for comparison (:class:`CachedErrorReport`)."""
        X = np.asarray(X, dtype=np.float64)
        ref = CompiledQuery(self.compiled.scene, n_reference, seed=seed)
        ang, angl, dsm, dsml, dpg, dpgl = [], [], [], [], [], []
        for x in X:
            r = ref.query(x).copy()
            g = self.query(x)
            if not g.cached:
                continue
            ang.append(_angle(g.frame, r.frame))
            dsm.append(abs(g.smoothed_distance - r.smoothed_distance))
            dpg.append(abs(g.progress - r.progress))
            lv = self.compiled.query(x)
            angl.append(_angle(lv.frame, r.frame))
            dsml.append(abs(lv.smoothed_distance - r.smoothed_distance))
            dpgl.append(abs(lv.progress - r.progress))
        if not ang:
            raise InputError("none of the points lies in the grid's band; pass points at distances within band")
        rep = CachedErrorReport(
            angle_median_deg=float(np.degrees(np.median(ang))), angle_p95_deg=float(np.degrees(np.quantile(ang, 0.95))),
            smoothed_distance_median_mm=1e3 * float(np.median(dsm)),
            smoothed_distance_p95_mm=1e3 * float(np.quantile(dsm, 0.95)),
            progress_median=float(np.median(dpg)), progress_p95=float(np.quantile(dpg, 0.95)),
            live_angle_median_deg=float(np.degrees(np.median(angl))),
            live_angle_p95_deg=float(np.degrees(np.quantile(angl, 0.95))),
            live_smoothed_distance_median_mm=1e3 * float(np.median(dsml)),
            live_smoothed_distance_p95_mm=1e3 * float(np.quantile(dsml, 0.95)),
            live_progress_p95=float(np.quantile(dpgl, 0.95)),
            n_points=len(ang), n_reference_walks=int(n_reference))
        return rep


def _angle(A: np.ndarray, B: np.ndarray) -> float:
    """Rotation angle [rad] between two rotation matrices."""
    c = (np.trace(A.T @ B) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))

