"""heatfields: smooth geometric fields from heat diffusion on what a robot senses."""

from __future__ import annotations

__version__ = "0.1.0"

from .errors import (  # noqa: E402
    FileFormatError,
    GeometryError,
    HeatfieldsError,
    HeatfieldsWarning,
    InputError,
    MissingDependencyError,
    SolverError,
    StabilityError,
)

from .geometry.pointcloud import PointCloud  # noqa: E402
from .geometry import shapes  # noqa: E402
from .geometry.io import load, load_data, save, target_mask, target_weights  # noqa: E402
from .geometry.mesh import Mesh  # noqa: E402
from .geometry.shapes import ShapeCloud  # noqa: E402
from .geometry.deform import random_deformation  # noqa: E402
from .geometry.grid import Grid  # noqa: E402
from .geometry.primitives import Box, Capsule, Line, Plane, Sphere  # noqa: E402
from .wos import Scene, WalkOnSpheres, WoSResult  # noqa: E402
from .diffusion.grid import ExplicitDiffusion, ScreenedPoisson, max_stable_dt  # noqa: E402
from .ergodic.hedac import HEDAC, HEDACAgents  # noqa: E402
from .ergodic.smc import SMC, SMCAgents  # noqa: E402
from .ergodic.metrics import fourier_ergodic_metric, normalized_ergodicity  # noqa: E402
from .ergodic.wholebody import WholeBodyExplorer  # noqa: E402
from .robots import Robot, SerialChain, franka_panda, manipulability, planar_arm  # noqa: E402
from . import imitation, lie  # noqa: E402
from .ergodic.surface import SurfaceErgodicController  # noqa: E402
from .estimation import ExplorationConfig, HeatKernelGP, expected_information_density, explore  # noqa: E402
from .imitation import AdaptiveErgodicImitation, DemonstrationSet, MMDErgodicController, RetrievalPolicy  # noqa: E402
from .lie import SE3HeatKernel, SO3HeatKernel, markley_mean  # noqa: E402
from .fields import FieldScene, Keypoints, OrientationField, auto_keypoints, boundary_keypoints  # noqa: E402
from .operators.laplacian import Laplacian, laplacian  # noqa: E402
from .operators.gradient import SurfaceGradient, surface_gradient_operator  # noqa: E402
from .diffusion.heat import HeatSolver, diffusion_time  # noqa: E402
from .diffusion.spectral import SpectralBasis  # noqa: E402
from .diffusion.geodesic import GeodesicSolver, geodesic_distance, transport_tangent_vectors  # noqa: E402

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
]
