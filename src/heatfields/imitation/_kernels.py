"""Compiled kernels of the imitation pipeline (numba through :func:`heatfields._numba.njit`).

Poses are passed split into positions ``(n, 3)`` and rotations ``(n, 3, 3)``. The SE(3)
product kernel is ``exp(-|p1 - p2|^2 / (4 tau)) * k_SO3(c)`` with
``c = (tr(R1^T R2) - 1) / 2``; ``k_SO3`` (:class:`heatfields.lie.SO3HeatKernel`, normalised at
the identity) is read from a cubic Hermite table in ``c`` (:func:`so3_table`, 4096 intervals:
relative error ~1e-9 at ``tau_rot = 0.01``), which makes its cost independent of ``l_max``. Pure-numpy twins of
every function live in :mod:`heatfields.imitation.controller` and
:mod:`heatfields.imitation.target` and are tested against these.
"""

from __future__ import annotations

import numpy as np

from .._numba import njit
from ..lie.so3 import so3_series_coefficients


@njit
def _hat(w, K):
    K[0, 0] = 0.0
    K[0, 1] = -w[2]
    K[0, 2] = w[1]
    K[1, 0] = w[2]
    K[1, 1] = 0.0
    K[1, 2] = -w[0]
    K[2, 0] = -w[1]
    K[2, 1] = w[0]
    K[2, 2] = 0.0


@njit(inline="always")
def _mm3(A, B):
    """3x3 product without BLAS (tiny matrices)."""
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return C


@njit
def se3_exp_parts(xi, R, p):
    """Exp of the twist ``xi = (v, w)``: rotation into ``R`` (3, 3), translation into ``p`` (3,)."""
    w = xi[3:]
    theta = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    A, B, C, _, _ = so3_series_coefficients(theta)
    K = np.empty((3, 3))
    _hat(w, K)
    K2 = _mm3(K, K)
    J = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            e = 1.0 if i == j else 0.0
            R[i, j] = e + A * K[i, j] + B * K2[i, j]
            J[i, j] = e + B * K[i, j] + C * K2[i, j]
    for i in range(3):
        p[i] = J[i, 0] * xi[0] + J[i, 1] * xi[1] + J[i, 2] * xi[2]


@njit
def se3_right_jacobian(xi, out):
    """SE(3) right Jacobian (v, omega ordering) ``J_r(xi) = J_l(-xi)`` into ``out`` (6, 6)."""
    v = -xi[:3]
    w = -xi[3:]
    theta = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    _, B, C, c2, c3 = so3_series_coefficients(theta)
    W = np.empty((3, 3))
    V = np.empty((3, 3))
    _hat(w, W)
    _hat(v, V)
    W2 = _mm3(W, W)
    WV = _mm3(W, V)
    VW = _mm3(V, W)
    WVW = _mm3(WV, W)
    WWV = _mm3(W, WV)
    VWW = _mm3(VW, W)
    WVWW = _mm3(WVW, W)
    WWVW = _mm3(W, WVW)
    Q = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            Q[i, j] = (0.5 * V[i, j] + C * (WV[i, j] + VW[i, j] + WVW[i, j])
                       + c2 * (WWV[i, j] + VWW[i, j] - 3.0 * WVW[i, j]) + c3 * (WVWW[i, j] + WWVW[i, j]))
    for i in range(6):
        for j in range(6):
            out[i, j] = 0.0
    for i in range(3):
        for j in range(3):
            e = 1.0 if i == j else 0.0
            jl = e + B * W[i, j] + C * W2[i, j]
            out[i, j] = jl
            out[3 + i, 3 + j] = jl
            out[i, 3 + j] = Q[i, j]


