"""Heat diffusion: backward Euler, spectral bases, heat kernels, geodesics, transport."""

from .dirichlet import DirichletHeatSolver
from .factor import SPDFactor, cholesky_backend
from .geodesic import GeodesicSolver, geodesic_distance, transport_tangent_vectors
from .heat import HeatSolver, as_laplacian, diffusion_time
from .incremental import IncrementalHeatSolver
from .spectral import SpectralBasis

__all__ = [
    "SPDFactor",
    "cholesky_backend",
    "HeatSolver",
    "DirichletHeatSolver",
    "IncrementalHeatSolver",
    "as_laplacian",
    "diffusion_time",
    "SpectralBasis",
    "GeodesicSolver",
    "geodesic_distance",
    "transport_tangent_vectors",
]
