"""Compiled Walk-on-Spheres kernel (numba, ``parallel=True`` over blocks of walkers).

Each ``prange`` work item runs ``BLOCK`` consecutive walkers to the end, one after the other.
A move is: the exact exterior jump when the walker is outside the enclosing ball; otherwise
the far-field grid bound, which is the step radius when it proves no shell is within reach;
otherwise one exact closest-point query per boundary (k-d forest for point clouds, analytic
distances for primitives, a triangle BVH for meshes), termination in an epsilon-shell, else a uniform step on the
largest safe sphere.

The arithmetic mirrors :mod:`heatfields.wos._numpy_path` operation for operation and both
draw their uniforms from :mod:`heatfields.wos._rng`, so the two paths trace the same walks
(tested walk for walk). The per-step helpers are inlined at numba-IR level
(``inline="always"``): a call with a dozen array arguments costs tens of nanoseconds, as
much as a whole step of an analytic scene (measured: 215 -> 69 ns per step). The walk loop
(:func:`walk_range`) is compiled without numba's reference counting (``_nrt=False``; it
allocates nothing): each inlined helper otherwise increments and decrements the count of
every array argument per call, atomic operations that cost 3.4 us of 7.5 us per walk on a
12k-point cloud (single-query walks 2.0 -> 1.07 ms at 256 walks). Meshes are queried out of
line (:func:`mesh_query`): their BVH searches cost far more than the call.
"""

from __future__ import annotations

import numpy as np

from .._numba import njit, prange
from ..spatial import STACK, bvh_nearest_d2, kd_nearest, knn_nearest
from ._rng import uniform_nb, walker_key_nb
from .status import WalkStatus

# plain ints for the compiled code (numba reads module globals as constants)
ALIVE = int(WalkStatus.ALIVE)
TERMINATED = int(WalkStatus.TERMINATED)
ESCAPED = int(WalkStatus.ESCAPED)
CAPPED = int(WalkStatus.CAPPED)

TWO_PI = 2.0 * np.pi
REENTRY_SHRINK = 1.0 - 1e-12  # re-entry points are put a hair inside the ball (see exterior.py)
BLOCK = 32  # walkers per parallel work item


@njit(inline="always")
def onb(z0, z1, z2):
    """Orthonormal e1, e2 completing the unit vector z (Duff et al. 2017, branch on sign)."""
    sgn = 1.0 if z2 >= 0.0 else -1.0
    a = -1.0 / (sgn + z2)
    b = z0 * z1 * a
    return (1.0 + sgn * z0 * z0 * a, sgn * b, -sgn * z0, b, sgn + z1 * z1 * a, -z1)


@njit(inline="always")
def reentry_cos(rho, radius, u):
    """Inverse CDF of cos(theta) of the exterior harmonic measure (see exterior.py)."""
    inv_d = 2.0 * radius * u / (rho * rho - radius * radius) + 1.0 / (rho + radius)
    D = 1.0 / inv_d
    t = (rho * rho + radius * radius - D * D) / (2.0 * radius * rho)
    if t > 1.0:
        t = 1.0
    if t < -1.0:
        t = -1.0
    return t


