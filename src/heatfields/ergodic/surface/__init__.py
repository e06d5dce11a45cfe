"""Tactile ergodic coverage on raw point clouds: PC-HEDAC (thesis Sec. 4.3, Eq. 4.15-4.30).

One control step of :class:`SurfaceErgodicController`:

1. the agent's nearest cloud points (exact search in a voxel grid built once, warm-started
   from the previous step);
2. a least-squares tangent plane of the ``n_neighbors`` nearest (normal ``n``, reference point
   ``x_r`` = their centroid); the agent is projected onto it, ``x^par = x - <x - x_r, n> n``
   (Eq. 4.18), and the neighbours get tangent coordinates ``xi_j = <v_j - x^par, (t1, t2)>``
   (Eq. 4.19);
3. coverage from a **Gaussian** footprint on the ``footprint_neighbors`` nearest points,
   ``p_j += exp(-|x^par - v_j|^2 / r_a)`` (Eq. 4.20-4.21) with ``d`` the Euclidean distance [m]
   and ``r_a = 2 footprint_sigma**2`` [m^2] (``footprint_sigma`` is the Gaussian's standard
   deviation, the parameterisation of the grids' footprints too): a point ``sqrt(2) sigma``
   away receives ``exp(-1)``. (The public reference code squared an already squared distance, which gives a
   flat disk.);
4. the source ``s = q exp(-p)`` (Eq. 2.27) diffused in the spectral domain for
   ``tau = beta h^2`` (Eq. 4.22-4.26): ``u = Phi diag(exp(-lam tau)) Phi^T M s``;
5. the gradient of ``u`` at ``x^par`` from a weighted cubic polynomial fit to the heights
   ``u_j`` over ``xi_j`` with ``w_j = exp(-|xi_j|^2 / max_k |xi_k|^2)`` (Eq. 4.28-4.29), lifted to
   3-D as ``dP/dxi1 t1 + dP/dxi2 t2`` (Eq. 4.30);
6. a second-order agent with unit mass and damping driven by the gradient (Eq. 4.27),
   ``dv/dt = a - damping v`` with ``a = gain grad u / |grad u|`` (default) or ``gain grad u``,
   velocity kept tangent and below ``max_speed``; the target orientation is the normal ``n``.

**Cost per step.** Only the footprint points change their coverage in a step, so only their
source values change. The controller keeps the source ``s_i = q_i exp(-p_i)`` per point and the
spectral coefficients ``c = Phi^T M s``; a step adds ``Phi[j]^T m_j (s_j^new - s_j^old)`` for the
changed points only (none where ``q_j = 0``) and evaluates ``u_j = Phi[j] (exp(-lam tau) * c)``
only at the ``n_neighbors`` points the gradient fit needs: ``O((K_f + K) x n_eigs)`` per step
instead of ``O(N x n_eigs)``. This is exact, not a linearisation of ``exp(-p)``: the
nonlinearity is evaluated per point, and the projection is linear in ``s``. The running sum's
absolute round-off (about ``eps`` times the total source mass it has absorbed) is kept below
``resync_tol`` relative to the current source by exact recomputations, which are rare (the
source shrinks by orders of magnitude while it is covered). ``method="naive"`` runs the same
dynamics with the full ``Phi (exp(-lam tau) * Phi^T M s)`` every step (the benchmark
baseline) and ``method="numpy"`` is a pure-numpy reference of the whole step (k-d tree,
``lstsq``, full diffusion) to test the compiled kernel against.

**Modules.** :mod:`.controller` (:class:`SurfaceErgodicController` and its
:class:`SurfaceErgodicConfig`), :mod:`.agent` (:class:`SurfaceAgent`, the dynamics every surface
controller shares), :mod:`.base` (:class:`SurfaceController`: the ``run()`` loop, the
:class:`SurfaceRun` record and the read-outs shared with the baselines and the BO explorer),
:mod:`._kernels` (numba) and :mod:`._numpy_path` (the numpy reference). The voxel-grid kNN is
:mod:`heatfields.spatial.voxel`.

**Open boundaries.** The agent stays on the sampled surface: after the projection, if its
distance to the nearest cloud point exceeds ``max_offset`` (default one spacing ``h``) it is
pulled back to that distance, and the outward components of its velocity and of the command
are removed (zero-Neumann: nothing crosses the boundary), so it slides along open boundaries
instead of leaving the cloud or pinning itself to the rim. Outside its neighbourhood the cubic
fit would extrapolate; the gradient is then evaluated just inside (see
:func:`polynomial_gradient`).

**Ergodic metric.** :meth:`SurfaceErgodicController.metric` is the library's normalised
ergodicity (Eq. 3.14) with point areas as masses and *normalised* coverage (see
:func:`heatfields.ergodic.metrics.normalized_ergodicity`, which it equals).

**Choosing beta and the footprint.** A truncated basis resolves features down to about its
shortest wavelength; below ``lam_max tau ~ 10`` the truncated series rings, and its spurious
maxima trap the agent, so that is the default ``beta``. The footprint must be comparable to
the diffusion length ``sqrt(2 tau)``: a much smaller footprint barely dents the diffused field
and the agent circles the field's maximum. The default is ``sqrt(tau / 2)``.
"""

from ._numpy_path import fit_tangent_plane, polynomial_gradient, tangent_coordinates
from .agent import SurfaceAgent, SurfaceIndex
from .base import (
    SurfaceController,
    SurfaceRun,
    array_readout,
    as_cloud,
    coverage_ergodicity,
    gaussian_footprint,
    reject_renamed,
    typical_neighbor_count,
    validate_target,
)
from .controller import (
    AUTO_DECAY,
    SurfaceErgodicConfig,
    SurfaceErgodicController,
    default_beta,
    default_footprint_sigma,
)

__all__ = [
    "SurfaceErgodicController",
    "SurfaceErgodicConfig",
    "SurfaceController",
    "SurfaceAgent",
    "SurfaceRun",
    "SurfaceIndex",
    "gaussian_footprint",
    "fit_tangent_plane",
    "tangent_coordinates",
    "polynomial_gradient",
    "validate_target",
    "as_cloud",
    "typical_neighbor_count",
    "coverage_ergodicity",
    "array_readout",
    "reject_renamed",
    "default_beta",
    "default_footprint_sigma",
    "AUTO_DECAY",
]
