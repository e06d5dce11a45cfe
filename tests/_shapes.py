"""Tiny deterministic shapes for the core tests (independent of heatfields.geometry.shapes)."""

import numpy as np


def fibonacci_sphere(n: int, radius: float = 1.0) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return radius * np.c_[np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)]


def jittered_square(n_side: int, size: float = 1.0, jitter: float = 0.2, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    g = (np.arange(n_side) + 0.5) / n_side
    x, y = np.meshgrid(g, g, indexing="ij")
    p = np.c_[x.ravel(), y.ravel()] + rng.uniform(-jitter, jitter, (n_side * n_side, 2)) / n_side
    return np.c_[size * (p - 0.5), np.zeros(len(p))]


def random_rotation(seed: int = 0) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.random(random_state=seed).as_matrix()