@njit(inline="always")
def prim_distance(code, P, k, x0, x1, x2):
    """Unsigned distance from (x0, x1, x2) to primitive ``k`` with parameters ``P[k]`` (codes of
    geometry/primitives.py). The 2-D table and row index avoid creating an array view per call."""
    if code == 0:  # sphere
        d0 = x0 - P[k, 0]
        d1 = x1 - P[k, 1]
        d2 = x2 - P[k, 2]
        return abs(np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - P[k, 3])
    if code == 1:  # plane
        return abs((x0 - P[k, 0]) * P[k, 3] + (x1 - P[k, 1]) * P[k, 4] + (x2 - P[k, 2]) * P[k, 5])
    if code == 2 or code == 3:  # segment / capsule
        d0 = x0 - P[k, 0]
        d1 = x1 - P[k, 1]
        d2 = x2 - P[k, 2]
        t = d0 * P[k, 3] + d1 * P[k, 4] + d2 * P[k, 5]
        if t < 0.0:
            t = 0.0
        if t > P[k, 6]:
            t = P[k, 6]
        e0 = d0 - t * P[k, 3]
        e1 = d1 - t * P[k, 4]
        e2 = d2 - t * P[k, 5]
        return abs(np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) - P[k, 7])
    # box: local = R^T (x - c), R row-major in p[3:12]
    d0 = x0 - P[k, 0]
    d1 = x1 - P[k, 1]
    d2 = x2 - P[k, 2]
    l0 = d0 * P[k, 3] + d1 * P[k, 6] + d2 * P[k, 9]
    l1 = d0 * P[k, 4] + d1 * P[k, 7] + d2 * P[k, 10]
    l2 = d0 * P[k, 5] + d1 * P[k, 8] + d2 * P[k, 11]
    q0 = abs(l0) - P[k, 12]
    q1 = abs(l1) - P[k, 13]
    q2 = abs(l2) - P[k, 14]
    if q0 > 0.0 or q1 > 0.0 or q2 > 0.0:
        a0 = q0 if q0 > 0.0 else 0.0
        a1 = q1 if q1 > 0.0 else 0.0
        a2 = q2 if q2 > 0.0 else 0.0
        return np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    m = q0
    if q1 > m:
        m = q1
    if q2 > m:
        m = q2
    return -m


@njit(inline="always")
def grid_bound(G, go, gs, gn, y0, y1, y2):
    """Lipschitz lower bound of the scene's safe step radius at (y0, y1, y2) from the node
    grid ``G`` (gn**3,) (origin ``go``, spacing ``gs``): ``max over the 8 corners of
    G[k] - |y - node_k|``; ``-inf`` outside the grid."""
    f0 = (y0 - go[0]) / gs
    f1 = (y1 - go[1]) / gs
    f2 = (y2 - go[2]) / gs
    if f0 < 0.0 or f1 < 0.0 or f2 < 0.0 or f0 > gn - 1 or f1 > gn - 1 or f2 > gn - 1:
        return -np.inf
    i0 = min(int(np.floor(f0)), gn - 2)
    i1 = min(int(np.floor(f1)), gn - 2)
    i2 = min(int(np.floor(f2)), gn - 2)
    best = -np.inf
    for a in range(2):
        n0 = go[0] + (i0 + a) * gs
        e0 = y0 - n0
        for b in range(2):
            n1 = go[1] + (i1 + b) * gs
            e1 = y1 - n1
            for c in range(2):
                n2 = go[2] + (i2 + c) * gs
                e2 = y2 - n2
                v = G[((i0 + a) * gn + (i1 + b)) * gn + (i2 + c)] - np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                if v > best:
                    best = v
    return best


@njit(inline="always")
def fit_step(y0, y1, y2, j, d, d2, r, f_pts, f_fit, patch, fine):
    """Local-surface-fit rule near a cloud (:mod:`heatfields.wos.surface_fit`): ``(step radius,
    termination distance, terminated)`` for a walker whose nearest sample ``j`` (forest order)
    is at distance ``d`` (< epsilon); ``r`` is the sample rule's radius ``d - delta``. Rows of
    ``f_fit`` are (nx, ny, nz, c0, c1, c2, reach)."""
    v0 = y0 - f_pts[j, 0]
    v1 = y1 - f_pts[j, 1]
    v2 = y2 - f_pts[j, 2]
    s = v0 * f_fit[j, 0] + v1 * f_fit[j, 1] + v2 * f_fit[j, 2]
    a = abs(s)
    l2 = d2 - s * s
    if l2 < 0.0:
        l2 = 0.0
    lat = np.sqrt(l2)
    rf = a - (f_fit[j, 3] + f_fit[j, 4] * lat + f_fit[j, 5] * l2)
    if rf < fine:
        if l2 > patch * patch:
            return r, d, True  # the foot is beyond the patch (rim, hole): the sample shell
        return r, a, True
    cap = f_fit[j, 6] - d
    if rf > cap:
        rf = cap
    if rf > r:
        r = rf
    if r < fine:
        return r, a, True  # no safe room to move (degenerate fit neighbourhood)
    return r, a, False


