"""Numba kernels of the surface ergodic controllers (PC-HEDAC and the eigenbasis SMC).

One control step is :func:`_hedac_run`'s loop body: :func:`_locate` (voxel kNN, tangent plane,
boundary guard), the footprint and incremental source/coefficient update, the field at the
neighbours, :func:`_wls_gradient` (the weighted cubic fit, Eq. 4.28-4.29) and :func:`_advance`.
The pure-numpy twin of one step is :mod:`._numpy_path`.
"""

from __future__ import annotations

import math

import numpy as np

from ..._numba import njit
from ...spatial.voxel import voxel_knn

#: the gradient is evaluated at the agent while it lies within this fraction of the
#: neighbourhood radius from the neighbours' centroid, else at that distance (open boundaries)
_INTERIOR = 0.25


@njit
def _tangent_basis(n, t1, t2):
    ax = 0
    if abs(n[1]) < abs(n[ax]):
        ax = 1
    if abs(n[2]) < abs(n[ax]):
        ax = 2
    for i in range(3):
        t1[i] = -n[ax] * n[i]
    t1[ax] += 1.0
    nt = math.sqrt(t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2])
    for i in range(3):
        t1[i] /= nt
    t2[0] = n[1] * t1[2] - n[2] * t1[1]
    t2[1] = n[2] * t1[0] - n[0] * t1[2]
    t2[2] = n[0] * t1[1] - n[1] * t1[0]


@njit
def _smallest_eigvec(a00, a01, a02, a11, a12, a22, ref, n):
    """Unit eigenvector ``n`` of the smallest eigenvalue of a symmetric 3x3 matrix (closed
    form: trigonometric eigenvalues, eigenvector from the largest cross product of two rows of
    ``A - lam I``), signed to agree with ``ref``. Falls back to LAPACK when degenerate."""
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    qq = (a00 + a11 + a22) / 3.0
    p2 = (a00 - qq) ** 2 + (a11 - qq) ** 2 + (a22 - qq) ** 2 + 2.0 * p1
    ok = False
    if p2 > 0.0:
        p = math.sqrt(p2 / 6.0)
        b00 = (a00 - qq) / p
        b11 = (a11 - qq) / p
        b22 = (a22 - qq) / p
        b01 = a01 / p
        b02 = a02 / p
        b12 = a12 / p
        r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
        if r <= -1.0:
            phi = math.pi / 3.0
        elif r >= 1.0:
            phi = 0.0
        else:
            phi = math.acos(r) / 3.0
        lam = qq + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
        r00 = a00 - lam
        r11 = a11 - lam
        r22 = a22 - lam
        # rows (r00, a01, a02), (a01, r11, a12), (a02, a12, r22)
        c0x = a01 * a12 - a02 * r11
        c0y = a02 * a01 - r00 * a12
        c0z = r00 * r11 - a01 * a01
        c1x = a01 * r22 - a02 * a12
        c1y = a02 * a02 - r00 * r22
        c1z = r00 * a12 - a01 * a02
        c2x = r11 * r22 - a12 * a12
        c2y = a12 * a02 - a01 * r22
        c2z = a01 * a12 - r11 * a02
        n0 = c0x * c0x + c0y * c0y + c0z * c0z
        n1 = c1x * c1x + c1y * c1y + c1z * c1z
        n2 = c2x * c2x + c2y * c2y + c2z * c2z
        best = max(n0, n1, n2)
        if best > 1e-20 * (p * p) ** 2:
            if best == n0:
                vx, vy, vz = c0x, c0y, c0z
            elif best == n1:
                vx, vy, vz = c1x, c1y, c1z
            else:
                vx, vy, vz = c2x, c2y, c2z
            s = 1.0 / math.sqrt(best)
            n[0] = vx * s
            n[1] = vy * s
            n[2] = vz * s
            ok = True
    if not ok:
        A = np.empty((3, 3))
        A[0, 0] = a00
        A[0, 1] = a01
        A[0, 2] = a02
        A[1, 0] = a01
        A[1, 1] = a11
        A[1, 2] = a12
        A[2, 0] = a02
        A[2, 1] = a12
        A[2, 2] = a22
        _, V = np.linalg.eigh(A)
        for i in range(3):
            n[i] = V[i, 0]
        nn = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        for i in range(3):
            n[i] /= nn
    if n[0] * ref[0] + n[1] * ref[1] + n[2] * ref[2] < 0.0:
        for i in range(3):
            n[i] = -n[i]


