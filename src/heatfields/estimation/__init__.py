"""Estimation on point clouds (Ch. 4): the heat-kernel Gaussian process with batch updates,
the expected-information-density target (Eq. 4.31), a local Bayesian-optimisation baseline and
simulated closed-loop tactile exploration of stiffness phantoms."""

from .bo import LocalBOController, ucb_acquisition
from .explore import (
    COVERAGE_POLICIES,
    METHODS,
    ExplorationConfig,
    ExplorationResult,
    TactileProbe,
    asymptotic_reference,
    explore,
    high_region,
    leave_one_out_rmse,
    make_controller,
    plateau_time,
)
from .gp import (
    DenseBasis,
    HeatKernelGP,
    expected_information_density,
    heat_kernel_features,
    kernel_truncation_error,
    rmse,
)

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
    "COVERAGE_POLICIES",
    "DenseBasis",
    "kernel_truncation_error",
    "high_region",
    "leave_one_out_rmse",
    "plateau_time",
]
