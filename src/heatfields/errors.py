"""Exception hierarchy of heatfields.

Every error raised on purpose by the library derives from :class:`HeatfieldsError`, so a
caller can catch one type. Subclasses also derive from the matching builtin (``ValueError``,
``OSError``, ...) so generic handlers keep working. Messages say what was received and how
to fix it.
"""

from __future__ import annotations

__all__ = [
    "HeatfieldsError",
    "InputError",
    "RenamedArgumentError",
    "GeometryError",
    "SolverError",
    "StabilityError",
    "FileFormatError",
    "MissingDependencyError",
    "TaskFailedError",
    "HeatfieldsWarning",
    "DegenerateResultWarning",
    "ClampedParameterWarning",
    "UnitsWarning",
]


class HeatfieldsError(Exception):
    """Root of every exception raised by heatfields."""


class InputError(HeatfieldsError, ValueError):
    """An argument has the wrong shape, type, range, or contains NaN / inf."""


class RenamedArgumentError(InputError, TypeError):
    """A keyword argument was renamed; the message names the new one (e.g. ``t_factor`` -> ``beta``)."""


class GeometryError(HeatfieldsError, ValueError):
    """The geometry is degenerate for the requested operation (too few points, duplicates,
    collinear or disconnected clouds, a query inside an object, ...)."""


class SolverError(HeatfieldsError, RuntimeError):
    """A numerical solver failed (factorisation, eigen-solver, non-convergence)."""


class StabilityError(HeatfieldsError, ValueError):
    """An explicit time step violates its stability (CFL) bound."""


class FileFormatError(HeatfieldsError, OSError):
    """A file could not be read or written: unknown extension, truncated or malformed."""


class MissingDependencyError(HeatfieldsError, ImportError):
    """An optional dependency needed for a feature is not installed."""


class TaskFailedError(HeatfieldsError, RuntimeError):
    """The computation ran but its result is unusable: a controller stalled or lost contact,
    a solver did not converge, a field is singular almost everywhere. The command line maps it
    to exit status 1 (bad usage or input is 2)."""


class HeatfieldsWarning(UserWarning):
    """Warnings emitted by heatfields (e.g. a degenerate but recoverable input)."""


class DegenerateResultWarning(HeatfieldsWarning):
    """A result was computed but part of it is degenerate (singular frames, unreachable
    geodesic regions, boundary keypoints on a closed surface, ...); the message says how much."""


class ClampedParameterWarning(HeatfieldsWarning):
    """A parameter was outside what the data supports and was clamped; the message gives the
    value asked for and the value used."""


class UnitsWarning(HeatfieldsWarning):
    """The input's extent suggests other units than assumed (e.g. a millimetre scan read as metres)."""

