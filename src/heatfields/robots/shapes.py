"""Link shapes approximated by capsules, and Poisson-disk sampling of virtual agents on them.

A :class:`~heatfields.geometry.primitives.Capsule` (the one capsule of heatfields) is the set of points within ``radius`` of the segment ``p0 p1`` (given in a
link's frame [m]); ``radius = 0`` is a bare segment (the links of a planar arm). A
:class:`LinkGeometry` is a union of capsules with a volume (the sum of the capsule volumes,
overlaps counted twice; the capsules of the bundled robots barely overlap), a centre of mass
(the volume-weighted centroid, uniform density) and virtual agents sampled on its surface.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import as_finite_array, as_rng, check_positive
from ..errors import InputError
from ..geometry.primitives import Capsule
from ..spatial import KDTree

__all__ = ["Capsule", "LinkGeometry", "poisson_disk_sample"]


def poisson_disk_sample(capsules, spacing: float, rng=None, oversample: int = 30, max_candidates: int = 400_000) -> np.ndarray:
    """Points on the surface of a union of capsules with pairwise distance >= ``spacing`` [m].

    Sample elimination: ``oversample`` candidates per ``spacing^2`` of area (per ``spacing`` of
    length for segments) are drawn uniformly, candidates strictly inside another capsule of the
    union are dropped, and a greedy pass in random order keeps a candidate only if no kept
    point lies within ``spacing``. Deterministic for a given ``rng``.

    Returns:
        ``(P, 3)`` points in the capsules' frame [m].
    """
    rng = as_rng(rng)
    spacing = check_positive(spacing, "spacing")
    caps = list(capsules)
    if not caps:
        raise InputError("poisson_disk_sample needs at least one capsule")
    segments_only = all(c.radius == 0 for c in caps)
    cands = []
    for c in caps:
        unit = spacing if c.radius == 0 else spacing**2
        n = int(min(max(oversample * c.area / unit, 8), max_candidates))
        cands.append(c.sample_surface(n, rng))
    P = np.concatenate(cands)
    if len(caps) > 1 and not segments_only:
        inside = np.zeros(len(P), dtype=bool)
        for c in caps:
            if c.radius == 0:
                continue
            inside |= c.signed_distance(P) < -1e-9
        P = P[~inside]
    return thin_to_spacing(P[rng.permutation(len(P))], spacing)


def thin_to_spacing(P: np.ndarray, spacing: float) -> np.ndarray:
    """Sample elimination: visit the candidates ``P`` in their order (give them in random order)
    and keep one unless a kept point lies within ``spacing``; the kept points are pairwise at
    least ``spacing`` apart and every candidate is within ``spacing`` of one."""
    tree = KDTree(P)
    removed = np.zeros(len(P), dtype=bool)
    keep = []
    neighbours = tree.query_ball(P, spacing * (1 - 1e-12))
    for i in range(len(P)):
        if removed[i]:
            continue
        keep.append(i)
        removed[neighbours[i]] = True
    return P[np.asarray(keep, dtype=np.int64)]


@dataclass
class LinkGeometry:
    """Shape of one link: a union of :class:`Capsule` in the link frame.

    Attributes:
        capsules: the capsules (collision barriers, volume and centre of mass).
        com: ``(3,)`` centre of mass in the link frame [m]; default the volume-weighted
            capsule centroid (the length-weighted midpoint for bare segments).
        mesh: optional link-frame triangle mesh (a ``trimesh.Trimesh``, e.g. the URDF's collision
            mesh); agents can be sampled on it (``sample_agents(..., surface="mesh")``).
    """

    capsules: list
    com: np.ndarray | None = None
    _volume: float | None = field(default=None, repr=False)
    mesh: Any = field(default=None, repr=False)

    def __post_init__(self):
        self.capsules = list(self.capsules)
        if not self.capsules or not all(isinstance(c, Capsule) for c in self.capsules):
            raise InputError("LinkGeometry needs a non-empty list of Capsule")
        if self.com is None:
            vols = np.array([c.volume for c in self.capsules])
            wts = vols if vols.sum() > 0 else np.array([c.length for c in self.capsules])
            self.com = (wts[:, None] * np.array([c.centroid for c in self.capsules])).sum(0) / wts.sum()
        else:
            self.com = as_finite_array(self.com, "com", shape=(3,))

    @property
    def volume(self) -> float:
        """Sum of capsule volumes [m^3] (the ``v_j`` of Eq. 3.9); for bare segments, the length [m]."""
        if self._volume is not None:
            return self._volume
        v = float(sum(c.volume for c in self.capsules))
        return v if v > 0 else float(sum(c.length for c in self.capsules))

    @property
    def area(self) -> float:
        return float(sum(c.area for c in self.capsules))

    def sample_agents(self, spacing: float, rng=None, surface: str = "capsules") -> np.ndarray:
        """Virtual agents ``(P, 3)`` on the link surface, at least ``spacing`` [m] apart.

        ``surface="capsules"``: bare segments get evenly spaced points (both ends included);
        capsules get Poisson-disk samples (:func:`poisson_disk_sample`). ``surface="mesh"``:
        area-uniform Poisson-disk samples on :attr:`mesh`
        (:func:`~heatfields.robots.meshes.mesh_poisson_disk_sample`).
        """
        spacing = check_positive(spacing, "spacing")
        if surface not in ("capsules", "mesh"):
            raise InputError(f"surface must be 'capsules' or 'mesh', got {surface!r}")
        if surface == "mesh":
            if self.mesh is None:
                raise InputError("this link has no mesh (load a URDF with mesh collision shapes, or sample on the "
                                 "capsules with surface='capsules')")
            from .meshes import mesh_poisson_disk_sample

            return mesh_poisson_disk_sample(self.mesh, spacing, rng)
        if all(c.radius == 0 for c in self.capsules):
            pts = []
            for c in self.capsules:
                m = max(int(np.floor(c.length / spacing + 1e-9)), 1)
                t = np.linspace(0.0, 1.0, m + 1)
                pts.append(c.p0 + t[:, None] * (c.p1 - c.p0))
            return np.concatenate(pts)
        return poisson_disk_sample(self.capsules, spacing, rng)

    def distance(self, points) -> np.ndarray:
        """Signed distance ``(N,)`` [m] of link-frame points to the union surface."""
        return np.min(np.stack([c.signed_distance(points) for c in self.capsules]), axis=0)
