"""Vectorised numpy Walk on Spheres: all live walkers advance one move per iteration.

Per iteration: walkers outside the enclosing ball make the exact exterior jump; the others
get one batched closest-point query per boundary (one ``KDTree.query`` over all of them for a
point cloud, the vectorised analytic distance for a primitive, ``closest_point`` for any other
boundary), terminate in the epsilon-shell or step. The arithmetic and the random numbers are
those of the compiled kernel (:mod:`heatfields.wos._kernels`), so both trace the same walks;
this path also serves boundaries the kernel cannot call (meshes, duck-typed objects).
"""

from __future__ import annotations

import numpy as np

from ._kernels import CAPPED, ESCAPED, TERMINATED
from ._rng import DRAWS_PER_STEP, uniform_np, walker_keys_np
from .exterior import reentry_points_np


def grid_bound_np(G, go, gs, gn, Y):
    """Vectorised twin of :func:`heatfields.wos._kernels.grid_bound` for ``Y`` (M, 3)."""
    f = (Y - go) / gs
    outside = np.any((f < 0.0) | (f > gn - 1), axis=1)
    i = np.minimum(np.floor(np.clip(f, 0.0, gn - 1)).astype(np.int64), gn - 2)
    best = np.full(Y.shape[0], -np.inf)
    for a in range(2):
        e0 = Y[:, 0] - (go[0] + (i[:, 0] + a) * gs)
        for b in range(2):
            e1 = Y[:, 1] - (go[1] + (i[:, 1] + b) * gs)
            for c in range(2):
                e2 = Y[:, 2] - (go[2] + (i[:, 2] + c) * gs)
                v = G[((i[:, 0] + a) * gn + (i[:, 1] + b)) * gn + (i[:, 2] + c)] - np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                np.maximum(best, v, out=best)
    best[outside] = -np.inf
    return best


def fit_step_np(Xn, d, j, r, fit):
    """Vectorised twin of :func:`heatfields.wos._kernels.fit_step` for walkers ``Xn`` (M, 3)
    near a cloud: ``fit = (points (N, 3), rows (N, 7), patch, fine)``; returns ``(step radius,
    termination distance, terminated)``."""
    P, F, patch, fine = fit
    v = Xn - P[j]
    Fj = F[j]
    s = v[:, 0] * Fj[:, 0] + v[:, 1] * Fj[:, 1] + v[:, 2] * Fj[:, 2]
    a = np.abs(s)
    l2 = np.maximum(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2] - s * s, 0.0)
    beyond = l2 > patch * patch
    lat = np.sqrt(l2)
    rf0 = a - (Fj[:, 3] + Fj[:, 4] * lat + Fj[:, 5] * l2)
    rf = np.minimum(rf0, Fj[:, 6] - d)
    rr = np.maximum(r, rf)
    stop = (rf0 < fine) | (rr < fine)
    return rr, np.where(beyond & (rf0 < fine), d, a), stop


