"""Counter-based random numbers shared by the compiled and the numpy walkers.

Every walker owns a 64-bit key, ``key = splitmix64(seed + gid * GOLDEN)`` for its global id
``gid`` (query index * n_walks + walk index), and its ``c``-th uniform is
``splitmix64(key + (c + 1) * GOLDEN) >> 11`` scaled to ``[0, 1)`` (SplitMix64, Steele et al.
2014: a Weyl sequence through a strong 64-bit finaliser). Draw ``c`` of step ``s`` is
``c = s * DRAWS_PER_STEP + k``. Because a uniform depends only on (seed, walker, step, k),
the numba kernel (one walker at a time) and the numpy path (all live walkers one step at a
time) consume identical numbers and trace identical walks, whatever the order of evaluation
or the number of threads.
"""

from __future__ import annotations

import numpy as np

from .._numba import njit

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53
DRAWS_PER_STEP = 5  # sphere step: 0 (cos polar), 1 (azimuth); exterior jump: 2 (return), 3 (polar), 4 (azimuth)


def _mix_np(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def walker_keys_np(seed: int, gid: np.ndarray) -> np.ndarray:
    """``(M,)`` uint64 keys of the walkers with global ids ``gid`` (M,)."""
    with np.errstate(over="ignore"):
        return _mix_np(np.uint64(seed) + np.asarray(gid, dtype=np.uint64) * GOLDEN)


def uniform_np(keys: np.ndarray, counter: np.ndarray | int) -> np.ndarray:
    """``(M,)`` uniforms in [0, 1) for ``keys`` (M,) at ``counter`` (scalar or (M,))."""
    with np.errstate(over="ignore"):
        c = np.asarray(counter, dtype=np.uint64) + np.uint64(1)
        z = _mix_np(keys + c * GOLDEN)
    return (z >> _S11).astype(np.float64) * _INV53


@njit(inline="always")
def _mix_nb(z):
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(inline="always")
def walker_key_nb(seed, gid):
    return _mix_nb(np.uint64(seed) + np.uint64(gid) * np.uint64(0x9E3779B97F4A7C15))


@njit(inline="always")
def uniform_nb(key, counter):
    z = _mix_nb(key + (np.uint64(counter) + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15))
    return np.float64(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)
