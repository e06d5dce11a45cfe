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
4. the source ``s = q exp(-p)`` (Eq. 2.27; or the normalised residual, see "Sources") diffused
   in the spectral domain for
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

**Open boundaries.** A single-view scan is an open patch, often in several pieces, with
density falling towards grazing views. Whether the agent has left the sampled surface is
decided from the tangent-plane geometry, not from a global spacing (a global bound fires in
merely sparse regions and pins the agent there): its ``n_neighbors`` nearest points, projected
on the tangent plane around the projected agent, are sorted by angle; the agent lies outside
their convex hull exactly when the largest angular gap exceeds ``pi`` (the cloud's boundary
points are those with a gap above ``pi / 2``, Sec. 2.3.1). It is then moved back to the
nearest point of the chord between the two neighbours that bound the gap, and the outward
component of its velocity is *reflected*, so it keeps its speed and turns back inward. Inside
the hull (a notch of the rim, a gap between pieces) a leash in *local* spacings applies: at
most ``hole_factor`` (2) times the mean nearest-neighbour distance of its neighbours from the
nearest point. At either guard the command loses its outward part; when the wall takes most
of it (more than 45 degrees), the agent follows the wall in its direction of motion instead of
following the small, sign-flipping remainder, which would pin it under a field maximum beyond
the wall. The field itself keeps the Laplacian's natural zero-flux (Neumann) condition at the
rim; the cubic fit uses the neighbours, which all lie on the interior side, and is evaluated
just inside when the agent is off its neighbourhood (see :func:`polynomial_gradient`).

**Sources.** ``source="exp"`` is Eq. 2.27, ``s = q exp(-p)``: it saturates. Once a region is
covered its source underflows, the field sinks below the truncated series' ringing and the
agent is left on spurious maxima (plate scan: the metric rises from its minimum in long runs).
``source="residual"`` is the normalised residual ``s = q / Q - p / P`` with ``Q = sum(m q)``,
``P = sum(m p)``: target and coverage as distributions of unit mass, the quantity Eq. 3.14
measures. It depends on the coverage only through its distribution, so it does not decay
with time, and it is signed: over-covered points are sinks. Two alternatives were measured and
rejected: the clipped deficit ``max(q / Q - p / P, 0)`` cannot be dented where the target is
already over-covered, so an agent on a field maximum between uncovered parts stays there
(banana scan: 36% of the target reached); ``q exp(-p Q / P)`` has too little contrast and stalls
similarly. The residual is linear in ``p``, so a step keeps ``c = Phi^T M p`` incrementally
(the same ``O(K_f x n_eigs)`` update as SMC) and the field is
``u = Phi (w * (Phi^T M q / Q - c / P))``; it is the heat-kernel analogue of the SMC field
(:class:`~heatfields.ergodic.surface_baselines.EigenSMCController` uses Sobolev-type weights).
Late in long runs the coverage mass ``P`` is large, a step dents the field by ``1 / P``, and
the agent can hover for a few hundred steps on a maximum before it has dug it out (reported
as a stall by :func:`detect_stall`).

**Stalls.** :meth:`SurfaceErgodicController.run` marks the run ``stalled`` when, over some
window of ``stall_window`` steps, the path is below ``stall_fraction`` of the full-speed path
or all positions stay within one footprint radius (:func:`detect_stall`).

**Ergodic metric.** :meth:`SurfaceErgodicController.metric` is the library's normalised
ergodicity (Eq. 3.14) with point areas as masses and *normalised* coverage (see
:func:`heatfields.ergodic.metrics.normalized_ergodicity`, which it equals).

**Choosing beta and the footprint.** A truncated basis resolves features down to about its
shortest wavelength; below ``lam_max tau ~ 10`` the truncated series rings, and its spurious
maxima trap the agent, so that is the default ``beta``. The footprint must be comparable to
the diffusion length ``sqrt(2 tau)``: a much smaller footprint barely dents the diffused field
and the agent circles the field's maximum. The default is ``sqrt(tau / 2)``.
"""

from ._numpy_path import (
    fit_tangent_plane,
    largest_angular_gap,
    open_boundary_guard,
    polynomial_gradient,
    tangent_coordinates,
)
from .agent import SurfaceAgent, SurfaceIndex
from .base import (
    SurfaceController,
    SurfaceRun,
    array_readout,
    as_cloud,
    coverage_ergodicity,
    detect_stall,
    gaussian_footprint,
    reject_renamed,
    target_start,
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
    "largest_angular_gap",
    "open_boundary_guard",
    "detect_stall",
    "target_start",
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