@njit(inline="always")
def query_scene(y0, y1, y2, warm, stack_n, stack_d,
                f_box, f_right, f_start, f_end, f_roots, f_pts, f_sample, c_eps, c_delta,
                p_code, p_params, p_eps, f_fit, c_patch, c_fine, k_nbr, k_r2):
    """Exact closest-point queries of the clouds and primitives at (y0, y1, y2) (meshes:
    :func:`mesh_query`).

    Returns ``(safe radius, terminating boundary or -1, its nearest sample or -1, its
    termination distance)``; ``warm`` (per cloud, positions in ``f_pts``) is read as the warm
    start and updated. Clouds with ``c_patch > 0`` use their local surface fits ``f_fit`` near
    the samples (:func:`fit_step`). Array arguments only, no tuples: unpacking a tuple of
    arrays inside an inlined helper costs a reference-count increment and decrement per array
    and call (atomic operations), measured 1.5 us per walk on a 12k cloud for the ten mesh
    arrays alone.
    """
    rmin = np.inf
    best = np.inf
    tb = -1
    tidx = -1
    n_cl = f_roots.shape[0]
    use_knn = k_nbr.shape[0] > 0
    for b in range(n_cl):
        ok = False
        j = warm[b]
        if use_knn and j >= 0:  # certified search in the warm sample's neighbour list
            d2, j, ok = knn_nearest(f_pts, k_nbr, k_r2, y0, y1, y2, j, c_eps[b] * c_eps[b])
        if not ok:  # the k-d search, warm-started from the lists' best point when they were tried
            d2, j = kd_nearest(f_box, f_right, f_start, f_end, f_roots[b], f_pts, y0, y1, y2, j, stack_n, stack_d)
        warm[b] = j
        d = np.sqrt(d2)
        r = d - c_delta[b]
        dt = d
        near = d < c_eps[b]
        if near and c_patch[b] > 0.0:
            r, dt, near = fit_step(y0, y1, y2, j, d, d2, r, f_pts, f_fit, c_patch[b], c_fine[b])
        if near and dt < best:
            best = dt
            tb = b
            tidx = f_sample[j]
        if r < rmin:
            rmin = r
    for k in range(p_code.shape[0]):
        d = prim_distance(p_code[k], p_params, k, y0, y1, y2)
        if d < p_eps[k] and d < best:
            best = d
            tb = n_cl + k
            tidx = -1
        if d < rmin:
            rmin = d
    return rmin, tb, tidx, best


@njit(_nrt=False)
def mesh_query(y0, y1, y2, mesh, m_stack, tb0, rmin, best, tb, tidx):
    """The meshes' part of :func:`query_scene` (exact distances to their triangles; boundary
    indices from ``tb0``), continuing its ``(rmin, best, tb, tidx)``. Not inlined: called only
    for scenes with meshes, whose BVH queries cost far more than the call."""
    m_roots, m_T, m_degen, m_lo, m_hi, m_left, m_right, m_start, m_count, m_eps = mesh
    for k in range(m_roots.shape[0]):
        d = np.sqrt(bvh_nearest_d2(y0, y1, y2, m_roots[k], m_T, m_degen, m_lo, m_hi, m_left, m_right, m_start,
                                m_count, m_stack))
        if d < m_eps[k] and d < best:
            best = d
            tb = tb0 + k
            tidx = -1
        if d < rmin:
            rmin = d
    return rmin, tb, tidx


@njit
def _walk_block(blk, x0, n_walks, seed, gid0, nc1,
                f_box, f_right, f_start, f_end, f_roots, f_pts, f_sample, c_eps, c_delta,
                p_code, p_params, p_eps, f_fit, c_patch, c_fine, mesh, knn, use_grid, G, go, gs, gn, t_far, bounded,
                center, radius, max_steps, status, steps, term_b, term_idx, term_pos):
    """Walkers ``blk * BLOCK ... (blk + 1) * BLOCK - 1`` with scratch arrays of their own
    (:func:`walk_range`)."""
    total = x0.shape[0] * n_walks
    scratch = (np.empty(STACK, dtype=np.int64), np.empty(STACK), np.empty(256, dtype=np.int64),
               np.empty(nc1, dtype=np.int64), np.empty(nc1, dtype=np.int64))
    walk_range(blk * BLOCK, min(total, (blk + 1) * BLOCK), x0, n_walks, seed, gid0, nc1,
               f_box, f_right, f_start, f_end, f_roots, f_pts, f_sample, c_eps, c_delta,
               p_code, p_params, p_eps, f_fit, c_patch, c_fine, mesh, knn, use_grid, G, go, gs, gn, t_far, bounded,
               center, radius, max_steps, status, steps, term_b, term_idx, term_pos, scratch)