def so3_table(so3_kernel, n: int = 4096) -> np.ndarray:
    """Table ``(n + 1, 2)`` of the SO(3) kernel value and ``dk/dc`` at ``c = -1 + 2 i / n`` for
    :func:`_so3_eval` (cubic Hermite interpolation; exact at the nodes, its derivative is the
    derivative of the interpolant, so gradients stay consistent with values). Cached on the
    kernel object (its coefficients are frozen)."""
    cache = so3_kernel.__dict__.setdefault("_hermite_tables", {})
    if n not in cache:
        c = np.linspace(-1.0, 1.0, n + 1)
        f, df = so3_kernel._value_slope_cos(c)
        tab = np.ascontiguousarray(np.stack([f, df], axis=1))
        tab.setflags(write=False)
        cache[n] = tab
    return cache[n]


@njit(inline="always")
def _so3_eval(c, tab):
    """SO(3) kernel ``k(c)`` and ``dk/dc`` by cubic Hermite interpolation of ``tab``."""
    n = tab.shape[0] - 1
    h = 2.0 / n
    x = (c + 1.0) / h
    if x <= 0.0:
        i = 0
        t = 0.0
    elif x >= n:
        i = n - 1
        t = 1.0
    else:
        i = int(x)
        if i >= n:
            i = n - 1
        t = x - i
    f0 = tab[i, 0]
    d0 = tab[i, 1] * h
    f1 = tab[i + 1, 0]
    d1 = tab[i + 1, 1] * h
    t2 = t * t
    t3 = t2 * t
    f = (2.0 * t3 - 3.0 * t2 + 1.0) * f0 + (t3 - 2.0 * t2 + t) * d0 + (3.0 * t2 - 2.0 * t3) * f1 + (t3 - t2) * d1
    df = ((6.0 * t2 - 6.0 * t) * f0 + (3.0 * t2 - 4.0 * t + 1.0) * d0 + (6.0 * t - 6.0 * t2) * f1
          + (3.0 * t2 - 2.0 * t) * d1) / h
    return f, df


@njit(inline="always")
def _relative_rotation(R1, i, R2, j):
    """``(c, w0, w1, w2)`` of ``R12 = R1[i]^T R2[j]``: ``c = (tr R12 - 1) / 2`` (the cosine of the
    relative angle, argument of the SO(3) kernel) and the axial vector of ``R12 - R12^T``,
    ``(a21 - a12, a02 - a20, a10 - a01)`` (its derivative direction, body frame of ``R1[i]``)."""
    tr = 0.0
    a01 = 0.0
    a10 = 0.0
    a02 = 0.0
    a20 = 0.0
    a12 = 0.0
    a21 = 0.0
    for k in range(3):
        x0 = R1[i, k, 0]
        x1 = R1[i, k, 1]
        x2 = R1[i, k, 2]
        y0 = R2[j, k, 0]
        y1 = R2[j, k, 1]
        y2 = R2[j, k, 2]
        tr += x0 * y0 + x1 * y1 + x2 * y2
        a01 += x0 * y1
        a10 += x1 * y0
        a02 += x0 * y2
        a20 += x2 * y0
        a12 += x1 * y2
        a21 += x2 * y1
    return 0.5 * (tr - 1.0), a21 - a12, a02 - a20, a10 - a01


