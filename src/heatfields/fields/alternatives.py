"""Alternative constructions of orientation fields (App. B.1.3).

* :func:`directed_keypoint_field`: tangent directions given at a few points, interpolated by
  the connection Laplacian (vector heat method, Eq. B.4) and normalised.
* :func:`oriented_keypoint_field`: full orientations given at a few points, diffused in
  spin(3) (pure quaternions, Eq. B.5-B.6) with the magnitude compensation of Eq. B.7-B.9.
* :func:`orthonormalize` and :func:`vector_diffusion_frames`: diffuse the three columns of
  the frames independently (Eq. B.10), then project the result back to SO(3) by SVD
  (polar decomposition, Eq. B.12) or by Gram-Schmidt with the z-axis fixed; Table B.1
  compares both with orientation diffusion.
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array, as_index_array, check_positive
from ..errors import GeometryError, InputError
from .keypoints import Keypoints
from .surface import OrientationField, _as_surface, frames_from_directions

__all__ = [
    "directed_keypoint_field",
    "oriented_keypoint_field",
    "orthonormalize",
    "vector_diffusion_frames",
]


def directed_keypoint_field(geom, indices, directions) -> OrientationField:
    """Orientation field from *directed keypoints* (Eq. B.3-B.4).

    The tangent vectors ``directions`` ``(K, 3)`` (world coordinates, projected to the
    tangent plane) given at surface points ``indices`` ``(K,)`` are spread over the surface by
    the vector heat method (parallel transport with the connection Laplacian, through
    potpourri3d), normalised, and completed to frames with ``z = n`` and ``y = z x x``.
    """
    from ..diffusion.geodesic import transport_tangent_vectors

    cloud, _, source = _as_surface(geom)
    idx = as_index_array(indices, cloud.n_points, "indices")
    V = as_finite_array(directions, "directions", shape=(idx.size, 3))
    n = cloud.normals[idx]
    Vt = V - np.einsum("ij,ij->i", V, n)[:, None] * n
    if np.any(np.linalg.norm(Vt, axis=1) < 1e-12 * np.maximum(np.linalg.norm(V, axis=1), 1e-300)):
        raise InputError("a keypoint direction is normal to the surface: it has no tangent part to diffuse")
    field_vec = transport_tangent_vectors(source, idx, Vt)
    F, sing = frames_from_directions(field_vec, cloud.normals, cloud.points)
    kp = Keypoints(idx, np.ones(idx.size), kind="weighted")
    out = OrientationField.from_surface_frames(cloud, F, keypoints=kp, singular=sing, kind="directed")
    out.directions = field_vec  # type: ignore[attr-defined]  # extra read-out of this baseline
    return out


def oriented_keypoint_field(geom, indices, rotations, beta: float = 1000.0, *, solver=None) -> OrientationField:
    """Orientation field from *oriented keypoints* by spin(3) diffusion (Eq. B.5-B.9).

    1. Keypoint orientations ``rotations`` ``(K, 3, 3)`` at surface points ``indices`` become
       unit quaternions in one hemisphere: ``r_k = q_bar^{-1} q_k`` relative to their
       Markley mean ``q_bar`` (aligned so ``w >= 0``). Taking the logarithm at the mean
       rather than at the identity makes the result independent of the world frame.
    2. Logarithms ``u_k = log(r_k)`` (pure quaternions, half-angle times axis, Eq. B.6) are
       imposed as **Dirichlet values** of three scalar diffusions (Eq. B.3, "we then impose
       these pure quaternions as Dirichlet boundary conditions"): one backward-Euler step
       ``(M + tau C) v = M v0`` with ``v0 = 0`` on the free points and the keypoint rows held at
       ``u_k`` (:class:`~heatfields.diffusion.dirichlet.DirichletHeatSolver`).
    3. Magnitude compensation (Eq. B.7-B.9): the indicator ``phi`` (held at 1 on the keypoints)
       and the magnitudes (held at ``|u_k|``) are diffused the same way;
       ``v_bar = v u / (|v| phi)``. At a keypoint ``v = u_k``, ``phi = 1`` and the magnitude is
       ``|u_k|``, so ``v_bar = u_k``: the field reproduces the given orientation exactly.
    4. ``q = q_bar exp(v_bar)`` (Eq. B.5) gives the frames.

    Args:
        geom: PointCloud or Mesh.
        indices: ``(K,)`` keypoint indices.
        rotations: ``(K, 3, 3)`` keypoint orientations (columns x, y, z in world coordinates).
        beta: diffusion time factor ``tau = beta * h**2``.
        solver: an existing :class:`~heatfields.diffusion.dirichlet.DirichletHeatSolver` on this
            geometry with ``fixed`` equal to ``indices`` (reused across orientations).
    """
    from ..diffusion.dirichlet import DirichletHeatSolver
    from ..lie import (
        markley_mean,
        quat_align,
        quat_conjugate,
        quat_exp,
        quat_from_matrix,
        quat_log,
        quat_multiply,
        quat_to_matrix,
    )
    from ..lie.validation import as_rotations

    cloud, lap_fn, _ = _as_surface(geom)
    idx = as_index_array(indices, cloud.n_points, "indices")
    if np.unique(idx).size != idx.size:
        raise InputError("oriented keypoints must be at distinct surface points")
    R = as_rotations(rotations, "rotations")
    if R.shape != (idx.size, 3, 3):
        raise InputError(f"rotations must have shape ({idx.size}, 3, 3), got {R.shape}")
    if solver is None:
        solver = DirichletHeatSolver(lap_fn(), idx, beta=check_positive(beta, "beta"))
    elif not isinstance(solver, DirichletHeatSolver):
        raise InputError(
            f"solver must be a DirichletHeatSolver with fixed=indices (oriented keypoints are Dirichlet values, "
            f"App. B.1.3), got {type(solver).__name__}"
        )
    elif solver.n != cloud.n_points or not np.array_equal(np.sort(solver.fixed), np.sort(idx)):
        raise InputError("the given solver was built for other points or other keypoint indices")
    q = quat_from_matrix(R)
    qbar = markley_mean(q).quaternion
    rel = quat_align(quat_multiply(quat_conjugate(qbar)[None, :], q))  # w >= 0: one hemisphere
    u = quat_log(rel)  # (K, 3)
    G = np.zeros((idx.size, 5))
    G[:, :3] = u
    G[:, 3] = 1.0  # indicator phi (Eq. B.7)
    G[:, 4] = np.linalg.norm(u, axis=1)  # magnitudes (Eq. B.8)
    G_solver = np.empty_like(G)  # rows of G in the solver's order of fixed points
    G_solver[np.argsort(solver.fixed)] = G[np.argsort(idx)]
    D = solver.solve(G_solver)
    v, phi, mag = D[:, :3], D[:, 3], D[:, 4]
    vn = np.linalg.norm(v, axis=1)
    reached = phi > 1e-12  # phi = 1 at the keypoints; 0 only on pieces no keypoint reaches
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where((vn > 1e-300) & reached, mag / (vn * phi), 0.0)
    vbar = v * scale[:, None]  # Eq. B.9
    qs = quat_multiply(qbar[None, :], quat_exp(vbar))
    F = quat_to_matrix(qs)
    kp = Keypoints(idx, np.ones(idx.size), kind="weighted")
    out = OrientationField.from_surface_frames(cloud, F, keypoints=kp, singular=~reached, beta=solver.tau / cloud.h**2, kind="oriented")
    out.solver = solver
    return out


def orthonormalize(M, method: str = "svd") -> np.ndarray:
    """Project ``(..., 3, 3)`` matrices (columns: diffused x, y, z vectors) onto SO(3).

    * ``"svd"``: polar decomposition ``R = U diag(1, 1, det(U V^T)) V^T`` from ``M = U S V^T``,
      the rotation nearest in Frobenius norm (Eq. B.12); treats the columns symmetrically.
    * ``"gram_schmidt_z"``: keep the z column (normalised), make x orthogonal to it, then
      ``y = z x x`` (the "Z-fixed" variant of Table B.1; order dependent).
    * ``"gram_schmidt"``: classical Gram-Schmidt on x, then y, then ``z = x x y``.
    """
    A = as_finite_array(M, "M")
    if A.ndim < 2 or A.shape[-2:] != (3, 3):
        raise InputError(f"M must have shape (..., 3, 3), got {A.shape}")
    if method == "svd":
        from ..lie import project_to_so3

        return project_to_so3(A)

    def unit(v):
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        if np.any(n < 1e-300):
            raise GeometryError("Gram-Schmidt met a vanishing column: the diffused vectors cancel here")
        return v / n

    if method == "gram_schmidt_z":
        z = unit(A[..., :, 2])
        x = A[..., :, 0]
        x = unit(x - np.sum(x * z, axis=-1, keepdims=True) * z)
        y = np.cross(z, x)
    elif method == "gram_schmidt":
        x = unit(A[..., :, 0])
        y = A[..., :, 1]
        y = unit(y - np.sum(y * x, axis=-1, keepdims=True) * x)
        z = np.cross(x, y)
    else:
        raise InputError(f"method must be 'svd', 'gram_schmidt_z' or 'gram_schmidt', got {method!r}")
    return np.stack([x, y, z], axis=-1)


def vector_diffusion_frames(column_means, method: str = "svd") -> np.ndarray:
    """Orthonormalised vector diffusion (Eq. B.10-B.12): each column of ``column_means``
    ``(..., 3, 3)`` (the independently diffused x, y and z vectors, e.g. WoS averages of the
    boundary frames' columns) is normalised to unit length, then the matrix is projected to
    SO(3) with :func:`orthonormalize`."""
    A = as_finite_array(column_means, "column_means")
    n = np.linalg.norm(A, axis=-2, keepdims=True)
    if np.any(n < 1e-300):
        raise GeometryError("a diffused column vanished (the boundary vectors cancel): no direction to normalise")
    return orthonormalize(A / n, method=method)
