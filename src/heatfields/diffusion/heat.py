"""Heat diffusion by backward Euler with a cached factorisation (Eq. 2.14-2.15).

With the PSD weak Laplacian ``C`` of heatfields (see :mod:`heatfields.operators.laplacian`),
one implicit step of length ``tau`` is

    u_tau = (M + tau C)^{-1} M u_0        (thesis Eq. 2.15, where C_thesis = -C)

and is unconditionally stable. The diffusion time of a point cloud is best given relative to
its spacing, ``tau = beta * h**2`` (Eq. 4.26 / 6.3): the same ``beta`` gives the same amount of
smoothing, in units of the sampling, whatever the cloud's size or density.
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, check_int, check_positive
from ..errors import InputError
from ..operators.laplacian import Laplacian, check_laplacian
from .factor import SPDFactor, cholesky_backend

__all__ = ["HeatSolver", "diffusion_time", "cholesky_backend", "as_laplacian"]


def diffusion_time(geom, beta: float) -> float:
    """Diffusion time ``tau = beta * h**2`` [m^2] for a geometry with spacing ``h`` (Eq. 4.26).

    ``geom`` may be a PointCloud, Mesh, Grid or Laplacian (anything with an ``h`` attribute)
    or the spacing itself as a number.
    """
    beta = check_positive(beta, "beta")
    if isinstance(geom, (int, float, np.floating)):
        h = check_positive(geom, "h")
    else:
        h_attr = getattr(geom, "h", None)
        if h_attr is None:
            raise InputError(f"diffusion_time needs a geometry with a spacing h, got {type(geom).__name__}")
        h = check_positive(h_attr, "h")
    return beta * h * h


def step_times(h: float, tau: float | None, beta: float | None, n_steps: int) -> tuple[float, float, int, float]:
    """``(tau, beta, n_steps, dt)`` from exactly one of ``tau`` [m^2] and ``beta`` (``tau = beta
    h^2``, Eq. 4.26 / 6.3) and the number of implicit sub-steps (``dt = tau / n_steps``)."""
    if (tau is None) == (beta is None):
        raise InputError("give exactly one of tau (absolute, m^2) and beta (tau = beta * h**2)")
    t = check_positive(tau, "tau") if tau is not None else diffusion_time(h, float(beta))  # type: ignore[arg-type]
    n = check_int(n_steps, "n_steps", minimum=1)
    return t, t / h**2, n, t / n


def as_laplacian(obj) -> Laplacian:
    """A :class:`Laplacian` from a Laplacian, a ``(C, M)`` pair or a geometry."""
    if isinstance(obj, Laplacian) or isinstance(obj, tuple):
        return check_laplacian(obj)
    from ..operators.laplacian import laplacian

    return laplacian(obj)


class HeatSolver:
    """Backward-Euler heat diffusion ``u = (M + dt C)^{-1} M u0`` repeated ``n_steps`` times,
    ``dt = tau / n_steps``, with the factorisation of ``M + dt C`` computed once.

    Args:
        laplacian: a :class:`~heatfields.operators.laplacian.Laplacian`, a ``(C, M)`` pair, or a
            geometry (its Laplacian is built).
        tau: total diffusion time [m^2]; exactly one of ``tau`` and ``beta`` is given.
        beta: diffusion time relative to the spacing, ``tau = beta * h**2``.
        n_steps: implicit sub-steps (more steps approach the exact heat semigroup).
        backend: "cholespy", "cholmod", "superlu" or "qdldl" (default: fastest installed solver
            for repeated solves, see :mod:`heatfields.diffusion.factor`).

    Example:
        >>> import heatfields as hf, numpy as np               # doctest: +SKIP
        >>> cloud = hf.PointCloud(points)
        >>> solver = hf.HeatSolver(hf.laplacian(cloud), beta=50.0)
        >>> u = solver.solve(u0)                                # (N,) or (N, k)
    """

    def __init__(self, laplacian, tau: float | None = None, *, beta: float | None = None, n_steps: int = 1, backend: str | None = None):
        self.L = as_laplacian(laplacian)
        self.tau, self.beta, self.n_steps, self.dt = step_times(self.L.h, tau, beta, n_steps)
        self._mass = self.L.mass
        A = (self.L.M + self.dt * self.L.C).tocsr()
        self._factor = SPDFactor(A, backend=backend)

    @property
    def n(self) -> int:
        return self.L.n

    @property
    def backend(self) -> str:
        return self._factor.backend

    def solve(self, u0) -> np.ndarray:
        """Diffuse ``u0`` of shape ``(N,)`` or ``(N, k)`` (k fields at once) for time ``tau``."""
        u = as_finite_array(u0, "u0")
        if u.ndim not in (1, 2) or u.shape[0] != self.n:
            raise InputError(f"u0 must have shape ({self.n},) or ({self.n}, k), got {u.shape}")
        m = self._mass if u.ndim == 1 else self._mass[:, None]
        for _ in range(self.n_steps):
            u = self._factor.solve(m * u)
        return u

    __call__ = solve

    def solve_sources(self, indices, values=None) -> np.ndarray:
        """Diffuse point sources: ``u0[indices] = values`` (default 1), zero elsewhere."""
        from .._validation import as_index_array

        idx = as_index_array(indices, self.n, "source indices")
        u0 = np.zeros(self.n)
        u0[idx] = 1.0 if values is None else as_finite_array(values, "values", shape=(idx.size,))
        return self.solve(u0)
