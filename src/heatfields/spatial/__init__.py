"""heatfields.spatial: the one home of spatial queries.

* :class:`KDTree` (pykdtree or scipy, with the package's one small-batch policy
  :data:`SMALL_BATCH`), always returning ``(dist, idx)``;
* :class:`KDForest` / :func:`kd_nearest`: a static numba k-d forest (one tree per cloud in flat
  arrays) for nearest-sample queries inside compiled walkers;
* :class:`TriangleBVH` / :func:`closest_points_on_triangles`: exact closest points on triangles;
* :class:`VoxelIndex` / :func:`voxel_knn`: exact voxel-grid k-nearest neighbours callable from
  numba kernels (the surface controllers' per-step search).

Nothing here imports any other heatfields package but the base layer.
"""

from .bvh import TriangleBVH, bvh_nearest_d2, closest_points_on_triangles
from .kdforest import STACK, KDForest, kd_nearest, knn_nearest, neighbour_lists
from .kdtree import SMALL_BATCH, KDTree, kdtree_backend
from .voxel import VoxelIndex, select_smallest, voxel_knn

__all__ = [
    "KDTree",
    "SMALL_BATCH",
    "kdtree_backend",
    "KDForest",
    "kd_nearest",
    "knn_nearest",
    "neighbour_lists",
    "STACK",
    "TriangleBVH",
    "closest_points_on_triangles",
    "bvh_nearest_d2",
    "VoxelIndex",
    "voxel_knn",
    "select_smallest",
]
