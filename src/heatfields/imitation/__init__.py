"""Adaptive ergodic imitation on SE(3) (thesis Ch. 5).

Demonstrations and a retrieval policy (:mod:`.dataset`), phase-lag estimation and the
diffusion modulator (:mod:`.phase`, Eq. 5.2, 5.4), heat-kernel score and anisotropic Langevin
diffusion of target particles (:mod:`.target`, Eq. 5.3, 5.5, 5.6), the receding-horizon MMD
ergodic controller on SE(3) (:mod:`.controller`, Eq. 5.7-5.12), the full pipeline
(:mod:`.adaptive`), environments (:mod:`.maze`, :mod:`.peg`) and baselines (:mod:`.baselines`).
"""

from .adaptive import AdaptiveErgodicImitation, ImitationConfig, ImitationStep
from .baselines import ReplayPolicy, SMCPolicy
from .controller import DOF_NAMES, ControllerConfig, CoverageMemory, MMDErgodicController, Plan, integrate_twists
from .dataset import DemonstrationSet, Retrieval, RetrievalPolicy
from .maze import EpisodeResult, Maze, MazeLayout, maze_demonstrations, maze_policy, run_maze_episode, sample_layouts
from .mmd import mmd2, mmd2_grad
from .peg import KinematicPegInHole, MujocoPegInHole, PegConfig, mismatched_hole, peg_demonstrations
from .phase import DiffusionModulator, PhaseEstimator, PhaseState
from .target import (
    AnisotropicDiffusion,
    DiffusionConfig,
    TargetParticles,
    chunk_geometry,
    heat_kernel_score,
    heat_kernel_score_reference,
)

__all__ = [
    "AdaptiveErgodicImitation",
    "ImitationConfig",
    "ImitationStep",
    "ReplayPolicy",
    "SMCPolicy",
    "DOF_NAMES",
    "ControllerConfig",
    "CoverageMemory",
    "MMDErgodicController",
    "Plan",
    "integrate_twists",
    "DemonstrationSet",
    "Retrieval",
    "RetrievalPolicy",
    "EpisodeResult",
    "Maze",
    "MazeLayout",
    "maze_demonstrations",
    "maze_policy",
    "run_maze_episode",
    "sample_layouts",
    "mmd2",
    "mmd2_grad",
    "KinematicPegInHole",
    "MujocoPegInHole",
    "PegConfig",
    "mismatched_hole",
    "peg_demonstrations",
    "DiffusionModulator",
    "PhaseEstimator",
    "PhaseState",
    "AnisotropicDiffusion",
    "DiffusionConfig",
    "TargetParticles",
    "chunk_geometry",
    "heat_kernel_score",
    "heat_kernel_score_reference",
]
