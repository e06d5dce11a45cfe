"""Demonstrations and the retrieval-based imitation policy (thesis Sec. 5.3).

A demonstration is a sequence of end-effector poses ``(T_i, 4, 4)`` with matching
observations ``(T_i, d)`` (by default the positions). The retrieval policy finds the ``N``
observations of the dataset nearest to the current one and returns, for each, the action
chunk of the following ``horizon + 1`` poses of that demonstration (padded with its last
pose), i.e. the sample set ``S_t = {{x_{t+k}^(i)}_{k=0}^{T_i}}_{i=1}^N`` of the thesis. The time
index of the nearest observation gives the estimated phase ``s_hat`` of Eq. 5.2.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import as_finite_array, check_int
from ..errors import InputError
from ..lie import as_poses
from ..spatial import KDTree

__all__ = ["DemonstrationSet", "Retrieval", "RetrievalPolicy"]


@dataclass
class Retrieval:
    """Chunks retrieved for one observation.

    Attributes:
        chunks: ``(N, horizon + 1, 4, 4)`` action chunks (poses).
        demo: ``(N,)`` demonstration index of each chunk.
        index: ``(N,)`` time index of the retrieved observation in its demonstration.
        phase: ``(N,)`` normalised phase ``index / (T_i - 1)`` in [0, 1].
        distance: ``(N,)`` observation-space distance to the query, ascending.
    """

    chunks: np.ndarray
    demo: np.ndarray
    index: np.ndarray
    phase: np.ndarray
    distance: np.ndarray


class DemonstrationSet:
    """Demonstrated pose trajectories with observations, indexed for nearest-neighbour retrieval.

    Args:
        poses: sequence of ``(T_i, 4, 4)`` pose trajectories (``T_i >= 2``), at least one.
        observations: optional sequence of ``(T_i, d)`` observation features (same ``d`` for
            all); defaults to the positions ``poses[i][:, :3, 3]``.

    Raises :class:`InputError` for an empty set, NaN, invalid rotations (non-orthonormal,
    reflections), bad homogeneous rows or mismatched lengths.
    """

    def __init__(self, poses: Sequence[Any], observations: Sequence[Any] | None = None):
        if isinstance(poses, np.ndarray) and poses.ndim == 3:
            poses = [poses]
        if poses is None or len(poses) == 0:
            raise InputError("demonstrations are empty: give at least one (T, 4, 4) pose trajectory")
        demos = []
        for i, P in enumerate(poses):
            A = as_poses(P, f"demonstration {i}")
            if A.ndim != 3 or A.shape[0] < 2:
                raise InputError(f"demonstration {i} must have shape (T, 4, 4) with T >= 2 poses, got {A.shape}")
            A = np.ascontiguousarray(A)
            A.setflags(write=False)
            demos.append(A)
        if observations is None:
            obs = [np.ascontiguousarray(D[:, :3, 3]) for D in demos]
        else:
            if len(observations) != len(demos):
                raise InputError(f"got {len(observations)} observation sequences for {len(demos)} demonstrations")
            obs = []
            for i, (O, D) in enumerate(zip(observations, demos)):
                a = as_finite_array(O, f"observations {i}")
                if a.ndim == 1:
                    a = a[:, None]
                if a.ndim != 2 or a.shape[0] != len(D):
                    raise InputError(f"observations {i} must have shape ({len(D)}, d), got {a.shape}")
                obs.append(np.ascontiguousarray(a))
            if len({o.shape[1] for o in obs}) != 1:
                raise InputError("all observation sequences must have the same feature dimension d")
        self.demos: list[np.ndarray] = demos
        self.observations: list[np.ndarray] = obs
        self.dim = obs[0].shape[1]
        self._all_obs = np.concatenate(obs)
        self._demo_of = np.concatenate([np.full(len(o), i) for i, o in enumerate(obs)])
        self._time_of = np.concatenate([np.arange(len(o)) for o in obs])
        # single-query retrieval goes to scipy's tree (spatial.SMALL_BATCH policy)
        self._tree = KDTree(self._all_obs)
        self._trees = [KDTree(o) for o in obs]

    def __len__(self) -> int:
        return len(self.demos)

    @property
    def lengths(self) -> np.ndarray:
        """``(n_demos,)`` number of poses in each demonstration."""
        return np.array([len(d) for d in self.demos])

    def all_poses(self) -> np.ndarray:
        """All demonstrated poses stacked, ``(sum T_i, 4, 4)``."""
        return np.concatenate(self.demos)

    def chunk(self, demo: int, index: int, horizon: int) -> np.ndarray:
        """Poses ``index .. index + horizon`` of demonstration ``demo`` (padded with the last), ``(horizon + 1, 4, 4)``."""
        D = self.demos[demo]
        idx = np.minimum(np.arange(index, index + horizon + 1), len(D) - 1)
        return D[idx]

    def retrieve(self, observation: Any, n: int = 1, horizon: int = 20, *, unique_demos: bool = False) -> Retrieval:
        """The ``n`` nearest observations and their action chunks of ``horizon + 1`` poses.

        With ``unique_demos`` at most one chunk per demonstration is returned (its nearest
        observation), which keeps the samples diverse when demonstrations are multimodal.
        """
        x = as_finite_array(observation, "observation").reshape(-1)
        if x.shape[0] != self.dim:
            raise InputError(f"observation must have {self.dim} features, got {x.shape[0]}")
        n = check_int(n, "n", minimum=1)
        horizon = check_int(horizon, "horizon", minimum=1)
        if unique_demos:
            res = [t.query(x, k=1) for t in self._trees]
            d = np.array([r[0] for r in res], dtype=np.float64)
            t_idx = np.array([r[1] for r in res], dtype=np.int64)
            order = np.argsort(d, kind="stable")[: min(n, len(self.demos))]
            demo, index, dist = order, t_idx[order], d[order]
        else:
            k = min(n, len(self._all_obs))
            d, i = self._tree.query(x, k=k)
            d = np.atleast_1d(np.asarray(d, dtype=np.float64)).reshape(-1)
            i = np.atleast_1d(np.asarray(i, dtype=np.int64)).reshape(-1)
            demo, index, dist = self._demo_of[i], self._time_of[i], d
        chunks = np.stack([self.chunk(int(a), int(b), horizon) for a, b in zip(demo, index)])
        phase = index / (self.lengths[demo] - 1)
        return Retrieval(chunks=chunks, demo=np.asarray(demo), index=np.asarray(index), phase=phase, distance=np.asarray(dist))


class RetrievalPolicy:
    """Retrieval-based imitation policy: observation -> ``N`` action chunks of SE(3) poses.

    A black-box sampler of observation-conditioned action trajectories (thesis Sec. 5.3):
    ``policy(observation)`` returns a :class:`Retrieval` with ``n_neighbors`` chunks of
    ``horizon + 1`` poses each.
    """

    def __init__(self, dataset: DemonstrationSet, n_neighbors: int = 5, horizon: int = 20, *, unique_demos: bool = False):
        if not isinstance(dataset, DemonstrationSet):
            raise InputError(f"dataset must be a DemonstrationSet, got {type(dataset).__name__}")
        self.dataset = dataset
        self.n_neighbors = check_int(n_neighbors, "n_neighbors", minimum=1)
        self.horizon = check_int(horizon, "horizon", minimum=1)
        self.unique_demos = bool(unique_demos)

    def __call__(self, observation: Any) -> Retrieval:
        return self.dataset.retrieve(observation, self.n_neighbors, self.horizon, unique_demos=self.unique_demos)
