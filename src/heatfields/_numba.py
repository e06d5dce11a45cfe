"""Optional numba: ``njit`` falls back to the plain Python function when numba is missing
or disabled with ``HEATFIELDS_DISABLE_NUMBA=1`` (used to test compiled kernels against
their pure-Python twins)."""

from __future__ import annotations

import os

__all__ = ["njit", "prange", "HAVE_NUMBA", "numba_status", "cache_is_cold"]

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


def cache_is_cold(root: str | None = None) -> bool:
    """True when numba is active and no compiled kernel of the package is cached yet (no
    ``*.nbi`` index under ``root``, default the package folder, which must be writable: that is
    where numba keeps the cache unless ``NUMBA_CACHE_DIR`` is set, and then this says False).
    The first command on a fresh install then compiles its kernels, about a minute in all."""
    if not HAVE_NUMBA or (root is None and os.environ.get("NUMBA_CACHE_DIR")):
        return False
    root = root if root is not None else os.path.dirname(os.path.abspath(__file__))
    if not os.access(root, os.W_OK):
        return False
    for dirpath, _dirs, files in os.walk(root):
        if os.path.basename(dirpath) == "__pycache__" and any(f.endswith(".nbi") for f in files):
            return False
    return True
