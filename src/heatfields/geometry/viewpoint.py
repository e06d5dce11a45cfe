r"""Which side of a scan the camera was on: the rules behind :attr:`PointCloud.normals`.

A consistently oriented surface (signs propagated along a minimum spanning tree of the k-NN
graph, Hoppe et al. 1992) still has one free sign per connected piece. The rules, in order:

1. **file** / **user**: the sensor position is known (PCD ``VIEWPOINT``, a PLY ``camera``
   element, or ``viewpoint=`` / ``--viewpoint``): every normal is flipped to face it,
   ``n . (viewpoint - p) >= 0``.
2. **auto: visibility**: a camera at ``C`` sees a point only from its front side,
   ``s n_i . (C - p_i) > 0``, and its field of view is less than a half-space, so ``C``
   lies outside the convex hull of the scan, in front of a plane ``w . x = min_i w . p_i``.
   For each sign ``s`` a linear programme (scipy HiGHS) finds the camera that violates
   these constraints least (total violation ``sum_i max(0, -s n_i . (C - p_i))`` over a
   subsample, for several viewing directions ``w``, at least half a scan diameter in front of
   the scan). When exactly one sign admits a camera (at most ``feasible`` = 1% of the points
   back-facing from it, while at least 5% are back-facing from every camera of the other
   sign), it is the answer: e.g. the inside of a deep bowl, whose normals span more than a hemisphere,
   can only have been seen from the opening.
3. **auto: closed**: neither sign admits one camera (more than 5% back-facing from every
   camera of either sign: a closed or multi-view surface):
   normals point outward, ``sum_i n_i . (p_i - c) > 0`` with ``c`` the piece's centroid.
   Before the programmes, an octree over the admissible cameras tries to prove it
   (``_back_facing_bound``: cells where more than 5% of the points face away from every camera
   in the cell); when it does for both signs the programmes could only conclude the same and
   are skipped (a closed scan with a few boundary points, e.g. ``bottle.obj``: 180 -> 1 ms).
4. **auto: convex side (ambiguous)**: both signs admit a camera (or the margin between
   them is too small to decide). This is the usual single-
   view scan: the visible part of a surface is a height field seen along the view axis, and
   the same points are seen just as well from the mirror side (a plate from above or from
   below; the front of a ball from outside, or the inside of a bowl of that shape). No
   geometric rule can tell them apart, so the prior "the camera was on the convex side"
   (the outward rule of 3: right for scans of solid objects) is used, and a
   :class:`~heatfields.errors.HeatfieldsWarning` says so: pass the camera position for
   plates, bowls and other concave scans.

Measured on virtual scans (z-buffered pinhole views of dense surfaces, ``tests/test_viewpoint.py``
has some): a bowl deeper than a hemisphere from three cameras and an open box from above: 100%
of the normals face the camera by rule 2; a ball from outside: 100%, ambiguous (rule 4); a
plate from above: ambiguous, 0% (the convex side is its underside). A limit of any consistent
orientation: thin walls seen from both sides in one view (the outside of a cup's near wall and
the inside of its far wall, from an oblique camera) cannot all face the camera (measured 82-89%
for a cup and a box seen at 20-30 degrees off axis); only a viewpoint fixes that, since it
flips each normal on its own.
"""

from __future__ import annotations

import numpy as np

__all__ = ["camera_side", "SideDecision"]

FEASIBLE = 0.01  # fraction of back-facing points below which a camera "sees" a side
STANDOFF = 0.5  # the camera is at least this many scan diameters in front of the scan
_MAX_POINTS = 400


