"""Robots as tactile sensors: DH chains, link shapes and virtual agents (Ch. 3); the whole-body
ergodic controllers that drive them are :mod:`heatfields.ergodic.wholebody`."""

from .chain import SerialChain, damped_pinv, manipulability
from .robot import (
    FRANKA_LOWER,
    FRANKA_MDH,
    FRANKA_SENSING_LINKS,
    FRANKA_UPPER,
    FRANKA_VELOCITY,
    Robot,
    franka_panda,
    franka_sensing_agents,
    planar_arm,
    sample_franka_configurations,
)
from .shapes import Capsule, LinkGeometry, poisson_disk_sample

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
    "FRANKA_SENSING_LINKS",
    "franka_sensing_agents",
    "sample_franka_configurations",
]
