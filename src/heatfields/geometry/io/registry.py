"""The format registry: file suffix -> reader / writer.

Each :class:`FileFormat` names its reader ``read(path, **options) -> GeometryData`` and writer
``write(path, data, **options)`` and the options each accepts; :func:`heatfields.geometry.io.load_data`
and :func:`~heatfields.geometry.io.save` look formats up here, so a new format is one
:func:`register_format` call.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ...errors import FileFormatError

__all__ = ["FileFormat", "register_format", "get_format", "format_of", "FORMATS", "SUPPORTED_FORMATS"]


@dataclass(frozen=True)
class FileFormat:
    """One file format.

    Attributes:
        name: short name ("ply", "stl", ...), also accepted as ``format=``.
        suffixes: file extensions (lower case, with the dot) that select it.
        read: ``read(path, **options) -> GeometryData``, or None for a write-only format.
        write: ``write(path, data, **options)``, or None for a read-only format.
        read_options / write_options: the keyword options the reader / writer accepts
            (others given to ``load_data`` / ``save`` do not apply to this format).
        description: one line for listings.
    """

    name: str
    suffixes: tuple[str, ...]
    read: Callable | None
    write: Callable | None
    read_options: tuple[str, ...] = ()
    write_options: tuple[str, ...] = ()
    description: str = ""


#: name -> :class:`FileFormat`
FORMATS: dict[str, FileFormat] = {}
#: suffix -> format name (e.g. ``".txt" -> "xyz"``)
SUPPORTED_FORMATS: dict[str, str] = {}


def register_format(fmt: FileFormat) -> None:
    """Add (or replace) a format and its suffixes."""
    FORMATS[fmt.name] = fmt
    for s in fmt.suffixes:
        SUPPORTED_FORMATS[s.lower()] = fmt.name


def get_format(name: str) -> FileFormat:
    """The registered format called ``name`` (a leading dot and upper case are accepted)."""
    f = str(name).lower().lstrip(".")
    if f not in FORMATS:
        raise FileFormatError(f"unknown format {name!r}; supported: {sorted(FORMATS)}")
    return FORMATS[f]


def format_of(path: Path, fmt: str | None = None) -> FileFormat:
    """The format of ``path``: ``fmt`` when given, else the one registered for its suffix."""
    if fmt is not None:
        try:
            return get_format(fmt)
        except FileFormatError:
            raise FileFormatError(f"{path}: unknown format {fmt!r}; supported: {sorted(FORMATS)}") from None
    ext = path.suffix.lower()
    if ext not in SUPPORTED_FORMATS:
        raise FileFormatError(
            f"{path}: unknown file extension {ext or '(none)'!r}; supported: {', '.join(SUPPORTED_FORMATS)} "
            "(or pass format=...)"
        )
    return FORMATS[SUPPORTED_FORMATS[ext]]