def walk_numpy(x0, n_walks, seed, gid0, dist_fns, eps, delta, bounded, center, radius, max_steps, grid, t_far,
               fits=None):
    """Run the walks; ``dist_fns[b](X (M, 3)) -> (dist (M,), sample index (M,) or None)``;
    ``fits[b]`` is None or a cloud's surface fit (:func:`fit_step_np`).

    ``eps``/``delta`` (B,) are the shell widths and covering radii (0 for exact distances);
    ``grid = (use, G, origin, spacing, n)`` the far-field bound grid, used when its bound is at
    least ``t_far``. Returns ``status, steps, term_b, term_idx, term_pos`` per walker, like
    the kernel.
    """
    use_grid, G, go, gs, gn = grid
    n_q = x0.shape[0]
    total = n_q * n_walks
    X = np.repeat(np.ascontiguousarray(x0, dtype=np.float64), n_walks, axis=0)
    keys = walker_keys_np(seed, np.arange(gid0, gid0 + total, dtype=np.uint64))
    status = np.zeros(total, dtype=np.int8)
    steps = np.zeros(total, dtype=np.int32)
    term_b = np.full(total, -1, dtype=np.int32)
    term_idx = np.full(total, -1, dtype=np.int64)
    live = np.arange(total)
    s = 0
    n_b = len(dist_fns)
    while live.size:
        c = s * DRAWS_PER_STEP
        Xl = X[live]
        if bounded:
            r = Xl - center
            rho = np.sqrt(r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1] + r[:, 2] * r[:, 2])
            out = rho > radius
        else:
            out = np.zeros(live.size, dtype=bool)
        survivors = []
        # ---------------------------------------------------------- exterior jumps
        if np.any(out):
            jw = live[out]
            if s >= max_steps:
                status[jw] = CAPPED
                steps[jw] = s
            else:
                ro, rh = r[out], rho[out]
                kj = keys[jw]
                u = uniform_np(kj, c + 2)
                esc = u * rh >= radius
                status[jw[esc]] = ESCAPED
                steps[jw[esc]] = s + 1
                ret = ~esc
                if np.any(ret):
                    X[jw[ret]] = reentry_points_np(ro[ret], rh[ret], center, radius, uniform_np(kj[ret], c + 3),
                                                   uniform_np(kj[ret], c + 4))
                    survivors.append(jw[ret])
        # ---------------------------------------------------------- sphere steps
        inside = ~out
        if np.any(inside):
            iw = live[inside]
            Xi = Xl[inside]
            m = iw.size
            rmin = np.full(m, np.inf)
            best = np.full(m, np.inf)
            tb = np.full(m, -1, dtype=np.int32)
            tidx = np.full(m, -1, dtype=np.int64)
            if use_grid:
                gb = grid_bound_np(G, go, gs, gn, Xi)
                far = gb >= t_far
                rmin[far] = gb[far]
                near = np.flatnonzero(~far)
            else:
                near = np.arange(m)
            if near.size:
                Xn = Xi[near]
                rn = np.full(near.size, np.inf)
                bn = np.full(near.size, np.inf)
                tn = np.full(near.size, -1, dtype=np.int32)
                jn = np.full(near.size, -1, dtype=np.int64)
                for b in range(n_b):
                    d, j = dist_fns[b](Xn)
                    r_b = d - delta[b]
                    dt = d
                    close = d < eps[b]
                    if fits is not None and fits[b] is not None and np.any(close):
                        c_i = np.flatnonzero(close)
                        r_c, dt_c, st_c = fit_step_np(Xn[c_i], d[c_i], j[c_i], r_b[c_i], fits[b])
                        r_b[c_i] = r_c
                        dt = d.copy()
                        dt[c_i] = dt_c
                        close[c_i] = st_c
                    hit = close & (dt < bn)
                    bn[hit] = dt[hit]
                    tn[hit] = b
                    jn[hit] = j[hit] if j is not None else -1
                    np.minimum(rn, r_b, out=rn)
                rmin[near] = rn
                best[near] = bn
                tb[near] = tn
                tidx[near] = jn
            term = tb >= 0
            if np.any(term):
                tw = iw[term]
                status[tw] = TERMINATED
                steps[tw] = s
                term_b[tw] = tb[term]
                term_idx[tw] = tidx[term]
            moving = ~term
            if np.any(moving):
                gw = iw[moving]
                if s >= max_steps:
                    status[gw] = CAPPED
                    steps[gw] = s
                else:
                    kg = keys[gw]
                    cz = 1.0 - 2.0 * uniform_np(kg, c)
                    phi = 2.0 * np.pi * uniform_np(kg, c + 1)
                    sz = np.sqrt(np.maximum(0.0, 1.0 - cz * cz))
                    rr = rmin[moving]
                    Xg = Xi[moving]
                    Xg[:, 0] = Xg[:, 0] + rr * (sz * np.cos(phi))
                    Xg[:, 1] = Xg[:, 1] + rr * (sz * np.sin(phi))
                    Xg[:, 2] = Xg[:, 2] + rr * cz
                    X[gw] = Xg
                    survivors.append(gw)
        live = np.sort(np.concatenate(survivors)) if survivors else np.zeros(0, dtype=np.int64)
        s += 1
    return status, steps, term_b, term_idx, X
