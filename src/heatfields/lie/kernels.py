"""Heat kernels on R^d, SO(3) and SE(3) (as the product R^3 x SO(3)), with gradients.

* Euclidean heat kernel (Eq. 2.18): ``K_tau(x, y) = (4 pi tau)^(-d/2) exp(-|x - y|^2 / (4 tau))``,
  variance ``sigma^2 = 2 tau`` per axis. ``normalized=True`` drops the prefactor so that
  ``K(x, x) = 1``.
* SO(3) heat kernel (thesis Sec. 5.3.2): the character series
  ``k(theta) = sum_{l=0}^{l_max} (2l + 1) exp(-l (l + 1) D_r tau) chi_l(theta)`` with
  ``chi_l(theta) = sin((2l + 1) theta / 2) / sin(theta / 2)`` and ``theta`` the angle of
  ``R1^T R2``. It is evaluated without any division or ``arccos``: since
  ``chi_l = 1 + 2 sum_{m=1}^{l} cos(m theta)``, the kernel is the Chebyshev series
  ``sum_m b_m T_m(c)`` in ``c = cos(theta) = (tr(R1^T R2) - 1) / 2``, a polynomial in the
  trace, exact and smooth at ``theta = 0`` and ``theta = pi``. ``normalized=True`` (default)
  divides by ``k(0) = sum_l (2l + 1)^2 exp(-l (l + 1) D_r tau)`` so that ``k(identity) = 1``.
  The eigenvalues ``l (l + 1)`` belong to the bi-invariant metric in which the distance is
  the rotation angle, so for small ``tau`` the kernel is close to
  ``exp(-theta^2 / (4 tau)) (theta / 2) / sin(theta / 2)``.
* SE(3) product kernel (Sec. 5.3.2): ``k(T1, T2) = k_R3(|p1 - p2|) k_SO3(angle(R1^T R2))``
  (the relative translation of ``T1^-1 T2`` has norm ``|p2 - p1|``).

Gradients are taken with respect to the **first** argument: with respect to the position in
world coordinates, and with respect to the rotation as a tangent vector under the right
(body-frame) perturbation ``R1 -> R1 Exp(delta)``: ``grad = d k(R1 Exp(delta), R2) / d delta``
at ``delta = 0``. For poses, :meth:`SE3HeatKernel.grad_twist` gives the gradient with respect to
a body twist ``T1 -> T1 Exp(xi^)``, ordered (v, omega).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import check_int, check_positive
from ..errors import InputError
from .validation import as_poses, as_rotations, as_vectors

__all__ = [
    "euclidean_heat_kernel",
    "euclidean_heat_kernel_grad",
    "so3_character",
    "SO3HeatKernel",
    "SE3HeatKernel",
]

_LMAX_CAP = 20000


def _pair(x: Any, y: Any, name_x: str, name_y: str):
    X = np.asarray(x, dtype=np.float64)
    if X.ndim < 1:
        raise InputError(f"{name_x} must have shape (*, d), got a scalar")
    X = as_vectors(X, X.shape[-1], name_x)
    Y = as_vectors(y, X.shape[-1], name_y)
    return X, Y


def euclidean_heat_kernel(x: Any, y: Any, tau: float, *, normalized: bool = False) -> np.ndarray:
    """Heat kernel on R^d (Eq. 2.18) between points ``x`` and ``y`` ``(*, d)`` (broadcast) -> ``(*,)``.

    ``K = (4 pi tau)^(-d/2) exp(-|x - y|^2 / (4 tau))``; with ``normalized=True`` the prefactor is
    dropped (``K(x, x) = 1``). ``tau`` [m^2] is the diffusion time (variance ``2 tau``).
    """
    tau = check_positive(tau, "tau")
    X, Y = _pair(x, y, "x", "y")
    d2 = np.sum((X - Y) ** 2, axis=-1)
    k = np.exp(-d2 / (4.0 * tau))
    if not normalized:
        k = k / (4.0 * np.pi * tau) ** (0.5 * X.shape[-1])
    return k


def euclidean_heat_kernel_grad(x: Any, y: Any, tau: float, *, normalized: bool = False) -> np.ndarray:
    """Gradient ``dK/dx = -K (x - y) / (2 tau)`` of :func:`euclidean_heat_kernel`, shape ``(*, d)``."""
    tau = check_positive(tau, "tau")
    X, Y = _pair(x, y, "x", "y")
    k = euclidean_heat_kernel(X, Y, tau, normalized=normalized)
    return -k[..., None] * (X - Y) / (2.0 * tau)


def so3_character(l: int, theta: Any) -> np.ndarray:
    """Character ``chi_l(theta) = sin((2l + 1) theta / 2) / sin(theta / 2)`` of the spin-l irrep.

    Evaluated as the Chebyshev polynomial ``U_{2l}(cos(theta / 2))`` by its recurrence, so it
    is exact at ``theta = 0`` (``2l + 1``) and ``theta = pi`` (``(-1)^l``). Any array shape.
    """
    l = check_int(l, "l", minimum=0)
    from .._validation import as_finite_array

    x = np.cos(0.5 * as_finite_array(theta, "theta"))
    u_prev, u = np.zeros_like(x), np.ones_like(x)  # U_{-1}, U_0
    for _ in range(2 * l):
        u_prev, u = u, 2.0 * x * u - u_prev
    return u


def _chebyshev_value_and_slope(c: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``f(c) = sum_m b_m T_m(c)`` and ``f'(c) = sum_m b_m m U_{m-1}(c)`` by forward recurrences."""
    c = np.clip(c, -1.0, 1.0)
    t_prev, t = np.ones_like(c), c.copy()  # T_0, T_1
    u_prev, u = np.zeros_like(c), np.ones_like(c)  # U_{-1}, U_0
    f = b[0] * t_prev
    df = np.zeros_like(c)
    for m in range(1, len(b)):
        f = f + b[m] * t
        df = df + (b[m] * m) * u
        t_prev, t = t, 2.0 * c * t - t_prev
        u_prev, u = u, 2.0 * c * u - u_prev
    return f, df