class SideDecision:
    """Outcome of :func:`camera_side` for one piece.

    Attributes:
        sign: +1 keeps the given (consistent) normals, -1 flips them.
        rule: "visibility", "closed" or "convex side".
        ambiguous: both sides admit a camera (rule "convex side").
        violation: ``(v_keep, v_flip)`` fractions of points back-facing from the best camera
            of each side.
        camera: ``(3,)`` a camera position consistent with the chosen side [m], or None.
    """

    def __init__(self, sign, rule, ambiguous, violation, camera):
        self.sign = int(sign)
        self.rule = rule
        self.ambiguous = bool(ambiguous)
        self.violation = tuple(float(v) for v in violation)
        self.camera = camera

    def __repr__(self) -> str:
        return (f"SideDecision(sign={self.sign:+d}, rule={self.rule!r}, ambiguous={self.ambiguous}, "
                f"violation=({self.violation[0]:.3g}, {self.violation[1]:.3g}))")


def _directions(vbar: np.ndarray) -> list[np.ndarray]:
    axes = [np.array(a, dtype=float) for a in np.vstack([np.eye(3), -np.eye(3)])]
    out = list(axes)
    nb = np.linalg.norm(vbar)
    if nb > 1e-6:
        w0 = -vbar / nb
        out.insert(0, w0)
        out += [w0 + 0.6 * a for a in axes if abs(w0 @ a) < 0.9]
    return [w / np.linalg.norm(w) for w in out if np.linalg.norm(w) > 1e-9]


def _least_violation(P: np.ndarray, N: np.ndarray, diam: float) -> tuple[float, np.ndarray | None]:
    """The camera that violates the front-side constraints of the points ``P`` with normals
    ``N`` least (summed violation), outside the hull (in front of a plane ``w . x = min w . p``
    set back by ``STANDOFF`` diameters), within 20 diameters of the centroid: ``(fraction of
    points back-facing from it, camera)``."""
    from scipy.optimize import linprog
    from scipy.sparse import csr_matrix, hstack, identity, vstack

    m = P.shape[0]
    c0 = P.mean(axis=0)
    L = 20.0 * diam
    # variables: C (3), slack (m) >= 0; minimise sum slack
    # front side: N_i . C + xi_i >= N_i . p_i   ->  -N_i . C - xi_i <= -N_i . p_i
    A_front = hstack([csr_matrix(-N), -identity(m, format="csr")])
    b_front = -np.einsum("ij,ij->i", N, P)
    cost = np.r_[np.zeros(3), np.ones(m)]
    bounds = [(c0[k] - L, c0[k] + L) for k in range(3)] + [(0.0, None)] * m
    best, cam = np.inf, None
    for w in _directions(N.mean(axis=0)):
        A = vstack([A_front, csr_matrix(np.r_[w, np.zeros(m)][None, :])], format="csr")
        b = np.r_[b_front, float(np.min(P @ w)) - STANDOFF * diam]
        res = linprog(cost, A_ub=A, b_ub=b, bounds=bounds, method="highs")
        if res.status == 0 and res.fun < best:
            best, cam = float(res.fun), res.x[:3].copy()
            if best <= 1e-12:
                break
    if cam is None:
        return 1.0, None
    return float(np.mean(np.einsum("ij,ij->i", N, cam - P) < -1e-9 * diam)), cam


_CERT_DEPTH = 12  # octree levels of the closed-surface certificate (cells down to 40 diameters / 2**12)
_CERT_CELLS = 4096  # cells per level before the certificate gives up (the programmes decide then)