def walk_scratch(n_clouds: int) -> tuple:
    """Scratch arrays of :func:`walk_range` (k-d stack, BVH stack, warm starts), allocated once
    by callers that walk many times (the compiled single-query path)."""
    nc1 = max(int(n_clouds), 1)
    return (np.empty(STACK, dtype=np.int64), np.empty(STACK), np.empty(256, dtype=np.int64),
            np.empty(nc1, dtype=np.int64), np.empty(nc1, dtype=np.int64))


@njit(_nrt=False)
def walk_range(w0, w1, x0, n_walks, seed, gid0, nc1,
               f_box, f_right, f_start, f_end, f_roots, f_pts, f_sample, c_eps, c_delta,
               p_code, p_params, p_eps, f_fit, c_patch, c_fine, mesh, knn, use_grid, G, go, gs, gn, t_far, bounded,
               center, radius, max_steps, status, steps, term_b, term_idx, term_pos, scratch):
    """Walkers ``w0 ... w1 - 1`` (walker ``w`` starts at ``x0[w // n_walks]`` with the random
    stream of global id ``gid0 + w``), one full walk each (exterior jump, grid bound or exact
    queries, termination, sphere step), serially, with caller-owned ``scratch``
    (:func:`walk_scratch`): no allocation. Everything on the per-step path is inlined: calls
    with many array arguments cost tens of nanoseconds each."""
    stack_n, stack_d, m_stack, warm, c_warm = scratch
    k_nbr, k_r2 = knn  # unpacked once, outside the loop (see query_scene)
    has_mesh = mesh[0].shape[0] > 0
    n_cl_p = f_roots.shape[0] + p_code.shape[0]
    # the first step is the same for every walker of a query: computed by the first walker of
    # the query in this range and reused by the others (same call site, so one inlined copy)
    cq = -1
    c_r = 0.0
    c_tb = -1
    c_ti = -1
    for w in range(w0, w1):
        q = w // n_walks
        for b in range(nc1):
            warm[b] = -1
        key = walker_key_nb(seed, gid0 + w)
        y0 = x0[q, 0]
        y1 = x0[q, 1]
        y2 = x0[q, 2]
        st = ALIVE
        s = 0
        tb = -1
        tidx = -1
        while True:
            if bounded:
                r0_ = y0 - center[0]
                r1_ = y1 - center[1]
                r2_ = y2 - center[2]
                rho = np.sqrt(r0_ * r0_ + r1_ * r1_ + r2_ * r2_)
                outside = rho > radius
                if outside:
                    if s >= max_steps:
                        st = CAPPED
                        break
                    c = s * 5
                    u = uniform_nb(key, c + 2)
                    s += 1
                    if u * rho >= radius:  # u >= a / rho: never returns
                        st = ESCAPED
                        break
                    t = reentry_cos(rho, radius, uniform_nb(key, c + 3))
                    phi = TWO_PI * uniform_nb(key, c + 4)
                    z0 = r0_ / rho
                    z1 = r1_ / rho
                    z2 = r2_ / rho
                    a0, a1, a2, b0, b1, b2 = onb(z0, z1, z2)
                    sn = np.sqrt(max(0.0, 1.0 - t * t))
                    cp = np.cos(phi)
                    spp = np.sin(phi)
                    rr = radius * REENTRY_SHRINK
                    y0 = center[0] + rr * (t * z0 + sn * (cp * a0 + spp * b0))
                    y1 = center[1] + rr * (t * z1 + sn * (cp * a1 + spp * b1))
                    y2 = center[2] + rr * (t * z2 + sn * (cp * a2 + spp * b2))
                    continue
            if s == 0 and q == cq:
                rmin = c_r
                tb = c_tb
                tidx = c_ti
                for b in range(nc1):
                    warm[b] = c_warm[b]
            else:
                gb = grid_bound(G, go, gs, gn, y0, y1, y2) if use_grid else -np.inf
                if gb >= t_far:
                    rmin = gb
                    tb = -1
                    tidx = -1
                else:
                    rmin, tb, tidx, best = query_scene(y0, y1, y2, warm, stack_n, stack_d, f_box, f_right,
                                                       f_start, f_end, f_roots, f_pts, f_sample, c_eps, c_delta,
                                                       p_code, p_params, p_eps, f_fit, c_patch, c_fine, k_nbr, k_r2)
                    if has_mesh:
                        rmin, tb, tidx = mesh_query(y0, y1, y2, mesh, m_stack, n_cl_p, rmin, best, tb, tidx)
                if s == 0:
                    cq = q
                    c_r = rmin
                    c_tb = tb
                    c_ti = tidx
                    for b in range(nc1):
                        c_warm[b] = warm[b]
            if tb >= 0:
                st = TERMINATED
                break
            if s >= max_steps:
                st = CAPPED
                break
            c = s * 5
            cz = 1.0 - 2.0 * uniform_nb(key, c)
            phi = TWO_PI * uniform_nb(key, c + 1)
            sz = np.sqrt(max(0.0, 1.0 - cz * cz))
            y0 = y0 + rmin * (sz * np.cos(phi))
            y1 = y1 + rmin * (sz * np.sin(phi))
            y2 = y2 + rmin * cz
            s += 1
        if st != TERMINATED:
            tb = -1
            tidx = -1
        status[w] = st
        steps[w] = s
        term_b[w] = tb
        term_idx[w] = tidx
        term_pos[w, 0] = y0
        term_pos[w, 1] = y1
        term_pos[w, 2] = y2


