"""Procedural shapes with exact normals, coverage targets and phantom stiffness maps.

Every shape function returns a :class:`ShapeCloud` (a :class:`~heatfields.PointCloud` that
also carries a per-point ``target`` weight, named ``landmarks`` such as the two ``"ends"`` of
elongated shapes, and the generating ``params``) with exactly ``n`` points whose normals are
the analytic surface normals, pointing outward: away from the enclosed volume for closed
shapes; for open shells to the side that satisfies heatfields' orientation rule
``sum_i n_i . (p_i - centroid) > 0`` (:func:`~heatfields.geometry.pointcloud.orient_normals`),
so exact and estimated normals agree in sign. Each open shape says which side that is (the
convex underside of a bowl or plate, the outside of a cup, the top of the hemisphere dome,
the underside of the dimple plate); ``flip_normals=True`` gives the other side.

Sampling (near-uniform by area): each shape is a union of parametric patches ``X(u, v)``;
``oversample * n`` candidates are drawn area-uniformly (a Fibonacci lattice on the unit square
pushed through the tabulated area density ``|X_u x X_v|``, Cranley-Patterson shifted and
jittered when an ``rng`` is given) and then ``n`` of them are kept by farthest-point sampling,
which spaces them evenly (nearest-neighbour distances vary by ~10 %, against ~50 % for i.i.d.
uniform samples). Points lie exactly on the analytic surface. The sphere uses the spherical
Fibonacci lattice directly. With ``rng=None`` the result is deterministic.

Default sizes are those of the real objects [m]: a YCB-like pear and banana, kitchen plate,
bowl and cup, and the two silicone phantoms of Sec. 4.4.2.

Modules: :mod:`~heatfields.geometry.shapes.cloud` (:class:`ShapeCloud`),
:mod:`~heatfields.geometry.shapes.sampling` (patch sampling, farthest-point sampling),
:mod:`~heatfields.geometry.shapes.catalogue` (the shapes), :mod:`~heatfields.geometry.shapes.targets`
(coverage targets), :mod:`~heatfields.geometry.shapes.phantoms` (tactile phantoms) and
:mod:`~heatfields.geometry.shapes.meshes` (procedural meshes); everything is importable from here.
"""

from .catalogue import (
    banana,
    bent_capsule,
    bowl,
    capsule,
    cup,
    gaussian_dimple,
    hemisphere,
    pear,
    plate,
    sphere,
    t_shape,
    torus,
)
from .cloud import ShapeCloud
from .meshes import capsule_mesh, icosphere
from .phantoms import Inclusion, phantom_inclusions, phantom_stiffness
from .sampling import _fps_numpy, farthest_point_sampling  # noqa: F401  (the numpy reference, for tests)
from .targets import blob_target, x_target

__all__ = [
    "ShapeCloud",
    "sphere",
    "torus",
    "capsule",
    "bent_capsule",
    "banana",
    "pear",
    "bowl",
    "plate",
    "cup",
    "hemisphere",
    "gaussian_dimple",
    "t_shape",
    "x_target",
    "blob_target",
    "phantom_stiffness",
    "phantom_inclusions",
    "Inclusion",
    "icosphere",
    "capsule_mesh",
    "farthest_point_sampling",
]