@njit(inline="always")
def _pair(P1, R1, i, P2, R2, j, inv4tau, tab, use_rot, G, gi, scale):
    """Kernel value ``k(X1_i, X2_j)``; adds ``scale * d k / d xi`` (body twist of ``X1_i``) into
    ``G[gi, :]`` when ``scale != 0``. Poses are rows ``P[i]`` (positions) and ``R[i]`` (rotations)."""
    d0 = P1[i, 0] - P2[j, 0]
    d1 = P1[i, 1] - P2[j, 1]
    d2 = P1[i, 2] - P2[j, 2]
    kt = np.exp(-(d0 * d0 + d1 * d1 + d2 * d2) * inv4tau)
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    kr = 1.0
    dkr = 0.0
    if use_rot:
        c, w0, w1, w2 = _relative_rotation(R1, i, R2, j)
        kr, dkr = _so3_eval(c, tab)
    k = kt * kr
    if scale != 0.0:
        s = -2.0 * inv4tau * k * scale  # d/dp1 = -k (p1 - p2) / (2 tau)
        gx = s * d0
        gy = s * d1
        gz = s * d2
        # body-frame linear gradient R1^T g
        G[gi, 0] += R1[i, 0, 0] * gx + R1[i, 1, 0] * gy + R1[i, 2, 0] * gz
        G[gi, 1] += R1[i, 0, 1] * gx + R1[i, 1, 1] * gy + R1[i, 2, 1] * gz
        G[gi, 2] += R1[i, 0, 2] * gx + R1[i, 1, 2] * gy + R1[i, 2, 2] * gz
        if use_rot:
            r = 0.5 * kt * dkr * scale
            G[gi, 3] += r * w0
            G[gi, 4] += r * w1
            G[gi, 5] += r * w2
    return k


@njit
def _sum_pairs(P, R, h, Bp, BR, bw, n, inv4tau, tab, use_rot, G, scale):
    """``sum_j bw_j k(X_h, B_j)`` over ``j < n``; adds ``scale * bw_j * d k / d xi_h`` into ``G[h]``.

    The loop is written out (no per-pair call) so that the compiler keeps everything in
    registers; the rotational factor is evaluated only when ``use_rot``.
    """
    px, py, pz = P[h, 0], P[h, 1], P[h, 2]
    total = 0.0
    gx = 0.0
    gy = 0.0
    gz = 0.0
    r0 = 0.0
    r1 = 0.0
    r2 = 0.0
    if not use_rot:
        for j in range(n):
            d0 = px - Bp[j, 0]
            d1 = py - Bp[j, 1]
            d2 = pz - Bp[j, 2]
            k = bw[j] * np.exp(-(d0 * d0 + d1 * d1 + d2 * d2) * inv4tau)
            total += k
            gx += k * d0
            gy += k * d1
            gz += k * d2
    else:
        for j in range(n):
            d0 = px - Bp[j, 0]
            d1 = py - Bp[j, 1]
            d2 = pz - Bp[j, 2]
            kt = bw[j] * np.exp(-(d0 * d0 + d1 * d1 + d2 * d2) * inv4tau)
            if kt < 1e-300:
                continue
            c, w0, w1, w2 = _relative_rotation(R, h, BR, j)
            kr, dkr = _so3_eval(c, tab)
            k = kt * kr
            total += k
            gx += k * d0
            gy += k * d1
            gz += k * d2
            r = 0.5 * kt * dkr
            r0 += r * w0
            r1 += r * w1
            r2 += r * w2
    if scale != 0.0:
        c = -2.0 * inv4tau * scale
        gx *= c
        gy *= c
        gz *= c
        G[h, 0] += R[h, 0, 0] * gx + R[h, 1, 0] * gy + R[h, 2, 0] * gz
        G[h, 1] += R[h, 0, 1] * gx + R[h, 1, 1] * gy + R[h, 2, 1] * gz
        G[h, 2] += R[h, 0, 2] * gx + R[h, 1, 2] * gy + R[h, 2, 2] * gz
        if use_rot:
            G[h, 3] += scale * r0
            G[h, 4] += scale * r1
            G[h, 5] += scale * r2
    return total


@njit
def rollout(X0p, X0R, U, dt, P, R, E_R, E_p):
    """Exp-map integrator (Eq. 5.10): ``X_{h+1} = X_h Exp(u_h dt)``; fills ``P (H+1, 3)``, ``R (H+1, 3, 3)``
    and the step transforms ``E_R (H, 3, 3)``, ``E_p (H, 3)``."""
    H = U.shape[0]
    P[0] = X0p
    R[0] = X0R
    xi = np.empty(6)
    for h in range(H):
        for i in range(6):
            xi[i] = U[h, i] * dt
        se3_exp_parts(xi, E_R[h], E_p[h])
        for i in range(3):
            for j in range(3):
                R[h + 1, i, j] = R[h, i, 0] * E_R[h, 0, j] + R[h, i, 1] * E_R[h, 1, j] + R[h, i, 2] * E_R[h, 2, j]
            P[h + 1, i] = P[h, i] + R[h, i, 0] * E_p[h, 0] + R[h, i, 1] * E_p[h, 1] + R[h, i, 2] * E_p[h, 2]


