"""Shape-invariant local action primitives (thesis Sec. 6.2.4, Eq. 6.7): slicing, peeling and
coverage as closed-loop policies in the local frames of a diffused orientation field; other
controllers in those frames (Sec. 6.3.3): teleoperation and batch iLQR; multi-object scenes
(Sec. 6.3.5) and clutter / occlusion reports (App. B.2.4)."""

from .controller import Trajectory, express_in_frames, numba_threads, rollout, start_position, trajectory_stats
from .ilqr import FieldCost, IlqrResult, batch_ilqr, follow_warm_start
from .primitives import Cover, Follow, LocalPrimitive, Observation, Peel, Slice
from .scenes import BowlScene, TaskRun, bowl_scene, piece_report, scoop_lift_carry_pour
from .smooth import SmoothedSurface
from .teleop import TeleopTrajectory, load_twists, map_twist, resample_twists, save_twists, teleoperate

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
    "map_twist",
    "teleoperate",
    "TeleopTrajectory",
    "load_twists",
    "save_twists",
    "resample_twists",
    "SmoothedSurface",
    "FieldCost",
    "IlqrResult",
    "batch_ilqr",
    "follow_warm_start",
    "BowlScene",
    "bowl_scene",
    "TaskRun",
    "scoop_lift_carry_pour",
    "piece_report",
]