@njit
def _plane_fit(P, normals, idx, K, xr, n):
    """Centroid ``xr`` and least-squares normal ``n`` of ``P[idx[:K]]``, oriented like the sum
    of the cloud normals of those points."""
    sx = 0.0
    sy = 0.0
    sz = 0.0
    rx = 0.0
    ry = 0.0
    rz = 0.0
    for a in range(K):
        j = idx[a]
        sx += P[j, 0]
        sy += P[j, 1]
        sz += P[j, 2]
        rx += normals[j, 0]
        ry += normals[j, 1]
        rz += normals[j, 2]
    xr[0] = sx / K
    xr[1] = sy / K
    xr[2] = sz / K
    c00 = 0.0
    c01 = 0.0
    c02 = 0.0
    c11 = 0.0
    c12 = 0.0
    c22 = 0.0
    for a in range(K):
        j = idx[a]
        d0 = P[j, 0] - xr[0]
        d1 = P[j, 1] - xr[1]
        d2 = P[j, 2] - xr[2]
        c00 += d0 * d0
        c01 += d0 * d1
        c02 += d0 * d2
        c11 += d1 * d1
        c12 += d1 * d2
        c22 += d2 * d2
    ref = np.empty(3)
    ref[0] = rx
    ref[1] = ry
    ref[2] = rz
    _smallest_eigvec(c00, c01, c02, c11, c12, c22, ref, n)


@njit
def _wls_gradient(xi1, xi2, u, K, G, rhs):
    """(dP/dxi1, dP/dxi2) of the weighted cubic least-squares fit (Eq. 4.28-4.29) at the
    agent (the origin), or, when the agent lies outside its neighbourhood (at an open
    boundary), at the nearest point of the disc of radius ``_INTERIOR rho`` around the
    neighbours' centroid (see :func:`polynomial_gradient`).

    Coordinates are scaled by ``rho = max |xi|`` (conditioning); the 10x10 normal equations
    are solved by Cholesky. ``G`` (10, 10) and ``rhs`` (10,) are scratch buffers.
    """
    rho2 = 0.0
    for a in range(K):
        r2 = xi1[a] * xi1[a] + xi2[a] * xi2[a]
        if r2 > rho2:
            rho2 = r2
    if rho2 <= 0.0:
        return 0.0, 0.0
    rho = math.sqrt(rho2)
    for i in range(10):
        rhs[i] = 0.0
        for j in range(10):
            G[i, j] = 0.0
    m = np.empty(10)
    for a in range(K):
        x = xi1[a] / rho
        y = xi2[a] / rho
        w = math.exp(-(x * x + y * y))
        m[0] = 1.0
        m[1] = x
        m[2] = y
        m[3] = x * x
        m[4] = x * y
        m[5] = y * y
        m[6] = x * x * x
        m[7] = x * x * y
        m[8] = x * y * y
        m[9] = y * y * y
        wu = w * u[a]
        for i in range(10):
            wi = w * m[i]
            rhs[i] += m[i] * wu
            for j in range(i, 10):
                G[i, j] += wi * m[j]
    tr = 0.0
    for i in range(10):
        tr += G[i, i]
    ridge = 1e-13 * tr
    # Cholesky G = L L^T in the lower triangle (G symmetric, upper filled)
    for j in range(10):
        s = G[j, j] + ridge
        for k in range(j):
            s -= G[j, k] * G[j, k]
        if s <= 0.0:
            s = ridge if ridge > 0.0 else 1e-300
        d = math.sqrt(s)
        G[j, j] = d
        for i in range(j + 1, 10):
            t = G[j, i]
            for k in range(j):
                t -= G[i, k] * G[j, k]
            G[i, j] = t / d
    for i in range(10):  # forward: L z = rhs
        t = rhs[i]
        for k in range(i):
            t -= G[i, k] * rhs[k]
        rhs[i] = t / G[i, i]
    for i in range(9, -1, -1):  # backward: L^T a = z
        t = rhs[i]
        for k in range(i + 1, 10):
            t -= G[k, i] * rhs[k]
        rhs[i] = t / G[i, i]
    # evaluation point (scaled): the agent, pulled into the neighbourhood when outside it
    cx = 0.0
    cy = 0.0
    for a in range(K):
        cx += xi1[a]
        cy += xi2[a]
    cx /= K * rho
    cy /= K * rho
    ex = -cx
    ey = -cy
    de = math.sqrt(ex * ex + ey * ey)
    x = 0.0
    y = 0.0
    if de > _INTERIOR:
        x = cx + ex * _INTERIOR / de
        y = cy + ey * _INTERIOR / de
    a = rhs
    gx = a[1] + 2.0 * a[3] * x + a[4] * y + 3.0 * a[6] * x * x + 2.0 * a[7] * x * y + a[8] * y * y
    gy = a[2] + a[4] * x + 2.0 * a[5] * y + a[7] * x * x + 2.0 * a[8] * x * y + 3.0 * a[9] * y * y
    return gx / rho, gy / rho


