"""Robots as tactile sensors: DH and URDF chains, link shapes and virtual agents (Ch. 3); the whole-body
ergodic controllers that drive them are :mod:`heatfields.ergodic.wholebody`."""

from .chain import SerialChain, damped_pinv, manipulability
from .meshes import bounding_capsule, mesh_capsules, mesh_poisson_disk_sample
from .robot import (
    FRANKA_ACCELERATION,
    FRANKA_JERK,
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
from .urdf import BUNDLED_TIPS, BUNDLED_URDFS, JointChain, bundled_urdf, load_bundled, load_urdf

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
    "FRANKA_ACCELERATION",
    "FRANKA_JERK",
    "JointChain",
    "load_urdf",
    "bundled_urdf",
    "BUNDLED_URDFS",
    "BUNDLED_TIPS",
    "load_bundled",
    "bounding_capsule",
    "mesh_capsules",
    "mesh_poisson_disk_sample",
    "Capsule",
    "LinkGeometry",
    "poisson_disk_sample",
    "FRANKA_SENSING_LINKS",
    "franka_sensing_agents",
    "sample_franka_configurations",
]
