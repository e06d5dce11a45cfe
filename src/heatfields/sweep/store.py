"""Task identity and the record store: one JSON file per (parameters, seed) unit.

A unit's identity is the SHA-256 of its experiment name, parameters, seed and the package
version, so a record is reused only for exactly the same inputs and code release; changing a
parameter, adding seeds or upgrading heatfields computes new records beside the old ones.
Records are written atomically (temporary file + rename), so a killed sweep leaves only
complete records and a rerun skips them.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from .._io import write_json
from ..errors import InputError

__all__ = ["package_version", "task_id", "RecordStore"]


def package_version() -> str:
    """The installed heatfields version (``heatfields._version`` when present)."""
    try:
        from .._version import __version__

        return str(__version__)
    except ImportError:
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("heatfields")
        except PackageNotFoundError:  # pragma: no cover - running from a source tree
            return "0+unknown"


def _plain(obj: Any) -> Any:
    if isinstance(obj, (np.generic, np.ndarray)):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} {obj!r} is not a JSON value")


def _canonical(obj: Any) -> str:
    try:
        return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, default=_plain)
    except (TypeError, ValueError) as exc:
        raise InputError(f"sweep parameters must be JSON values (strings, finite numbers, booleans): {exc}") from None


def task_id(experiment: str, params: dict, seed: int, version: str | None = None) -> str:
    """Content hash (32 hex digits) of ``experiment``, ``params``, ``seed`` and the version."""
    key = {"experiment": experiment, "params": params, "seed": int(seed),
           "version": package_version() if version is None else version}
    return hashlib.sha256(_canonical(key).encode()).hexdigest()[:32]


class RecordStore:
    """Records under ``root/records/<id>.json``.

    A record: ``{"id", "experiment", "params", "cell", "seed", "version", "status"
    ("ok" | "failed"), "attempts", "metrics" (ok), "error" + "traceback" (failed), "seconds",
    "worker"}``.
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.dir = self.root / "records"

    def path(self, tid: str) -> Path:
        return self.dir / f"{tid}.json"

    def load(self, tid: str) -> dict | None:
        """The record of ``tid``, or None when absent or unreadable (recomputed then)."""
        p = self.path(tid)
        try:
            rec = json.loads(p.read_text())
        except FileNotFoundError:
            return None
        except (OSError, json.JSONDecodeError):
            return None
        return rec if isinstance(rec, dict) and rec.get("id") == tid else None

    def write(self, record: dict) -> Path:
        return write_json(self.path(record["id"]), record)
