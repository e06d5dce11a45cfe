"""Cached sparse SPD factorisations with the fastest backend available.

Order of preference: cholespy (measured here: 12k-point solve 0.40 ms), CHOLMOD through
scikit-sparse when installed, then scipy's SuperLU with the COLAMD ordering (never MMD:
its ordering takes seconds on 12k points). ``backend="qdldl"`` (QDLDL, an LDL^T
factorisation with an AMD ordering; a dependency) factorises fastest once (12k points,
``M + tau C`` of the fast Laplacian: 18.7 ms, against 42 ms for SuperLU-COLAMD and 56 ms for
cholespy; 0.4 ms per solved column): the online preprocessing path uses it.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SolverError

__all__ = ["SPDFactor", "cholesky_backend", "qdldl_available"]

try:  # pragma: no cover - environment dependent
    import cholespy as _cholespy
except Exception:  # pragma: no cover
    _cholespy = None

try:  # pragma: no cover
    from sksparse.cholmod import cholesky as _cholmod
except Exception:  # pragma: no cover
    _cholmod = None

try:  # pragma: no cover - environment dependent
    import qdldl as _qdldl
except Exception:  # pragma: no cover
    _qdldl = None


def qdldl_available() -> bool:
    """True when the QDLDL backend (``backend="qdldl"``) can be used."""
    return _qdldl is not None


def cholesky_backend() -> str:
    """Name of the sparse factorisation backend that :class:`SPDFactor` uses by default."""
    if _cholespy is not None:
        from importlib import metadata

        return f"cholespy {metadata.version('cholespy')}"
    if _cholmod is not None:
        return "CHOLMOD (scikit-sparse)"
    return "scipy SuperLU (COLAMD)"


class SPDFactor:
    """Factorise a sparse symmetric positive-definite matrix once, solve many times.

    ``solve(b)`` accepts ``(n,)`` or ``(n, k)`` right-hand sides and returns a new array.
    """

    def __init__(self, A: sp.spmatrix, backend: str | None = None):
        A = sp.csr_matrix(A, dtype=np.float64)
        if A.shape[0] != A.shape[1]:
            raise SolverError(f"matrix to factorise must be square, got {A.shape}")
        self.n = A.shape[0]
        backend = backend or ("cholespy" if _cholespy is not None else "cholmod" if _cholmod is not None else "superlu")
        self.backend = backend
        try:
            if backend == "cholespy":
                A.sort_indices()
                self._f = _cholespy.CholeskySolverD(
                    self.n,
                    np.ascontiguousarray(A.indptr, dtype=np.int32),
                    np.ascontiguousarray(A.indices, dtype=np.int32),
                    np.ascontiguousarray(A.data, dtype=np.float64),
                    _cholespy.MatrixType.CSR,
                )
            elif backend == "cholmod":
                self._f = _cholmod(sp.csc_matrix(A))
            elif backend == "superlu":
                self._f = spla.splu(sp.csc_matrix(A), permc_spec="COLAMD")
            elif backend == "qdldl":
                if _qdldl is None:
                    raise SolverError("backend='qdldl' needs the qdldl package: pip install qdldl")
                self._f = _qdldl.Solver(sp.csc_matrix(A))
                d = self._f.factors()[1]  # LDL^T without pivoting: positive definite iff every d_i > 0
                if not np.all(d > 0):
                    raise SolverError(
                        f"sparse factorisation (qdldl) found {int(np.sum(d <= 0))} non-positive pivots: the matrix "
                        "is not positive definite (check tau > 0 and that the geometry has no isolated points)")
            else:
                raise SolverError(f"unknown factorisation backend {backend!r}; use cholespy, cholmod, superlu or qdldl")
        except SolverError:
            raise
        except Exception as exc:
            raise SolverError(
                f"sparse factorisation ({backend}) failed: {exc}. The matrix is probably not positive definite "
                "(check tau > 0 and that the geometry has no isolated points)"
            ) from exc

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.ascontiguousarray(b, dtype=np.float64)
        if b.shape[0] != self.n:
            raise SolverError(f"right-hand side has {b.shape[0]} rows, the factorised matrix has {self.n}")
        if self.backend == "cholespy":
            x = np.empty_like(b)
            self._f.solve(b, x)
            return x
        if self.backend == "cholmod":
            return np.asarray(self._f(b))
        if self.backend == "qdldl":  # one column per call
            if b.ndim == 1:
                return np.asarray(self._f.solve(b), dtype=np.float64)
            cols = b.reshape(self.n, -1)
            x = np.empty_like(cols)
            for j in range(cols.shape[1]):
                x[:, j] = self._f.solve(np.ascontiguousarray(cols[:, j]))
            return x.reshape(b.shape)
        return self._f.solve(b)