@njit
def mmd_objective(X0p, X0R, U, dt, Qp, QR, qw, Mp, MR, mw, n_mem, inv4tau, tab, use_rot,
                  w_self, w_mem, w_ctrl, union, grad):
    """Receding-horizon objective (Eq. 5.11-5.12) and its gradient w.r.t. ``U`` (H, 6) into ``grad``.

    ``J = w_self/H^2 sum_{h,k} k(X_h, X_k) - 2/(H M) sum_{h,j} qw_j k(X_h, q_j)
         + 2 w_mem/(H T) sum_{h,l} mw_l k(X_h, m_l) + w_ctrl sum_h |u_h|^2`` over ``h = 1..H``,
    ``T = n_mem`` filled memory slots (``union=False``, Eq. 5.12), or with the weights
    ``w_self/n^2``, ``2/(n M)``, ``2 w_mem/n^2``, ``n = H + T`` (``union=True``: the MMD of the
    union of plan and memory with uniform weights). ``qw`` / ``mw`` are constant factors (the rotational
    kernel when ``use_rot`` is False and rotations are frozen; ones otherwise).
    Returns ``J``.
    """
    H = U.shape[0]
    M = Qp.shape[0]
    P = np.empty((H + 1, 3))
    R = np.empty((H + 1, 3, 3))
    E_R = np.empty((H, 3, 3))
    E_p = np.empty((H, 3))
    rollout(X0p, X0R, U, dt, P, R, E_R, E_p)
    if union:
        # MMD^2 of the union X u M against Q with uniform weights 1/(H + T) (constants dropped)
        nn = H + n_mem
        a_self = w_self / (nn * nn)
        a_tgt = 2.0 / (nn * M)
        a_mem = 2.0 * w_mem / (nn * nn)
    else:
        # Eq. 5.12 as written in the thesis
        a_self = w_self / (H * H)
        a_tgt = 2.0 / (H * M)
        a_mem = 2.0 * w_mem / (H * n_mem) if n_mem > 0 else 0.0
    G = np.zeros((H + 1, 6))
    J = 0.0
    for h in range(1, H + 1):
        J += a_self  # k(X_h, X_h) = 1
        for k in range(h + 1, H + 1):
            # symmetric pair: value twice, gradient on both ends
            val = _pair(P, R, h, P, R, k, inv4tau, tab, use_rot, G, h, 2.0 * a_self)
            _pair(P, R, k, P, R, h, inv4tau, tab, use_rot, G, k, 2.0 * a_self)
            J += 2.0 * a_self * val
        J -= a_tgt * _sum_pairs(P, R, h, Qp, QR, qw, M, inv4tau, tab, use_rot, G, -a_tgt)
        if n_mem > 0:
            J += a_mem * _sum_pairs(P, R, h, Mp, MR, mw, n_mem, inv4tau, tab, use_rot, G, a_mem)
    # adjoint pass: lambda_h = G_h + Ad_{E_h^-1}^T lambda_{h+1}
    lam = np.zeros(6)
    for i in range(6):
        lam[i] = G[H, i]
    Jr = np.empty((6, 6))
    xi = np.empty(6)
    for h in range(H - 1, -1, -1):
        # d J / d u_h = dt J_r(u_h dt)^T lambda_{h+1} + 2 w_ctrl u_h
        for i in range(6):
            xi[i] = U[h, i] * dt
        se3_right_jacobian(xi, Jr)
        for i in range(6):
            s = 0.0
            for k in range(6):
                s += Jr[k, i] * lam[k]
            grad[h, i] = dt * s + 2.0 * w_ctrl * U[h, i]
            J += w_ctrl * U[h, i] * U[h, i]
        if h >= 1:
            # lambda_h = G_h + [[E_R, 0], [p^ E_R, E_R]] lambda_{h+1}
            lv = np.empty(3)
            lw = np.empty(3)
            for i in range(3):
                lv[i] = E_R[h, i, 0] * lam[0] + E_R[h, i, 1] * lam[1] + E_R[h, i, 2] * lam[2]
                lw[i] = E_R[h, i, 0] * lam[3] + E_R[h, i, 1] * lam[4] + E_R[h, i, 2] * lam[5]
            ep0, ep1, ep2 = E_p[h, 0], E_p[h, 1], E_p[h, 2]
            cx = ep1 * lv[2] - ep2 * lv[1]
            cy = ep2 * lv[0] - ep0 * lv[2]
            cz = ep0 * lv[1] - ep1 * lv[0]
            lam[0] = G[h, 0] + lv[0]
            lam[1] = G[h, 1] + lv[1]
            lam[2] = G[h, 2] + lv[2]
            lam[3] = G[h, 3] + lw[0] + cx
            lam[4] = G[h, 4] + lw[1] + cy
            lam[5] = G[h, 5] + lw[2] + cz
    return J


