"""Discrete differential operators: Laplacians (C, M) and surface gradients."""

from .gradient import SurfaceGradient, surface_gradient_operator
from .laplacian import Laplacian, laplacian

__all__ = ["Laplacian", "laplacian", "SurfaceGradient", "surface_gradient_operator"]
