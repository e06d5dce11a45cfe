"""Discrete differential operators: Laplacians (C, M) of clouds, meshes and grids behind the one
dispatching :func:`laplacian`, and surface gradients.

Operators are built here and cached on the geometry object (``geom.operator_cache``), which
never imports this package: call ``laplacian(cloud)`` / ``surface_gradient_operator(cloud)``.
"""

from .fastlaplacian import FaceGradient, pointcloud_fans
from .gradient import SurfaceGradient, surface_gradient_operator
from .grid import grid_laplacian
from .incremental import FastLaplacianUpdater, LaplacianUpdate
from .laplacian import Laplacian, check_laplacian, laplacian
from .mesh import mesh_laplacian
from .pointcloud import pointcloud_laplacian

__all__ = [
    "Laplacian",
    "laplacian",
    "check_laplacian",
    "pointcloud_laplacian",
    "mesh_laplacian",
    "grid_laplacian",
    "SurfaceGradient",
    "surface_gradient_operator",
    "FaceGradient",
    "pointcloud_fans",
    "FastLaplacianUpdater",
    "LaplacianUpdate",
]