@njit
def kernel_mean(Ap, AR, Bp, BR, bw, inv4tau, tab, use_rot):
    """``1/(|A||B|) sum_{a,b} bw_b k(A_a, B_b)`` (``bw`` constant weights on B)."""
    na, nb = Ap.shape[0], Bp.shape[0]
    g = np.zeros((1, 6))
    s = 0.0
    for i in range(na):
        s += _sum_pairs(Ap, AR, i, Bp, BR, bw, nb, inv4tau, tab, use_rot, g, 0.0)
    return s / (na * nb)


@njit
def kernel_row_means(Ap, AR, n, Bp, BR, inv4tau, tab, use_rot, out):
    """``out[i] = 1/|B| sum_b k(A_i, B_b)`` for the first ``n`` rows of ``A``."""
    nb_ = Bp.shape[0]
    g = np.zeros((1, 6))
    ones = np.ones(nb_)
    for i in range(n):
        out[i] = _sum_pairs(Ap, AR, i, Bp, BR, ones, nb_, inv4tau, tab, use_rot, g, 0.0) / nb_


@njit
def score_and_projection(Qp, QR, Cp, CR, inv4tau, tab, use_rot, score, nearest):
    """Heat-kernel score (Eq. 5.5) of each particle against the chunk points, plus the index of
    the nearest chunk point (by position) used for the local tangent (Eq. 5.6).

    ``score`` (M, 6) receives ``(grad_p log p [world], grad_rot log p [body])``. Translation
    weights are shifted by the smallest squared distance per particle (cancels in the ratio)
    so that far particles never divide 0 by 0; truncation noise of the SO(3) series below 0 is
    clipped to 0.
    """
    M, C = Qp.shape[0], Cp.shape[0]
    d2 = np.empty(C)
    for j in range(M):
        best = 1e300
        ib = 0
        for c in range(C):
            a0 = Qp[j, 0] - Cp[c, 0]
            a1 = Qp[j, 1] - Cp[c, 1]
            a2 = Qp[j, 2] - Cp[c, 2]
            d2[c] = a0 * a0 + a1 * a1 + a2 * a2
            if d2[c] < best:
                best = d2[c]
                ib = c
        nearest[j] = ib
        wsum = 0.0
        gx = gy = gz = 0.0  # world-frame translational score
        r0 = r1 = r2 = 0.0  # body-frame rotational score
        for c in range(C):
            kt = np.exp(-(d2[c] - best) * inv4tau)
            kr = 1.0
            if use_rot and kt > 1e-300:
                cosang, w0, w1, w2 = _relative_rotation(QR, j, CR, c)
                kr, dkr = _so3_eval(cosang, tab)
                if kr < 0.0:
                    kr = 0.0
                    dkr = 0.0
                r = 0.5 * kt * dkr
                r0 += r * w0
                r1 += r * w1
                r2 += r * w2
            w = kt * kr
            wsum += w
            gx -= w * (Qp[j, 0] - Cp[c, 0])
            gy -= w * (Qp[j, 1] - Cp[c, 1])
            gz -= w * (Qp[j, 2] - Cp[c, 2])
        if wsum > 0.0:
            s = 2.0 * inv4tau / wsum  # 1 / (2 tau)
            score[j, 0] = gx * s
            score[j, 1] = gy * s
            score[j, 2] = gz * s
            score[j, 3] = r0 / wsum
            score[j, 4] = r1 / wsum
            score[j, 5] = r2 / wsum
        else:
            for i in range(6):
                score[j, i] = 0.0