@njit
def _hull_guard(P, idx, Kp, xpar, t1, t2, v, out_dir):
    """Open-boundary test and guard from the tangent-plane geometry (Sec. 2.3.1).

    The ``Kp`` nearest neighbours are projected on the tangent plane around the projected
    agent ``xpar`` and sorted by angle. The agent lies outside their convex hull exactly when
    the largest angular gap between consecutive neighbours exceeds ``pi`` (all neighbours in
    one open half-plane): it has then left the sampled surface through an open boundary. It
    is moved back to the nearest point of the chord between the two neighbours that bound
    the gap (a segment inside the hull, i.e. on the sampled side of the local rim), and the
    outward component of ``v`` (outward = from that chord point to the agent) is reflected:
    the agent keeps its speed and turns back inward. Scale-free: no spacing enters, so sparse but sampled
    regions are never mistaken for a boundary. Returns 1 if it acted (``out_dir`` = the
    outward unit direction), else 0.
    """
    px = np.empty(Kp)
    py = np.empty(Kp)
    ang = np.empty(Kp)
    keep = np.empty(Kp, dtype=np.int64)
    rho2 = 0.0
    for a in range(Kp):
        j = idx[a]
        dx = P[j, 0] - xpar[0]
        dy = P[j, 1] - xpar[1]
        dz = P[j, 2] - xpar[2]
        px[a] = dx * t1[0] + dy * t1[1] + dz * t1[2]
        py[a] = dx * t2[0] + dy * t2[1] + dz * t2[2]
        rr = px[a] * px[a] + py[a] * py[a]
        if rr > rho2:
            rho2 = rr
    m = 0
    for a in range(Kp):  # a neighbour at the agent itself has no direction
        if px[a] * px[a] + py[a] * py[a] > 1e-20 * rho2:
            ang[m] = math.atan2(py[a], px[a])
            keep[m] = a
            m += 1
    if m < 3:
        return 0
    order = np.argsort(ang[:m])
    ia = order[m - 1]
    ic = order[0]
    best = ang[ic] + 2.0 * math.pi - ang[ia]
    for i in range(1, m):
        g = ang[order[i]] - ang[order[i - 1]]
        if g > best:
            best = g
            ia = order[i - 1]
            ic = order[i]
    if best <= math.pi:
        return 0
    ax = px[keep[ia]]
    ay = py[keep[ia]]
    ex = px[keep[ic]] - ax
    ey = py[keep[ic]] - ay
    L2 = ex * ex + ey * ey
    t = 0.0
    if L2 > 0.0:
        t = min(max(-(ax * ex + ay * ey) / L2, 0.0), 1.0)
    sx = ax + t * ex
    sy = ay + t * ey
    ds = math.sqrt(sx * sx + sy * sy)
    if ds > 0.0:
        ux = -sx / ds
        uy = -sy / ds
    else:  # on the chord already: outward = the gap's bisector
        th = ang[ia] + 0.5 * best
        ux = math.cos(th)
        uy = math.sin(th)
    for i in range(3):
        xpar[i] += sx * t1[i] + sy * t2[i]
        out_dir[i] = ux * t1[i] + uy * t2[i]
    vu = v[0] * out_dir[0] + v[1] * out_dir[1] + v[2] * out_dir[2]
    if vu > 0.0:
        for i in range(3):
            v[i] -= 2.0 * vu * out_dir[i]
    return 1


