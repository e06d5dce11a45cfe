"""Ergodic control: metrics (Eq. 3.14, Fourier), grid coverage, HEDAC (2D/3D), SMC, whole-body
exploration with robot links (Ch. 3) and tactile coverage on point clouds (Ch. 4).

Coverage convention: metrics compare *normalised* coverage with the target (both as
probability masses, see :mod:`heatfields.ergodic.metrics`); the HEDAC source uses the
time-averaged coverage density (:mod:`heatfields.ergodic.hedac`).
"""

from .coverage import GridCoverage
from .hedac import HEDAC, HEDACAgents, check_target
from .metrics import fourier_ergodic_metric, normalized_ergodicity, probability_masses, sobolev_weights
from .smc import SMC, SMCAgents

__all__ = [
    "normalized_ergodicity",
    "probability_masses",
    "fourier_ergodic_metric",
    "sobolev_weights",
    "GridCoverage",
    "HEDAC",
    "HEDACAgents",
    "check_target",
    "SMC",
    "SMCAgents",
]
from . import surface, surface_baselines, wholebody  # noqa: E402
from .surface import *  # noqa: E402,F401,F403  tactile ergodic control on point clouds (Ch. 4)
from .surface_baselines import *  # noqa: E402,F401,F403
from .wholebody import *  # noqa: E402,F401,F403

__all__ += surface.__all__ + surface_baselines.__all__ + wholebody.__all__  # noqa: F405