@njit
def _objective_active(x, active, U, X0p, X0R, dt, Qp, QR, qw, Mp, MR, mw, n_mem, inv4tau, tab, use_rot,
                      w_self, w_mem, w_ctrl, union, gfull, g):
    H = U.shape[0]
    na = active.shape[0]
    for h in range(H):
        for a in range(na):
            U[h, active[a]] = x[h * na + a]
    J = mmd_objective(X0p, X0R, U, dt, Qp, QR, qw, Mp, MR, mw, n_mem, inv4tau, tab, use_rot,
                      w_self, w_mem, w_ctrl, union, gfull)
    for h in range(H):
        for a in range(na):
            g[h * na + a] = gfull[h, active[a]]
    return J


@njit
def _project(x, active, H, vmax, wmax):
    """Project in place onto ``|v_h| <= vmax`` and ``|omega_h| <= wmax`` (norms over the active
    components of each step's linear / angular part)."""
    na = active.shape[0]
    for h in range(H):
        sv = 0.0
        sw = 0.0
        for a in range(na):
            v = x[h * na + a]
            if active[a] < 3:
                sv += v * v
            else:
                sw += v * v
        fv = 1.0
        fw = 1.0
        if sv > vmax * vmax:
            fv = vmax / np.sqrt(sv)
        if sw > wmax * wmax:
            fw = wmax / np.sqrt(sw)
        if fv != 1.0 or fw != 1.0:
            for a in range(na):
                if active[a] < 3:
                    x[h * na + a] *= fv
                else:
                    x[h * na + a] *= fw


