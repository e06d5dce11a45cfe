"""Spatial search: exact voxel-grid k-nearest neighbours callable from numba kernels.

(arch-apps part; the lead merges it with arch-core's k-d tree, k-d forest and BVH exports.)
"""

from .voxel import VoxelIndex, select_smallest, voxel_knn

__all__ = ["VoxelIndex", "voxel_knn", "select_smallest"]
