"""heatfields.spatial: the one home of spatial queries.

* :class:`KDTree` (pykdtree or scipy, with the package's one small-batch policy
  :data:`SMALL_BATCH`), always returning ``(dist, idx)``;
* :class:`KDForest` / :func:`kd_nearest`: a static numba k-d forest (one tree per cloud in flat
  arrays) for nearest-sample queries inside compiled walkers;
* :class:`TriangleBVH` / :func:`closest_points_on_triangles`: exact closest points on triangles.

Nothing here imports any other heatfields package but the base layer.
"""

from .bvh import TriangleBVH, closest_points_on_triangles
from .kdforest import STACK, KDForest, kd_nearest
from .kdtree import SMALL_BATCH, KDTree, kdtree_backend

__all__ = [
    "KDTree",
    "SMALL_BATCH",
    "kdtree_backend",
    "KDForest",
    "kd_nearest",
    "STACK",
    "TriangleBVH",
    "closest_points_on_triangles",
]
# voxel kNN (spatial/voxel.py) is added by the applications refactor; export it here.
