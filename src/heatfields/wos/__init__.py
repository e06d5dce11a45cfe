"""heatfields.wos: Walk on Spheres for Laplace's equation on scenes of point clouds, meshes
and primitives, with scalar, vector and rotation Dirichlet data (thesis Sec. 6.2.3)."""

from ._kernels import walk_range, walk_scratch
from .bench import benchmark_wos
from .covering import estimate_covering_radius
from .exterior import exterior_return_cos_cdf, sample_exterior_return
from .scene import Boundary, Scene
from .solver import WalkOnSpheres, WoSResult
from .status import WalkStatus

__all__ = [
    "Scene",
    "Boundary",
    "WalkOnSpheres",
    "WoSResult",
    "WalkStatus",
    "estimate_covering_radius",
    "sample_exterior_return",
    "exterior_return_cos_cdf",
    "benchmark_wos",
    "walk_range",
    "walk_scratch",
]