class SO3HeatKernel:
    """Heat kernel on SO(3) by its truncated character series (thesis Sec. 5.3.2).

    ``k(theta) = sum_{l=0}^{l_max} a_l chi_l(theta)``, ``a_l = (2l + 1) exp(-l (l + 1) D_r tau)``,
    divided by ``k(0)`` when ``normalized`` (default, ``k(identity) = 1``). The coefficients are
    precomputed at construction; queries are vectorised over leading axes. Every truncation of
    the series is a positive-definite kernel (a non-negative combination of characters).

    Args:
        tau: diffusion time [rad^2] (``> 0``).
        l_max: truncation order; by default the smallest order whose dropped terms are below
            1e-15 of ``k(0)`` (about ``sqrt(35 / (D_r tau))``).
        d_rot: rotational diffusion coefficient ``D_r`` multiplying ``tau``.
        normalized: divide by ``k(0)``.
    """

    def __init__(self, tau: float, l_max: int | None = None, *, d_rot: float = 1.0, normalized: bool = True):
        self.tau = check_positive(tau, "tau")
        self.d_rot = check_positive(d_rot, "d_rot")
        t = self.tau * self.d_rot
        if l_max is None:
            l_max = self._auto_lmax(t)
        self.l_max = check_int(l_max, "l_max", minimum=0, maximum=_LMAX_CAP)
        l = np.arange(self.l_max + 1, dtype=np.float64)
        a = (2 * l + 1) * np.exp(-l * (l + 1) * t)
        self.coefficients = a  # a_l
        self.k0_raw = float(np.sum(a * (2 * l + 1)))
        # Chebyshev (cosine) coefficients: b_0 = sum a_l, b_m = 2 sum_{l >= m} a_l.
        tail = np.cumsum(a[::-1])[::-1]
        b = 2.0 * tail
        b[0] = tail[0]
        self.normalized = bool(normalized)
        self._b = b / self.k0_raw if self.normalized else b
        self._b.setflags(write=False)
        self.coefficients.setflags(write=False)

    @staticmethod
    def _auto_lmax(t: float) -> int:
        # smallest L with (2l+1)^2 exp(-l(l+1) t) < 1e-15 * k0 for all l > L (k0 >= 1).
        guess = int(np.ceil(np.sqrt(40.0 / t))) + 2
        if guess > _LMAX_CAP:
            raise InputError(
                f"tau * d_rot = {t:g} is too small for an automatic l_max (would need ~{guess} > {_LMAX_CAP} terms); "
                "pass l_max explicitly or use a larger tau"
            )
        l = np.arange(guess + 1, dtype=np.float64)
        terms = (2 * l + 1) ** 2 * np.exp(-l * (l + 1) * t)
        k0 = terms.sum()
        small = terms < 1e-15 * k0
        # last index that is not small, plus one
        idx = np.flatnonzero(~small)
        return int(max(idx[-1], 1))

    # ----- evaluation from the cosine of the angle (no checks) -----
    def _value_slope_cos(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _chebyshev_value_and_slope(np.asarray(c, dtype=np.float64), self._b)

    def from_angle(self, theta: Any) -> np.ndarray:
        """Kernel value at relative rotation angle(s) ``theta`` [rad] (any shape)."""
        from .._validation import as_finite_array

        th = as_finite_array(theta, "theta")
        return self._value_slope_cos(np.cos(th))[0]

    def angle_derivative(self, theta: Any) -> np.ndarray:
        """``dk/dtheta = -sin(theta) dk/dc`` at angle(s) ``theta`` [rad]."""
        from .._validation import as_finite_array

        th = as_finite_array(theta, "theta")
        return -np.sin(th) * self._value_slope_cos(np.cos(th))[1]

    @staticmethod
    def _relative(R1: np.ndarray, R2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``c = cos(angle(R1^T R2))`` and ``dc/ddelta = vee(R12 - R12^T) / 2`` (right perturbation of R1)."""
        R12 = np.einsum("...ji,...jk->...ik", R1, R2)
        c = 0.5 * (np.trace(R12, axis1=-2, axis2=-1) - 1.0)
        dc = 0.5 * np.stack([R12[..., 2, 1] - R12[..., 1, 2], R12[..., 0, 2] - R12[..., 2, 0],
                             R12[..., 1, 0] - R12[..., 0, 1]], axis=-1)
        return c, dc

    def __call__(self, R1: Any, R2: Any) -> np.ndarray:
        """Kernel ``k(R1, R2)`` for rotations ``(*, 3, 3)`` (broadcast) -> ``(*,)``."""
        c, _ = self._relative(as_rotations(R1, "R1"), as_rotations(R2, "R2"))
        return self._value_slope_cos(c)[0]

    def grad(self, R1: Any, R2: Any) -> np.ndarray:
        """Right-trivialised gradient ``d k(R1 Exp(delta), R2) / d delta`` ``(*, 3)`` [1/rad]."""
        c, dc = self._relative(as_rotations(R1, "R1"), as_rotations(R2, "R2"))
        return self._value_slope_cos(c)[1][..., None] * dc

    def gram(self, Ra: Any, Rb: Any | None = None) -> np.ndarray:
        """Matrix ``K[i, j] = k(Ra[i], Rb[j])`` for ``(N, 3, 3)`` and ``(M, 3, 3)`` -> ``(N, M)``."""
        A = as_rotations(Ra, "Ra")
        B = A if Rb is None else as_rotations(Rb, "Rb")
        if A.ndim != 3 or B.ndim != 3:
            raise InputError(f"gram expects (N, 3, 3) and (M, 3, 3) rotations, got {A.shape} and {B.shape}")
        c = 0.5 * (np.einsum("nji,mji->nm", A, B) - 1.0)
        return self._value_slope_cos(c)[0]

    def __repr__(self) -> str:
        return f"SO3HeatKernel(tau={self.tau:g}, l_max={self.l_max}, d_rot={self.d_rot:g}, normalized={self.normalized})"


class SE3HeatKernel:
    """Product heat kernel on poses, ``k = k_R3(|p1 - p2|; tau) k_SO3(angle(R1^T R2); d_rot tau)``.

    This is the kernel of thesis Sec. 5.3.2 (used for the score drift, Eq. 5.5, and the MMD
    controller, Eq. 5.11-5.12). With ``normalized=True`` (default) both factors equal 1 at the
    identity, so ``k(T, T) = 1``; otherwise the R^3 factor carries ``(4 pi tau)^(-3/2)`` (Eq. 2.18)
    and the SO(3) factor is the raw character series.

    Args:
        tau: translational diffusion time [m^2] (kernel variance ``2 tau`` per axis).
        l_max: SO(3) truncation order (default automatic, see :class:`SO3HeatKernel`).
        d_rot: rotational diffusion coefficient; the SO(3) factor uses ``d_rot * tau`` [rad^2].
        normalized: normalise both factors at the identity.
    """

    def __init__(self, tau: float, l_max: int | None = None, *, d_rot: float = 1.0, normalized: bool = True):
        self.tau = check_positive(tau, "tau")
        self.normalized = bool(normalized)
        self.so3 = SO3HeatKernel(self.tau, l_max, d_rot=d_rot, normalized=normalized)
        self.d_rot = self.so3.d_rot
        self._pref = 1.0 if self.normalized else (4.0 * np.pi * self.tau) ** -1.5

    @property
    def tau_rot(self) -> float:
        """Rotational diffusion time ``d_rot * tau`` [rad^2]."""
        return self.tau * self.d_rot

    def _parts(self, T1: np.ndarray, T2: np.ndarray):
        dp = T1[..., :3, 3] - T2[..., :3, 3]
        kt = self._pref * np.exp(-np.sum(dp * dp, axis=-1) / (4.0 * self.tau))
        c, dc = SO3HeatKernel._relative(T1[..., :3, :3], T2[..., :3, :3])
        kr, dkr = self.so3._value_slope_cos(c)
        return dp, kt, kr, dkr, dc

    def __call__(self, T1: Any, T2: Any) -> np.ndarray:
        """Kernel ``k(T1, T2)`` for poses ``(*, 4, 4)`` (broadcast) -> ``(*,)``."""
        _, kt, kr, _, _ = self._parts(as_poses(T1, "T1"), as_poses(T2, "T2"))
        return kt * kr

    def grad(self, T1: Any, T2: Any) -> tuple[np.ndarray, np.ndarray]:
        """Gradients of ``k(T1, T2)`` w.r.t. ``T1``: ``(dk/dp1 (*, 3) [1/m], dk/ddelta (*, 3) [1/rad])``.

        ``dk/dp1`` is in world coordinates; ``dk/ddelta`` is the right-trivialised rotation
        gradient (``R1 -> R1 Exp(delta)``).
        """
        dp, kt, kr, dkr, dc = self._parts(as_poses(T1, "T1"), as_poses(T2, "T2"))
        gp = -(kt * kr / (2.0 * self.tau))[..., None] * dp
        gr = (kt * dkr)[..., None] * dc
        return gp, gr

    def grad_twist(self, T1: Any, T2: Any) -> np.ndarray:
        """Gradient ``d k(T1 Exp(xi^), T2) / d xi`` at ``xi = 0``, ``(*, 6)`` ordered (v, omega)."""
        A = as_poses(T1, "T1")
        gp, gr = self.grad(A, T2)
        gv = np.einsum("...ji,...j->...i", A[..., :3, :3], gp)  # R1^T dk/dp1
        return np.concatenate([gv, gr], axis=-1)

    def gram(self, Ta: Any, Tb: Any | None = None) -> np.ndarray:
        """Matrix ``K[i, j] = k(Ta[i], Tb[j])`` for ``(N, 4, 4)`` and ``(M, 4, 4)`` -> ``(N, M)``."""
        A = as_poses(Ta, "Ta")
        B = A if Tb is None else as_poses(Tb, "Tb")
        if A.ndim != 3 or B.ndim != 3:
            raise InputError(f"gram expects (N, 4, 4) and (M, 4, 4) poses, got {A.shape} and {B.shape}")
        pa, pb = A[:, :3, 3], B[:, :3, 3]
        d2 = np.maximum(np.sum(pa**2, 1)[:, None] + np.sum(pb**2, 1)[None, :] - 2.0 * pa @ pb.T, 0.0)
        c = 0.5 * (np.einsum("nji,mji->nm", A[:, :3, :3], B[:, :3, :3]) - 1.0)
        return self._pref * np.exp(-d2 / (4.0 * self.tau)) * self.so3._value_slope_cos(c)[0]

    def __repr__(self) -> str:
        return (f"SE3HeatKernel(tau={self.tau:g}, d_rot={self.d_rot:g}, l_max={self.so3.l_max}, "
                f"normalized={self.normalized})")