@njit
def _locate(x, v, K, Kp, P, normals, cell_start, cell_pts, origin, cs, dims, max_offset,
            cand_d2, cand_idx, warm, idx, d2, xr, n, t1, t2, xpar, out_dir, spacing, hole_factor):
    """``K`` neighbours, tangent plane of the nearest ``Kp`` (Eq. 4.18 projection) and the
    open-boundary guard (:func:`_hull_guard`), then the hole leash: the agent may be at most
    ``hole_factor`` local spacings (the mean of ``spacing``, the points' nearest-neighbour
    distances, over the ``Kp`` neighbours) from the nearest point, else it is pulled back to
    that distance (a notch or a gap inside its neighbours' hull); with ``max_offset > 0`` the
    bound is at most ``max_offset`` [m]. Updates ``v`` in place (outward component reflected
    when guarded); returns 1 if a guard acted, and then ``out_dir`` holds the outward unit
    direction."""
    voxel_knn(x, K, Kp, P, cell_start, cell_pts, origin, cs, dims, cand_d2, cand_idx, idx, d2, warm)
    _plane_fit(P, normals, idx, Kp, xr, n)
    off = (x[0] - xr[0]) * n[0] + (x[1] - xr[1]) * n[1] + (x[2] - xr[2]) * n[2]
    for i in range(3):
        xpar[i] = x[i] - off * n[i]
    _tangent_basis(n, t1, t2)
    guarded = _hull_guard(P, idx, Kp, xpar, t1, t2, v, out_dir)
    # distances from the projected agent; nearest neighbour for the hole leash
    jmin = 0
    dmin = np.inf
    for a in range(K):
        j = idx[a]
        dx = P[j, 0] - xpar[0]
        dy = P[j, 1] - xpar[1]
        dz = P[j, 2] - xpar[2]
        dd = dx * dx + dy * dy + dz * dz
        d2[a] = dd
        if dd < dmin:
            dmin = dd
            jmin = idx[a]
    bound = np.inf
    if hole_factor > 0.0:
        sl = 0.0
        for a in range(Kp):
            sl += spacing[idx[a]]
        bound = hole_factor * sl / Kp
    if max_offset > 0.0 and max_offset < bound:
        bound = max_offset
    if dmin > bound * bound:
        dist = math.sqrt(dmin)
        f = bound / dist
        u0 = (xpar[0] - P[jmin, 0]) / dist
        u1 = (xpar[1] - P[jmin, 1]) / dist
        u2 = (xpar[2] - P[jmin, 2]) / dist
        for i in range(3):
            xpar[i] = P[jmin, i] + (xpar[i] - P[jmin, i]) * f
        vu = v[0] * u0 + v[1] * u1 + v[2] * u2
        if vu > 0:
            v[0] -= 2.0 * vu * u0
            v[1] -= 2.0 * vu * u1
            v[2] -= 2.0 * vu * u2
        out_dir[0] = u0
        out_dir[1] = u1
        out_dir[2] = u2
        for a in range(K):
            j = idx[a]
            dx = P[j, 0] - xpar[0]
            dy = P[j, 1] - xpar[1]
            dz = P[j, 2] - xpar[2]
            d2[a] = dx * dx + dy * dy + dz * dz
        guarded = 1
    return guarded




@njit
def _wall_command(g, v, out_dir):
    """Command at an open boundary (outward unit ``out_dir``): the outward part of ``g`` is
    removed. When the wall takes most of it (the command meets the wall at more than 45
    degrees), the small along-wall remainder is unreliable (its sign flips with noise, and a
    field maximum beyond the wall would pin the agent there); the agent then follows the wall
    in its current direction of motion, with the command's magnitude (a wall follower, like a
    bug algorithm). ``v`` has no outward part here (the guard reflected it)."""
    go = g[0] * out_dir[0] + g[1] * out_dir[1] + g[2] * out_dir[2]
    if go <= 0.0:
        return
    for i in range(3):
        g[i] -= go * out_dir[i]
    gt = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
    vs = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if gt < go and vs > 0.0:
        f = math.sqrt(gt * gt + go * go) / vs
        for i in range(3):
            g[i] = v[i] * f


