"""Robots as tactile sensors: DH chains, link shapes, virtual agents, whole-body exploration (Ch. 3)."""

from .chain import SerialChain, damped_pinv, manipulability
from .robot import FRANKA_LOWER, FRANKA_MDH, FRANKA_UPPER, FRANKA_VELOCITY, Robot, franka_panda, planar_arm
from .shapes import Capsule, LinkGeometry, poisson_disk_sample
from .wholebody import TipExplorer, WholeBodyExplorer

__all__ = [
    "SerialChain",
    "manipulability",
    "damped_pinv",
    "Robot",
    "planar_arm",
    "franka_panda",
    "FRANKA_MDH",
    "FRANKA_LOWER",
    "FRANKA_UPPER",
    "FRANKA_VELOCITY",
    "Capsule",
    "LinkGeometry",
    "poisson_disk_sample",
    "WholeBodyExplorer",
    "TipExplorer",
]
