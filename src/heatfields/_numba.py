"""Optional numba: ``njit`` falls back to the plain Python function when numba is missing
or disabled with ``HEATFIELDS_DISABLE_NUMBA=1`` (used to test compiled kernels against
their pure-Python twins)."""

from __future__ import annotations

import os

__all__ = ["njit", "prange", "HAVE_NUMBA", "numba_status"]

_DISABLED = bool(os.environ.get("HEATFIELDS_DISABLE_NUMBA"))
try:  # pragma: no cover - depends on the environment
    if _DISABLED:
        raise ImportError
    import numba as _nb

    HAVE_NUMBA = True

    def njit(*args, **kwargs):
        kwargs.setdefault("cache", True)
        return _nb.njit(*args, **kwargs)

    prange = _nb.prange
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda f: f

    prange = range  # type: ignore[misc]


def numba_status() -> str:
    if HAVE_NUMBA:
        import numba

        return f"active (numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} threads)"  # type: ignore[attr-defined]
    return "disabled (HEATFIELDS_DISABLE_NUMBA set)" if _DISABLED else "not installed (pure Python fallback)"