@njit
def _advance(xpar, v, g, n, dt, gain, damping, vmax, x_out):
    """Semi-implicit Euler of ``dv/dt = gain g - damping v`` (unit mass), tangent, |v| <= vmax."""
    for i in range(3):
        v[i] = v[i] + dt * (gain * g[i] - damping * v[i])
    vn = v[0] * n[0] + v[1] * n[1] + v[2] * n[2]
    for i in range(3):
        v[i] -= vn * n[i]
    sp = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if sp > vmax:
        f = vmax / sp
        for i in range(3):
            v[i] *= f
    for i in range(3):
        x_out[i] = xpar[i] + dt * v[i]


@njit
def _metric_nb(pq, cov, m):
    """Normalised ergodicity (Eq. 3.14) with target probability masses ``pq`` (sum 1) and the
    coverage turned into probability masses ``cov m / sum(cov m)``."""
    tot = 0.0
    for i in range(cov.shape[0]):
        tot += m[i] * cov[i]
    num = 0.0
    for i in range(cov.shape[0]):
        d = pq[i] - (m[i] * cov[i] / tot if tot > 0.0 else 0.0)
        if d > 0:
            num += d * d
    return math.sqrt(num)


@njit
def _hedac_run(n_steps, mode, x, v, Kg, Kf, P, normals, cell_start, cell_pts, origin, cs, dims, warm,
               Phi, decay, mass, q, p, s, c, tcoef, acc, fparams, metric_every, step0, qbar,
               traj, nrm_out, grad_out, metric_out, spacing):
    """``n_steps`` control steps of a spectral surface controller. ``fparams`` =
    (r_a, dt, gain, damping, vmax, max_offset, coverage_rate, normalize, resync_ratio, source,
    hole_factor); ``spacing`` (N,) the points' nearest-neighbour distances [m]
    with source 0: ``q exp(-p)`` (Eq. 2.27), 1: the normalised residual ``q / Q - p / P``.

    ``mode`` 0: PC-HEDAC with incremental coefficients (see the module docstring); 1: PC-HEDAC
    with the full spectral step every step (``Phi (decay * Phi^T M s)``, the naive baseline);
    2: spectral multiscale coverage in the Laplacian eigenbasis: ``c`` accumulates the
    coefficients ``Phi^T M p`` of the (linear) coverage, ``acc[1]`` its mass, and the agent
    ascends ``u = Phi (decay * (tcoef - c / acc[1]))`` (``decay`` = the SMC weights,
    ``tcoef`` the target's coefficients), i.e. descends the spectral ergodic metric. The
    residual source of PC-HEDAC runs in mode 2 (incremental, ``decay`` = the heat filter) or in
    mode 1 with source 1 (``c = Phi^T M p`` and the whole field recomputed every step).

    ``acc`` = (sum of |m_j ds_j| since the last exact resynchronisation, current source mass
    sum(m s) (the coverage mass sum(m p) in mode 2 and for source 1), resynchronisations done):
    the running sum ``c`` carries an absolute round-off of about ``eps * acc[0]``, so ``c`` is
    recomputed exactly whenever ``acc[0]`` exceeds ``resync_ratio * acc[1]`` (relative error ~
    ``eps * resync_ratio``). Returns guard activations."""
    r_a = fparams[0]
    dt = fparams[1]
    gain = fparams[2]
    damping = fparams[3]
    vmax = fparams[4]
    max_offset = fparams[5]
    rate = fparams[6]
    normalize = fparams[7] > 0.5
    resync_ratio = fparams[8]
    kind = int(fparams[9])
    hole_factor = fparams[10]
    N = P.shape[0]
    k = Phi.shape[1]
    K = max(Kg, Kf)
    cand_d2 = np.empty(N)
    cand_idx = np.empty(N, dtype=np.int64)
    idx = np.empty(K, dtype=np.int64)
    d2 = np.empty(K)
    xr = np.empty(3)
    n = np.empty(3)
    t1 = np.empty(3)
    t2 = np.empty(3)
    xpar = np.empty(3)
    xi1 = np.empty(K)
    xi2 = np.empty(K)
    u = np.empty(K)
    G = np.empty((10, 10))
    rhs = np.empty(10)
    ufull_tmp = np.empty(N)
    out_dir = np.zeros(3)
    g = np.empty(3)
    dc = np.empty(k)
    guards = 0
    for step in range(n_steps):
        gd = _locate(x, v, K, Kg, P, normals, cell_start, cell_pts, origin, cs, dims, max_offset,
                     cand_d2, cand_idx, warm, idx, d2, xr, n, t1, t2, xpar, out_dir, spacing, hole_factor)
        guards += gd
        # coverage (Eq. 4.20-4.21) and incremental source / coefficient update
        for a in range(Kf):
            j = idx[a]
            dp = rate * math.exp(-d2[a] / r_a)
            p[j] += dp
            if mode == 2 or kind == 1:
                dm = mass[j] * dp
                acc[1] += dm
                if mode == 2:
                    for l in range(k):
                        c[l] += dm * Phi[j, l]
            elif mode == 0:
                s_new = q[j] * math.exp(-p[j])
                ds = mass[j] * (s_new - s[j])
                s[j] = s_new
                if ds != 0.0:
                    acc[0] += abs(ds)
                    acc[1] += ds
                    for l in range(k):
                        c[l] += ds * Phi[j, l]
        if mode == 0 and acc[0] > resync_ratio * acc[1]:
            tot = 0.0
            for i in range(N):
                dc[0] = mass[i] * s[i]
                tot += dc[0]
                ufull_tmp[i] = dc[0]
            c[:] = np.dot(Phi.T, ufull_tmp)
            acc[0] = 0.0
            acc[1] = tot
            acc[2] += 1.0
        if mode == 1:
            tot = 0.0
            for i in range(N):
                if kind == 1:
                    ufull_tmp[i] = mass[i] * p[i]
                else:
                    s[i] = q[i] * math.exp(-p[i])
                    ufull_tmp[i] = mass[i] * s[i]
                tot += ufull_tmp[i]
            c[:] = np.dot(Phi.T, ufull_tmp)
            if kind == 1:
                acc[1] = tot
                inv = 1.0 / tot if tot > 0.0 else 0.0
                for l in range(k):
                    dc[l] = decay[l] * (tcoef[l] - c[l] * inv)
            else:
                for l in range(k):
                    dc[l] = decay[l] * c[l]
            ufull = np.dot(Phi, dc)
            for a in range(Kg):
                u[a] = ufull[idx[a]]
        else:
            if mode == 2:
                inv = 1.0 / acc[1] if acc[1] > 0.0 else 0.0
                for l in range(k):
                    dc[l] = decay[l] * (tcoef[l] - c[l] * inv)
            else:
                for l in range(k):
                    dc[l] = decay[l] * c[l]
            for a in range(Kg):
                j = idx[a]
                val = 0.0
                for l in range(k):
                    val += Phi[j, l] * dc[l]
                u[a] = val
        # tangent coordinates (Eq. 4.19) and polynomial gradient (Eq. 4.28-4.30)
        for a in range(Kg):
            j = idx[a]
            dx = P[j, 0] - xpar[0]
            dy = P[j, 1] - xpar[1]
            dz = P[j, 2] - xpar[2]
            xi1[a] = dx * t1[0] + dy * t1[1] + dz * t1[2]
            xi2[a] = dx * t2[0] + dy * t2[1] + dz * t2[2]
        g1, g2 = _wls_gradient(xi1, xi2, u, Kg, G, rhs)
        for i in range(3):
            g[i] = g1 * t1[i] + g2 * t2[i]
        for i in range(3):
            traj[step, i] = xpar[i]
            nrm_out[step, i] = n[i]
            grad_out[step, i] = g[i]
        if gd:  # at an open boundary: no command through it, slide along it
            _wall_command(g, v, out_dir)
        if normalize:
            gn = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
            if gn > 0.0:
                for i in range(3):
                    g[i] /= gn
        _advance(xpar, v, g, n, dt, gain, damping, vmax, x)
        if metric_every > 0 and (step0 + step + 1) % metric_every == 0:
            metric_out[(step0 + step + 1) // metric_every - 1] = _metric_nb(qbar, p, mass)
    return guards