def _back_facing_bound(P: np.ndarray, N: np.ndarray, diam: float, bad: float) -> float:
    """A lower bound on the fraction of the points ``P`` (normals ``N``) back-facing from any
    camera that :func:`_least_violation` could return, or 0.0 when it cannot show one above
    ``bad`` (the cost is then a few vectorised passes, and the programmes decide).

    The cameras of :func:`_least_violation` lie in the box ``|C - c0|_inf <= 20 diam`` and in
    front of one of its planes ``w . C <= min_i w . p_i - STANDOFF diam``. The box is split as
    an octree; a cube of centre ``c`` and half-width ``r`` is dropped when it misses every
    plane's half-space (``w . c - r |w|_1 > h_w``), and a point is back-facing from all of it
    when ``n . (c - p) + r |n|_1 < -1e-9 diam`` (the largest value of ``n . (C - p)`` over the
    cube). A cube where at least a ``bad`` fraction is certified keeps its count; the others
    are split. Every cube is grown by ``1e-4 diam`` against the programmes' feasibility
    tolerance. The minimum count over the kept cubes bounds the fraction from below for
    every admissible camera, hence for the best one: when it exceeds ``bad`` the side is
    ruled out exactly as :func:`camera_side` would rule it out from the programmes."""
    m = P.shape[0]
    need = int(np.floor(bad * m)) + 1  # counts whose fraction exceeds ``bad``
    while need / m <= bad:
        need += 1
    W = np.array(_directions(N.mean(axis=0)))
    h = (P @ W.T).min(axis=0) - STANDOFF * diam
    w1 = np.abs(W).sum(axis=1)
    b = np.einsum("ij,ij->i", N, P)
    n1 = np.abs(N).sum(axis=1)
    grow = 1e-4 * diam
    thr = -1e-9 * diam
    centres = P.mean(axis=0)[None, :]
    r = 20.0 * diam
    best = m
    offsets = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
    for _ in range(_CERT_DEPTH):
        re = r + grow
        centres = centres[((centres @ W.T) - re * w1 <= h + grow).any(axis=1)]
        if centres.shape[0] == 0:
            return best / m
        cnt = np.count_nonzero(centres @ N.T + (re * n1 - b) < thr, axis=1)
        ok = cnt >= need
        if ok.any():
            best = min(best, int(cnt[ok].min()))
        rest = centres[~ok]
        if rest.shape[0] == 0:
            return best / m
        if 8 * rest.shape[0] > _CERT_CELLS:
            return 0.0
        r *= 0.5
        centres = (rest[:, None, :] + r * offsets[None, :, :]).reshape(-1, 3)
    return 0.0


def camera_side(points: np.ndarray, normals: np.ndarray, *, feasible: float = FEASIBLE) -> SideDecision:
    """Choose the global sign of one consistently oriented piece (module doc, rules 2-4).

    Args:
        points: ``(n, 3)`` the piece's points [m].
        normals: ``(n, 3)`` its consistently oriented unit normals (either global sign).
        feasible: fraction of back-facing points below which a side admits a camera.
    """
    P = np.asarray(points, dtype=np.float64)
    N = np.asarray(normals, dtype=np.float64)
    c = P.mean(axis=0)
    outward = 1 if np.sum(np.einsum("ij,ij->i", N, P - c)) >= 0 else -1
    diam = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))
    if P.shape[0] < 8 or diam <= 0:
        return SideDecision(outward, "closed", False, (np.nan, np.nan), None)
    sel = np.linspace(0, P.shape[0] - 1, min(P.shape[0], _MAX_POINTS)).astype(np.int64)
    Ps, Ns = P[sel], N[sel]
    bad = 5 * feasible
    lb_keep = _back_facing_bound(Ps, Ns, diam, bad)
    lb_flip = _back_facing_bound(Ps, -Ns, diam, bad) if lb_keep > bad else 0.0
    if lb_keep > bad and lb_flip > bad:  # rule 3 proved for every admissible camera: no programme needed
        return SideDecision(outward, "closed", False, (lb_keep, lb_flip), None)
    v_keep, cam_keep = _least_violation(Ps, Ns, diam)
    v_flip, cam_flip = _least_violation(Ps, -Ns, diam)
    ok_keep, ok_flip = v_keep < feasible, v_flip < feasible
    # a side is ruled out only with a clear margin (5x the threshold), so that noisy normals at
    # grazing angles cannot tip a height field over to one side
    bad_keep, bad_flip = v_keep > bad, v_flip > bad
    if ok_keep and bad_flip:
        return SideDecision(1, "visibility", False, (v_keep, v_flip), cam_keep)
    if ok_flip and bad_keep:
        return SideDecision(-1, "visibility", False, (v_keep, v_flip), cam_flip)
    if bad_keep and bad_flip:
        return SideDecision(outward, "closed", False, (v_keep, v_flip), None)
    return SideDecision(outward, "convex side", True, (v_keep, v_flip), cam_keep if outward > 0 else cam_flip)