@njit(parallel=True)
def walk_kernel(
    x0, n_walks, seed, gid0,
    f_box, f_right, f_start, f_end, f_roots, f_pts, f_sample, c_eps, c_delta,
    p_code, p_params, p_eps, f_fit, c_patch, c_fine, mesh, knn,
    use_grid, G, go, gs, gn, t_far,
    bounded, center, radius, max_steps,
    status, steps, term_b, term_idx, term_pos,
):
    """Run ``x0.shape[0] * n_walks`` walks; walker ``w`` starts at ``x0[w // n_walks]``.

    Outputs (per walker): ``status`` (TERMINATED / ESCAPED / CAPPED), ``steps`` (moves made:
    sphere steps plus exterior jumps), ``term_b`` (boundary index: clouds first, then
    primitives, then meshes; -1 if not terminated), ``term_idx`` (nearest sample within its
    cloud, -1 for primitives and meshes), ``term_pos`` (position where the walk ended).
    ``mesh`` is the tuple of the meshes' concatenated BVH arrays (:func:`heatfields.spatial.bvh_nearest_d2`) and
    their shell widths.

    A step inside the ball first reads the grid bound (``use_grid``); if it is at least
    ``t_far`` (>= every epsilon, so no shell can be within reach) it is the step radius and no
    boundary is queried; otherwise every boundary is queried exactly. The first step is the
    same for all walkers of a query and is computed once per query and block. Walkers run in
    blocks of ``BLOCK`` consecutive ids per parallel work item (one set of scratch arrays per
    block).
    """
    nc1 = max(f_roots.shape[0], 1)
    total = x0.shape[0] * n_walks
    n_blocks = (total + BLOCK - 1) // BLOCK
    for blk in prange(n_blocks):
        _walk_block(np.int64(blk), x0, n_walks, seed, gid0, nc1,
                    f_box, f_right, f_start, f_end, f_roots, f_pts, f_sample, c_eps, c_delta,
                    p_code, p_params, p_eps, f_fit, c_patch, c_fine, mesh, knn, use_grid, G, go, gs, gn, t_far, bounded,
                    center, radius, max_steps, status, steps, term_b, term_idx, term_pos)
