"""Diffused orientation fields (thesis Ch. 6, App. B): surface frames from keypoints,
workspace frames by Walk on Spheres, keypoint extraction, alternatives and baselines."""

from .alternatives import directed_keypoint_field, oriented_keypoint_field, orthonormalize, vector_diffusion_frames
from .baselines import (
    euclidean_diffusion_frames,
    nearest_frame_baseline,
    vector_projection_frames,
)
from .compare import SliceComparison, compare_on_slice
from .fastquery import CompiledQuery, FrameGrid, OnePointResult
from .keypoints import AutoKeypoints, Keypoints, auto_keypoints, boundary_keypoints, elongation
from .scene import FieldQuery, FieldScene
from .smoothness import (
    SingularityReport,
    SmoothnessStats,
    find_singularities,
    grid_deviation_map,
    grid_slice,
    grid_smoothness,
    neighbour_angles,
    poincare_index,
    surface_smoothness,
)
from .surface import OrientationField, frames_from_directions, orthonormal_check

__all__ = [
    "OrientationField",
    "FieldScene",
    "FieldQuery",
    "CompiledQuery",
    "FrameGrid",
    "OnePointResult",
    "Keypoints",
    "AutoKeypoints",
    "auto_keypoints",
    "boundary_keypoints",
    "elongation",
    "frames_from_directions",
    "orthonormal_check",
    "directed_keypoint_field",
    "oriented_keypoint_field",
    "orthonormalize",
    "vector_diffusion_frames",
    "nearest_frame_baseline",
    "vector_projection_frames",
    "euclidean_diffusion_frames",
    "SmoothnessStats",
    "SingularityReport",
    "grid_slice",
    "grid_smoothness",
    "neighbour_angles",
    "surface_smoothness",
    "find_singularities",
    "grid_deviation_map",
    "poincare_index",
    "compare_on_slice",
    "SliceComparison",
]
