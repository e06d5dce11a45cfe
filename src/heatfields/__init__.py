"""heatfields: smooth geometric fields from heat diffusion on what a robot senses.

The public names below are imported lazily (PEP 562): ``import heatfields`` loads only the
version and the error classes, and ``heatfields.PointCloud`` (or ``from heatfields import
PointCloud``) imports its module on first use. This keeps ``heatfields --help`` and
``import heatfields`` fast (numba, scipy and matplotlib load only when a name needs them).
To add a public name, add it to ``__all__``, ``_EXPORTS`` and the ``TYPE_CHECKING`` block
(``tests/test_package.py`` checks that the three agree).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ._version import __version__
from .errors import (
    ClampedParameterWarning,
    DegenerateResultWarning,
    FileFormatError,
    GeometryError,
    HeatfieldsError,
    HeatfieldsWarning,
    InputError,
    MissingDependencyError,
    SolverError,
    StabilityError,
    TaskFailedError,
    UnitsWarning,
)

# public name -> module (relative to heatfields) that defines it
_EXPORTS: dict[str, str] = {
    "PointCloud": "geometry.pointcloud",
    "shapes": "geometry.shapes",
    "ShapeCloud": "geometry.shapes",
    "load": "geometry.io",
    "load_data": "geometry.io",
    "save": "geometry.io",
    "target_mask": "geometry.io",
    "target_weights": "geometry.io",
    "Mesh": "geometry.mesh",
    "random_deformation": "geometry.deform",
    "Grid": "geometry.grid",
    "Box": "geometry.primitives",
    "Capsule": "geometry.primitives",
    "Line": "geometry.primitives",
    "Plane": "geometry.primitives",
    "Sphere": "geometry.primitives",
    "Scene": "wos",
    "WalkOnSpheres": "wos",
    "WoSResult": "wos",
    "ExplicitDiffusion": "diffusion.grid",
    "ScreenedPoisson": "diffusion.grid",
    "max_stable_dt": "diffusion.grid",
    "HEDAC": "ergodic.hedac",
    "HEDACAgents": "ergodic.hedac",
    "SMC": "ergodic.smc",
    "SMCAgents": "ergodic.smc",
    "fourier_ergodic_metric": "ergodic.metrics",
    "normalized_ergodicity": "ergodic.metrics",
    "Robot": "robots",
    "SerialChain": "robots",
    "WholeBodyExplorer": "ergodic.wholebody",
    "franka_panda": "robots",
    "manipulability": "robots",
    "planar_arm": "robots",
    "imitation": "imitation",
    "AdaptiveErgodicImitation": "imitation",
    "DemonstrationSet": "imitation",
    "MMDErgodicController": "imitation",
    "RetrievalPolicy": "imitation",
    "lie": "lie",
    "SE3HeatKernel": "lie",
    "SO3HeatKernel": "lie",
    "markley_mean": "lie",
    "SurfaceErgodicController": "ergodic.surface",
    "ExplorationConfig": "estimation",
    "HeatKernelGP": "estimation",
    "expected_information_density": "estimation",
    "explore": "estimation",
    "FieldScene": "fields",
    "Keypoints": "fields",
    "OrientationField": "fields",
    "auto_keypoints": "fields",
    "boundary_keypoints": "fields",
    "Laplacian": "operators.laplacian",
    "laplacian": "operators.laplacian",
    "SurfaceGradient": "operators.gradient",
    "surface_gradient_operator": "operators.gradient",
    "HeatSolver": "diffusion.heat",
    "diffusion_time": "diffusion.heat",
    "SpectralBasis": "diffusion.spectral",
    "GeodesicSolver": "diffusion.geodesic",
    "geodesic_distance": "diffusion.geodesic",
    "transport_tangent_vectors": "diffusion.geodesic",
}
# names in _EXPORTS that are modules themselves (heatfields.lie, heatfields.geometry.shapes, ...)
_MODULES = frozenset({"lie", "imitation", "shapes"})

if TYPE_CHECKING:  # the same names, eagerly, for type checkers and IDEs
    from . import imitation, lie
    from .diffusion.geodesic import GeodesicSolver, geodesic_distance, transport_tangent_vectors
    from .diffusion.grid import ExplicitDiffusion, ScreenedPoisson, max_stable_dt
    from .diffusion.heat import HeatSolver, diffusion_time
    from .diffusion.spectral import SpectralBasis
    from .ergodic.hedac import HEDAC, HEDACAgents
    from .ergodic.metrics import fourier_ergodic_metric, normalized_ergodicity
    from .ergodic.smc import SMC, SMCAgents
    from .ergodic.surface import SurfaceErgodicController
    from .ergodic.wholebody import WholeBodyExplorer
    from .estimation import ExplorationConfig, HeatKernelGP, expected_information_density, explore
    from .fields import FieldScene, Keypoints, OrientationField, auto_keypoints, boundary_keypoints
    from .geometry import shapes
    from .geometry.deform import random_deformation
    from .geometry.grid import Grid
    from .geometry.io import load, load_data, save, target_mask, target_weights
    from .geometry.mesh import Mesh
    from .geometry.pointcloud import PointCloud
    from .geometry.primitives import Box, Capsule, Line, Plane, Sphere
    from .geometry.shapes import ShapeCloud
    from .imitation import AdaptiveErgodicImitation, DemonstrationSet, MMDErgodicController, RetrievalPolicy
    from .lie import SE3HeatKernel, SO3HeatKernel, markley_mean
    from .operators.gradient import SurfaceGradient, surface_gradient_operator
    from .operators.laplacian import Laplacian, laplacian
    from .robots import Robot, SerialChain, franka_panda, manipulability, planar_arm
    from .wos import Scene, WalkOnSpheres, WoSResult

__all__ = [
    "__version__",
    "PointCloud",
    "Mesh",
    "load",
    "load_data",
    "save",
    "target_mask",
    "target_weights",
    "shapes",
    "ShapeCloud",
    "random_deformation",
    "Grid",
    "Plane",
    "Sphere",
    "Line",
    "Capsule",
    "Box",
    "Scene",
    "WalkOnSpheres",
    "WoSResult",
    "ExplicitDiffusion",
    "ScreenedPoisson",
    "max_stable_dt",
    "HEDAC",
    "HEDACAgents",
    "SMC",
    "SMCAgents",
    "normalized_ergodicity",
    "fourier_ergodic_metric",
    "Robot",
    "SerialChain",
    "WholeBodyExplorer",
    "franka_panda",
    "planar_arm",
    "manipulability",
    "SurfaceErgodicController",
    "HeatKernelGP",
    "expected_information_density",
    "explore",
    "ExplorationConfig",
    "lie",
    "imitation",
    "SE3HeatKernel",
    "SO3HeatKernel",
    "markley_mean",
    "AdaptiveErgodicImitation",
    "DemonstrationSet",
    "MMDErgodicController",
    "RetrievalPolicy",
    "OrientationField",
    "FieldScene",
    "Keypoints",
    "auto_keypoints",
    "boundary_keypoints",
    "Laplacian",
    "laplacian",
    "SurfaceGradient",
    "surface_gradient_operator",
    "HeatSolver",
    "diffusion_time",
    "SpectralBasis",
    "GeodesicSolver",
    "geodesic_distance",
    "transport_tangent_vectors",
    "HeatfieldsError",
    "InputError",
    "GeometryError",
    "SolverError",
    "StabilityError",
    "FileFormatError",
    "MissingDependencyError",
    "HeatfieldsWarning",
    "TaskFailedError",
    "DegenerateResultWarning",
    "ClampedParameterWarning",
    "UnitsWarning",
]


def __getattr__(name: str) -> Any:
    path = _EXPORTS.get(name)
    if path is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = importlib.import_module(f"{__name__}.{path}")
    value = module if name in _MODULES else getattr(module, name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
