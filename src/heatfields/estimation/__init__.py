"""Estimation on point clouds (Ch. 4): the heat-kernel Gaussian process with batch updates,
the expected-information-density target (Eq. 4.31), a local Bayesian-optimisation baseline and
simulated closed-loop tactile exploration of stiffness phantoms."""

from .bo import LocalBOController, ucb_acquisition
from .explore import (
    METHODS,
    ExplorationConfig,
    ExplorationResult,
    TactileProbe,
    asymptotic_reference,
    explore,
    make_controller,
)
from .gp import HeatKernelGP, expected_information_density, heat_kernel_features, rmse

__all__ = [
    "HeatKernelGP",
    "heat_kernel_features",
    "expected_information_density",
    "rmse",
    "LocalBOController",
    "ucb_acquisition",
    "ExplorationConfig",
    "ExplorationResult",
    "TactileProbe",
    "explore",
    "make_controller",
    "asymptotic_reference",
    "METHODS",
]