@njit
def plan_lbfgs(X0p, X0R, U0, active, vmax, wmax, dt, Qp, QR, qw, Mp, MR, mw, n_mem, inv4tau, tab, use_rot,
               w_self, w_mem, w_ctrl, union, max_iter, U_out):
    """Minimise :func:`mmd_objective` over the active twist components subject to the speed
    limits ``|v_h| <= vmax``, ``|omega_h| <= wmax`` (a product of balls).

    Projected L-BFGS (memory 6): the L-BFGS direction is followed along the projection arc
    ``P(x + a d)`` with Armijo backtracking; if that fails to decrease, projected steepest
    descent is tried and the curvature pairs are dropped. Starts from ``U0`` (warm start,
    projected). Writes the solution into ``U_out`` (H, 6); returns ``(J, iterations, evaluations)``.
    """
    H = U0.shape[0]
    na = active.shape[0]
    n = H * na
    m = 6
    U = np.zeros((H, 6))
    x = np.empty(n)
    for h in range(H):
        for a in range(na):
            x[h * na + a] = U0[h, active[a]]
    _project(x, active, H, vmax, wmax)
    gfull = np.zeros((H, 6))
    g = np.empty(n)
    J = _objective_active(x, active, U, X0p, X0R, dt, Qp, QR, qw, Mp, MR, mw, n_mem, inv4tau, tab, use_rot,
                          w_self, w_mem, w_ctrl, union, gfull, g)
    n_eval = 1
    S = np.zeros((m, n))
    Y = np.zeros((m, n))
    rho = np.zeros(m)
    alpha = np.zeros(m)
    n_pairs = 0
    head = 0
    width = min(vmax, wmax)
    d = np.empty(n)
    xn = np.empty(n)
    gn = np.empty(n)
    it = 0
    while it < max_iter:
        # convergence: projected-gradient step
        for i in range(n):
            xn[i] = x[i] - g[i]
        _project(xn, active, H, vmax, wmax)
        pg = 0.0
        for i in range(n):
            pg = max(pg, abs(xn[i] - x[i]))
        if pg < 1e-10:
            break
        accepted = False
        for attempt in range(2):
            if attempt == 0 and n_pairs > 0:
                # two-loop recursion: d = -H g
                for i in range(n):
                    d[i] = g[i]
                for k in range(n_pairs):
                    j = (head - 1 - k) % m
                    a = 0.0
                    for i in range(n):
                        a += S[j, i] * d[i]
                    a *= rho[j]
                    alpha[j] = a
                    for i in range(n):
                        d[i] -= a * Y[j, i]
                j = (head - 1) % m
                yy = 0.0
                sy = 0.0
                for i in range(n):
                    yy += Y[j, i] * Y[j, i]
                    sy += S[j, i] * Y[j, i]
                gamma = sy / yy
                for i in range(n):
                    d[i] *= gamma
                for k in range(n_pairs - 1, -1, -1):
                    j = (head - 1 - k) % m
                    bcoef = 0.0
                    for i in range(n):
                        bcoef += Y[j, i] * d[i]
                    bcoef *= rho[j]
                    for i in range(n):
                        d[i] += S[j, i] * (alpha[j] - bcoef)
                for i in range(n):
                    d[i] = -d[i]
            else:
                if attempt == 1:
                    n_pairs = 0
                gmax = 0.0
                for i in range(n):
                    gmax = max(gmax, abs(g[i]))
                sc = 0.5 * width / gmax if gmax > 0 else 1.0
                for i in range(n):
                    d[i] = -sc * g[i]
            step = 1.0
            for _ls in range(20):
                dec = 0.0
                for i in range(n):
                    xn[i] = x[i] + step * d[i]
                _project(xn, active, H, vmax, wmax)
                for i in range(n):
                    dec += g[i] * (xn[i] - x[i])
                if dec < 0.0:
                    Jn = _objective_active(xn, active, U, X0p, X0R, dt, Qp, QR, qw, Mp, MR, mw, n_mem, inv4tau,
                                           tab, use_rot, w_self, w_mem, w_ctrl, union, gfull, gn)
                    n_eval += 1
                    if Jn <= J + 1e-4 * dec:
                        accepted = True
                        break
                step *= 0.5
            if accepted or (attempt == 0 and n_pairs == 0):
                if accepted:
                    break
            if accepted:
                break
        if not accepted:
            break
        sy = 0.0
        ss = 0.0
        for i in range(n):
            S[head, i] = xn[i] - x[i]
            Y[head, i] = gn[i] - g[i]
            sy += S[head, i] * Y[head, i]
            ss += S[head, i] * S[head, i]
        if sy > 1e-12 * ss and ss > 0.0:
            rho[head] = 1.0 / sy
            head = (head + 1) % m
            n_pairs = min(n_pairs + 1, m)
        for i in range(n):
            x[i] = xn[i]
            g[i] = gn[i]
        J = Jn
        it += 1
    for h in range(H):
        for k in range(6):
            U_out[h, k] = 0.0
        for a in range(na):
            U_out[h, active[a]] = x[h * na + a]
    return J, it, n_eval
