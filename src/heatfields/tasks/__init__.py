"""Shape-invariant local action primitives (thesis Sec. 6.2.4, Eq. 6.7): slicing, peeling and
coverage as closed-loop policies in the local frames of a diffused orientation field."""

from .controller import Trajectory, express_in_frames, numba_threads, rollout, start_position, trajectory_stats
from .primitives import Cover, Follow, LocalPrimitive, Observation, Peel, Slice

__all__ = [
    "LocalPrimitive",
    "Observation",
    "Peel",
    "Slice",
    "Cover",
    "Follow",
    "Trajectory",
    "rollout",
    "trajectory_stats",
    "express_in_frames",
    "numba_threads",
    "start_position",
]
