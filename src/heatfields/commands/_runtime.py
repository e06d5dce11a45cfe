"""The run-folder contract of the writing commands, and the warnings a command raised.

``RunFolder(root, name, overwrite=False, mode="atomic")`` is one run's output folder
``root/name``:

* ``prepare()`` (before any computation) checks ``root`` (not a file, not under a file,
  writable), refuses an existing non-empty ``root/name`` unless ``overwrite``, removes the
  staging folders that dead processes left beside it (reported on stderr) and returns the
  folder the command writes into: a hidden staging folder
  ``root/.heatfields-tmp-<name>-<pid>-<token>`` in ``atomic`` mode, ``root/name``
  itself in ``resume`` mode (sweeps and reproductions, which continue an unfinished folder);
* ``commit(manifest)`` writes ``run.json`` into it and, in ``atomic`` mode, renames it into
  place (replacing an old run only when ``overwrite``), so ``root/name`` is always one whole
  run; ``discard()`` removes the staging folder (an interrupted or crashed run leaves nothing).

``safe_name(text)`` makes a folder or file name that cannot leave its parent (``..npy`` ->
``npy``; separators, control characters and leading dots removed).

A command opts in by ``p.set_defaults(run_folder=fn)`` where ``fn(args) -> str`` gives the
run folder's name (usually the input file's stem); the CLI then sets ``args.out`` to the
folder from ``prepare()`` before calling the command and commits or discards it after.
``p.set_defaults(run_folder_parent=True)`` passes the parent instead (for code that appends the
name itself, as ``run_experiment`` does). ``manifest(...)`` builds the ``run.json`` content.

``Captured`` records the ``HeatfieldsWarning``s of a block (each printed once on stderr as
one ``warning:`` line, and listed in ``run.json``); ``capturing()`` tells inner code that such
a recorder is active, so it re-emits instead of printing its own copy.
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import shutil
import sys
import time
import warnings
from pathlib import Path
from typing import Any

from ..errors import InputError

__all__ = ["RunFolder", "safe_name", "stem_of", "input_files", "manifest", "Captured", "capturing", "check_output_file",
           "STAGING_PREFIX"]

STAGING_PREFIX = ".heatfields-tmp-"
_MANIFEST = "run.json"
_capture_depth = [0]


def safe_name(text: Any, default: str = "run") -> str:
    """A file or folder name from ``text`` that stays inside its parent folder: characters other
    than letters, digits, ``. _ - +`` become ``_``, leading dots and spaces are stripped (no
    hidden, ``.`` or ``..`` names), at most 120 characters; ``default`` when nothing is left."""
    s = re.sub(r"[^A-Za-z0-9._+\-]", "_", str(text))
    s = s.lstrip(". ").rstrip(" ")
    s = s[:120]
    return s if s and set(s) != {"."} else default


def stem_of(*attrs: str, default: str | None = None):
    """A ``run_folder`` function: the file stem of the first of ``args.<attr>`` that is set
    (made safe with :func:`safe_name`), else ``default`` (``None``: no run folder)."""

    def name(args) -> str | None:
        for a in attrs:
            v = getattr(args, a, None)
            if v is not None and not isinstance(v, bool):
                return safe_name(Path(str(v)).stem if not isinstance(v, Path) else v.stem)
        return default

    name.__doc__ = f"run folder named by the stem of --{attrs[0].replace('_', '-')}"
    return name


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


class RunFolder:
    """One run folder ``root/name`` (see the module docstring)."""

    def __init__(self, root: str | os.PathLike, name: str, *, overwrite: bool = False, mode: str = "atomic",
                 flag: str = "--out"):
        if mode not in ("atomic", "resume"):
            raise ValueError(f"mode must be 'atomic' or 'resume', got {mode!r}")
        self.root = Path(root)
        self.name = safe_name(name)
        self.final = self.root / self.name
        self.overwrite = overwrite
        self.mode = mode
        self.flag = flag
        self.staging: Path | None = None
        self.path: Path | None = None
        self.removed_stale: list[Path] = []
        self._created = False
        self._made_root: list[Path] = []

    # -- checks -------------------------------------------------------------------------
    def check_root(self) -> None:
        """InputError naming ``--out`` when ``root`` cannot hold folders (a file, under a file,
        not writable)."""
        root, flag = self.root, self.flag
        if root.exists() and not root.is_dir():
            raise InputError(f"{flag} {root}: is an existing file, not a folder; give a folder path")
        _check_writable_under(root, root, flag, "folder", "; give a folder you can write to")
        if self.final.exists() and not self.final.is_dir():
            raise InputError(f"{flag} {root}: {self.final} is an existing file where the run folder would go")

    def _clean_stale(self) -> None:
        if not self.root.is_dir():
            return
        for p in self.root.glob(f"{STAGING_PREFIX}{self.name}-*"):
            m = re.fullmatch(rf"{re.escape(STAGING_PREFIX)}{re.escape(self.name)}-(\d+)-[0-9a-f]+(?:\.old)?", p.name)
            if m is None or _pid_alive(int(m.group(1))):
                continue
            shutil.rmtree(p, ignore_errors=True)
            self.removed_stale.append(p)
            print(f"note: removed {p}, the unfinished output of an interrupted run (process {m.group(1)} is gone)",
                  file=sys.stderr)

    def prepare(self) -> Path:
        """Check, clean up and create the folder the command writes into; returns it."""
        self.check_root()
        self._clean_stale()
        self._made_root = [] if self.root.exists() else [p for p in [self.root, *self.root.parents] if not p.exists()]
        exists = self.final.is_dir() and any(self.final.iterdir())
        if exists and self.mode == "atomic" and not self.overwrite:
            raise InputError(f"{self.flag}: {self.final} already holds a run; pass --overwrite to replace it "
                             f"or give another {self.flag}")
        try:
            if self.mode == "resume":
                self._created = not self.final.exists()
                self.final.mkdir(parents=True, exist_ok=True)
                self.path = self.final
            else:
                token = os.urandom(4).hex()
                # a sibling of the final folder (same depth: relative links such as the shared
                # plotly.min.js stay right after the rename)
                self.staging = self.root / f"{STAGING_PREFIX}{self.name}-{os.getpid()}-{token}"
                self.path = self.staging
                self.path.mkdir(parents=True)
        except OSError as exc:
            raise InputError(f"{self.flag} {self.root}: cannot create the run folder: "
                             f"{exc.strerror or exc}") from None
        return self.path

    # -- end of a run -------------------------------------------------------------------
    def commit(self, manifest_data: dict | None = None) -> Path:
        """Write ``run.json`` and move the run into place; returns the final folder."""
        from .._io import write_json

        if self.path is None:
            raise RuntimeError("RunFolder.commit() before prepare()")
        if manifest_data is not None:
            write_json(self.path / _MANIFEST, manifest_data)
        if self.mode == "resume" or self.staging is None:
            return self.final
        old = None
        if self.final.exists():
            if not self.overwrite and any(self.final.iterdir()):
                raise InputError(f"{self.flag}: {self.final} appeared while this run was computing; its output "
                                 f"is left in {self.path} (pass --overwrite to replace)")
            old = self.staging.with_name(self.staging.name + ".old")
            os.replace(self.final, old)
        try:
            os.replace(self.path, self.final)
        except OSError as exc:
            if old is not None and exc.errno != errno.EXDEV:
                os.replace(old, self.final)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        self.staging = None
        return self.final

    def discard(self) -> None:
        """Remove the staging folder (an atomic run that did not finish leaves nothing)."""
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None
        elif self.mode == "resume" and self._created and self.final.is_dir() and not any(self.final.iterdir()):
            self.final.rmdir()  # made by prepare() and never written to
        for p in self._made_root:  # the --out folders prepare() made, when still empty
            try:
                p.rmdir()
            except OSError:
                break


def _sha256(path: Path, limit: int = 1 << 31) -> str | None:
    h = hashlib.sha256()
    n = 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
            n += len(chunk)
            if n > limit:
                return None
    return h.hexdigest()


def input_files(args) -> list[dict]:
    """The regular files named by ``args`` (any ``Path`` value, or a string naming an existing
    file, except ``out``), with size and sha256."""
    out = []
    for key, val in sorted(vars(args).items()):
        if key in ("out", "func", "run_folder") or key.startswith("_"):
            continue
        vals = val if isinstance(val, (list, tuple)) else [val]
        for v in vals:
            if not isinstance(v, (str, Path)) or (isinstance(v, str) and (not v or len(v) > 4096)):
                continue
            p = Path(v)
            try:
                if not p.is_file():
                    continue
                out.append({"flag": key, "path": str(p), "bytes": p.stat().st_size, "sha256": _sha256(p)})
            except OSError:
                continue
    return out


def manifest(*, command: str, argv: list[str], args, status: str, exit_code: int, reason: str | None,
             started: float, warnings_: list[dict], out: Path | None) -> dict:
    """The ``run.json`` content (see docs/cli.md)."""
    import platform

    import numpy as np

    from .._version import __version__

    try:
        import scipy

        scipy_v = scipy.__version__
    except ImportError:  # pragma: no cover
        scipy_v = None
    from .._progress import elapsed, stage_log

    opts = {k: (str(v) if isinstance(v, Path) else v) for k, v in sorted(vars(args).items())
            if k not in ("func", "run_folder", "run_folder_parent", "out") and not k.startswith("_")
            and (v is None or isinstance(v, (str, int, float, bool, Path, list, tuple)))}
    return {
        "command": command,
        "argv": ["heatfields", *argv],
        "options": opts,
        "seed": getattr(args, "seed", None),
        "status": status,
        "exit_code": exit_code,
        "reason": reason,
        "out": None if out is None else str(out),
        "inputs": input_files(args),
        "warnings": warnings_,
        "timings": {"wall_s": time.time() - started, "since_clock_s": elapsed(), "stages": stage_log()},
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
        "versions": {"heatfields": __version__, "python": platform.python_version(), "numpy": np.__version__,
                     "scipy": scipy_v, "platform": platform.platform()},
    }


def capturing() -> bool:
    """True inside a ``Captured`` block (the CLI's recorder of warnings)."""
    return _capture_depth[0] > 0


class Captured:
    """Record the ``HeatfieldsWarning``s raised in the block and print each distinct one once on
    stderr, when it happens, as ``warning: <message> [<Category>]`` (other warnings go through
    to Python's usual display)."""

    def __init__(self, echo: bool = True):
        self.records: list[dict] = []
        self._seen: set[tuple[str, str]] = set()
        self.echo = echo

    def __enter__(self) -> Captured:
        from ..errors import HeatfieldsWarning

        self._cm = warnings.catch_warnings()
        self._cm.__enter__()
        warnings.simplefilter("always", HeatfieldsWarning)
        original = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if not issubclass(category, HeatfieldsWarning):
                return original(message, category, filename, lineno, file, line)
            self.add(category.__name__, str(message))

        warnings.showwarning = show
        _capture_depth[0] += 1
        return self

    def add(self, category: str, message: str) -> None:
        """Record one warning (printed unless seen before)."""
        key = (category, " ".join(str(message).split()))
        if key in self._seen:
            return
        self._seen.add(key)
        self.records.append({"category": key[0], "message": key[1]})
        if self.echo:
            print(f"warning: {key[1]} [{key[0]}]", file=sys.stderr)

    def __exit__(self, *exc) -> None:
        _capture_depth[0] -= 1
        self._cm.__exit__(*exc)


def _check_writable_under(start: Path, shown: Path, flag: str, what: str, advice: str) -> None:
    """InputError naming ``flag`` and ``shown`` when the nearest existing ancestor of ``start``
    (itself included) is a file, or a folder this process cannot write into."""
    probe = start
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise InputError(f"{flag} {shown}: {probe} is a file, so no {what} can be made under it")
    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(f"{flag} {shown}: {probe} is not writable{advice}")


def check_output_file(path, flag: str) -> None:
    """InputError naming ``flag`` when ``path`` cannot be written as a file (a folder, under a
    file, in a folder that is not writable); checked before any computation."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{flag} {p}: is a folder; give a file name")
    _check_writable_under(p.parent, p, flag, "file", "")
