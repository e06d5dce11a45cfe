"""heatfields.geometry: point clouds, meshes, procedural shapes, deformations, noise and file I/O.

Procedural shapes live in the :mod:`heatfields.geometry.shapes` namespace (``shapes.pear(...)``)
so that their lower-case names do not shadow the primitives (``Sphere``, ``Capsule``).
"""

from . import deform, noise, shapes
from .deform import Bend, Compose, Deformation, Scale, Twist, random_deformation
from .io import GeometryData, load, load_data, save, target_mask, target_weights
from .mesh import Mesh
from .noise import (
    gaussian_noise,
    half_mask,
    holes_mask,
    perturb_keypoints,
    random_holes,
    remove_half,
    topological_noise,
    voxel_downsample,
)
from .pointcloud import PointCloud
from .shapes import ShapeCloud, capsule_mesh, icosphere, phantom_stiffness

__all__ = [
    "PointCloud",
    # mesh
    "Mesh",
    # io
    "GeometryData",
    "load",
    "load_data",
    "save",
    "target_weights",
    "target_mask",
    # shapes (module + the most used names)
    "shapes",
    "ShapeCloud",
    "icosphere",
    "capsule_mesh",
    "phantom_stiffness",
    # deformations
    "deform",
    "Deformation",
    "Scale",
    "Bend",
    "Twist",
    "Compose",
    "random_deformation",
    # noise
    "noise",
    "gaussian_noise",
    "holes_mask",
    "random_holes",
    "half_mask",
    "remove_half",
    "topological_noise",
    "perturb_keypoints",
    "voxel_downsample",
]

# ---- other modules of this package (owned by other engineers) are imported below this line ----
from .grid import Grid  # noqa: E402
from .primitives import Box, Capsule, Line, Plane, Primitive, Sphere  # noqa: E402

__all__ += ["Grid", "Primitive", "Plane", "Sphere", "Line", "Capsule", "Box"]

# ---- virtual depth camera (issue 9) ----
from .camera import DepthCamera, DepthScan, look_at, shape_mesh, virtual_scan  # noqa: E402

__all__ += ["DepthCamera", "DepthScan", "look_at", "shape_mesh", "virtual_scan"]
