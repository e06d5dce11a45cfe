"""The ``heatfields`` command line.

Thin by design: each sub-command lives in its own module under ``heatfields.commands``
and defines ``register(subparsers)``, which adds a parser whose ``func`` attribute is
called with the parsed arguments and returns an exit code. Modules are discovered
automatically, so adding a command never edits this file. ``register`` must stay cheap:
a command module imports numerics only inside its run function, so that ``heatfields --help``
starts fast.

The contract every command shares (docs/cli.md) lives here and in ``commands/_runtime.py``:

* exit status 0 success; 1 the task ran but failed (``TaskFailedError``, ``SolverError``, or a
  command returning 1); 2 bad usage or input (argparse errors and every other
  ``HeatfieldsError``); 3 an unexpected exception (a bug); 130 interrupted (SIGINT), 143
  terminated (SIGTERM), neither leaving a partial run folder;
* every error is one line ``heatfields <command>: error: ...`` on stderr; ``--debug`` or
  ``HEATFIELDS_DEBUG=1`` adds the traceback;
* ``--quiet`` silences progress and information on stderr (warnings and errors stay);
* a command that sets ``run_folder`` writes one run folder per input under ``--out``,
  atomically, with a ``run.json`` manifest, refusing an existing one unless ``--overwrite``;
* ``HeatfieldsWarning``s are printed once each as one line and recorded in ``run.json``;
* ``--help`` shows every option's default.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import re
import sys
import time
from pathlib import Path
from typing import Any

from ._version import __version__
from .errors import HeatfieldsError

__all__ = ["build_parser", "main", "run", "strip_rst", "HelpFormatter", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_BUG",
           "EXIT_INTERRUPTED", "EXIT_TERMINATED"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_BUG, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 3, 130, 143


class _Terminated(BaseException):
    """SIGTERM arrived: unwind like Ctrl-C so that no partial run folder is left."""

_RST = [
    (re.compile(r":[a-z]+:`~?([^`<]*?)(?:\s*<[^>]*>)?`"), r"\1"),  # :func:`name` -> name
    (re.compile(r"``([^`]*)``"), r"'\1'"),  # ``x`` -> 'x'
    (re.compile(r"(?<![\w`])`([^`]+)`(?![\w`])"), r"\1"),  # `x` -> x
]


def strip_rst(text: str) -> str:
    """Plain text from reStructuredText inline markup (roles, literals)."""
    for pat, rep in _RST:
        text = pat.sub(rep, text)
    return text


class HelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to every option whose help does not already state its default,
    and removes reStructuredText markup from descriptions and help texts."""

    def _format_text(self, text: str) -> str:
        return super()._format_text(strip_rst(text)) if text else text

    def _expand_help(self, action: argparse.Action) -> str:
        return strip_rst(super()._expand_help(action))

    def _get_help_string(self, action: argparse.Action) -> str:
        h = action.help or ""
        if action.help is argparse.SUPPRESS or not action.option_strings:
            return h
        if isinstance(action, (argparse._HelpAction, argparse._VersionAction)) or action.required:
            return h
        if re.search(r"\bdefault\b", h, re.IGNORECASE):
            return h
        d = action.default
        if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._StoreConstAction)) \
                and action.nargs == 0:
            shown = "off" if not isinstance(action, argparse._StoreFalseAction) else "on"
            if isinstance(action, argparse._StoreConstAction) and not isinstance(
                    action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
                return h  # an alias of another option, whose default that option shows
        elif d is None:
            shown = "not set"
        elif isinstance(d, (list, tuple)):
            shown = " ".join(str(x) for x in d)
        else:
            shown = str(d).replace("%", "%%")
        return f"{h} (default: {shown})" if h else f"(default: {shown})"


class ArgumentParser(argparse.ArgumentParser):
    """One-line usage errors: ``heatfields <command>: error: --flag: message`` (exit 2)."""

    def error(self, message: str):
        message = re.sub(r"^argument ([^:]+): ", r"\1: ", message)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def _has(p: argparse.ArgumentParser, flag: str) -> bool:
    return any(flag in a.option_strings for a in p._actions)


def _writes_html(name: str, p: argparse.ArgumentParser) -> bool:
    return p.get_default("writes_html") is True


def build_parser() -> argparse.ArgumentParser:
    from . import commands

    parser = ArgumentParser(
        prog="heatfields", formatter_class=HelpFormatter,
        description="Smooth geometric fields from heat diffusion on point clouds, robot links and SE(3). "
                    "Exit status: 0 success, 1 the task ran but failed, 2 bad usage or input, 3 a bug, "
                    "130 interrupted; HEATFIELDS_DEBUG=1 shows tracebacks.",
    )
    parser.add_argument("--version", action="version", version=f"heatfields {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{commands.__name__}.{info.name}")
        register = getattr(mod, "register", None)
        if register is not None:
            register(sub)
    from .commands import nonneg_int

    for name, p in _subparsers(parser).items():
        p.formatter_class = HelpFormatter
        for a in p._actions:  # one rule for every command: a seed is an integer >= 0
            if a.dest == "seed" and a.type is int:
                a.type = nonneg_int
        if not _has(p, "--quiet"):
            p.add_argument("--quiet", "-q", action="store_true", help="no progress or information lines on stderr "
                                                                      "(warnings and errors stay)")
        p.add_argument("--debug", action="store_true", help="show the Python traceback of an error "
                                                            "(also HEATFIELDS_DEBUG=1)")
        if p.get_default("run_folder") is not None and not _has(p, "--overwrite"):
            p.add_argument("--overwrite", action="store_true",
                           help="replace an existing run folder under --out instead of refusing")
        if _writes_html(name, p) and not _has(p, "--plotly"):
            p.add_argument("--plotly", choices=("inline", "file", "cdn"), default="inline",
                           help="plotly.js in each HTML page: 'inline' (offline single file), 'file' "
                                "(one shared plotly.min.js at the root of --out) or 'cdn' (a script URL)")
    return parser


def _debug(args) -> bool:
    return bool(getattr(args, "debug", False) or os.environ.get("HEATFIELDS_DEBUG", "") not in ("", "0"))


def _translate(msg: str, p: argparse.ArgumentParser | None) -> str:
    """Name the command-line flags instead of the Python arguments in a library message."""
    if p is None:
        return msg
    flags = {a.dest: a.option_strings[-1] for a in p._actions if a.option_strings and a.dest != "help"}
    if "--merge-duplicates" in flags.values():
        msg = re.sub(r"[Pp]ass on_duplicates='merge' to merge them", "pass --merge-duplicates to merge them", msg)
    else:
        msg = re.sub(r"[Pp]ass on_duplicates='merge' to merge them", "merge or remove them in the file", msg)

    # the neighbourhood size k is an API argument with no flag: on the command line only the cloud can change
    msg = re.sub(r"; pass a smaller k or more points", "; give a cloud with more points", msg)

    def pass_kw(m):
        flag = "--" + m.group(1).replace("_", "-")
        return f" (or pass {flag} ...)" if flag in flags.values() else ""

    msg = re.sub(r"\s*\(or pass (\w+)=\.\.\.\)", pass_kw, msg)

    def repl(m):
        name = m.group(1)
        return flags.get(name, name)

    # a Python argument name at the start of a phrase such as "n_points must be ..."
    return re.sub(r"\b([a-z]+(?:_[a-z]+)+)\b(?= (?:must|should|is|has|cannot)\b)", repl, msg)


def run() -> None:
    """Entry point of the ``heatfields`` script and ``python -m heatfields``: :func:`main`, then
    exit with its status. An interrupted command exits through ``os._exit`` (after flushing
    stdout and stderr): CPython remembers a ``KeyboardInterrupt`` raised inside C-API-run code
    (some imports) even when it was handled, and would otherwise end the process by re-raising
    SIGINT on itself (status -2 instead of 130 as seen from ``subprocess``)."""
    try:
        code = main()
    except KeyboardInterrupt:  # a Ctrl-C before or after a command's own handling
        print("heatfields: interrupted", file=sys.stderr)
        code = EXIT_INTERRUPTED
    if code in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)
    sys.exit(code)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage error (already printed, one line) or --help / --version
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_USAGE)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    return _execute(args, argv, _subparsers(parser).get(args.command))


class _Signals:
    """SIGINT and SIGTERM during a command: the first raises ``KeyboardInterrupt`` /
    ``_Terminated`` so the command unwinds and its staging folder is removed. Python can swallow
    such an exception (raised inside a ``__del__`` or a callback, it is only printed), so a
    watchdog then removes the staging folder itself and exits after ``GRACE_S`` seconds; a
    second signal does the same at once."""

    GRACE_S = 30.0

    def __init__(self, prog: str):
        self.prog = prog
        self.folder: Any = None
        self.prev: dict = {}
        self.timer = None
        self.hits = 0

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is not threading.main_thread():
            return self
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self.prev[sig] = signal.signal(sig, self._handler)
            except (ValueError, OSError):  # pragma: no cover (no signals here)
                pass
        return self

    def _hard_exit(self, code: int) -> None:
        if self.folder is not None:
            self.folder.discard()
        print(f"{self.prog}: {'interrupted' if code == EXIT_INTERRUPTED else 'terminated'}", file=sys.stderr,
              flush=True)
        os._exit(code)

    def _handler(self, signum, frame):
        import signal
        import threading

        code = EXIT_INTERRUPTED if signum == signal.SIGINT else EXIT_TERMINATED
        self.hits += 1
        if self.hits > 1:
            self._hard_exit(code)
        self.timer = threading.Timer(self.GRACE_S, self._hard_exit, args=(code,))
        self.timer.daemon = True
        self.timer.start()
        raise KeyboardInterrupt if signum == signal.SIGINT else _Terminated()

    def __exit__(self, *exc) -> None:
        import signal

        if self.timer is not None:
            self.timer.cancel()
        for sig, prev in self.prev.items():
            try:
                signal.signal(sig, prev)
            except (ValueError, OSError):  # pragma: no cover
                pass


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _execute(args, argv: list[str], sub: argparse.ArgumentParser | None) -> int:
    with _Signals(f"heatfields {args.command}") as signals:
        return _execute_in(args, argv, sub, signals)


def _execute_in(args, argv: list[str], sub: argparse.ArgumentParser | None, signals: _Signals) -> int:
    import traceback

    from . import _progress
    from .commands import Captured, RunFolder
    from .errors import SolverError, TaskFailedError

    cmd = args.command
    prog = f"heatfields {cmd}"
    debug = _debug(args)
    started = time.time()
    _progress.set_enabled(not getattr(args, "quiet", False))
    _progress.reset_clock()
    from ._numba import cache_is_cold

    if cache_is_cold():
        _progress.note("first run on this install: numba compiles the kernels this command uses and caches them "
                       "(about a minute once; later runs start at once)")
    folder: RunFolder | None = None
    code, status, reason = EXIT_OK, "ok", None
    cap = Captured()
    html_mode = getattr(args, "plotly", None)
    try:
        with cap:
            from .commands import check_output_file

            for flag, attr in (("--json", "json"),):
                if getattr(args, attr, None) is not None and getattr(args, "run_folder", None) is None:
                    check_output_file(getattr(args, attr), flag)
            name_fn = getattr(args, "run_folder", None)
            run_name = name_fn(args) if name_fn is not None else None
            if run_name is not None:
                if args.out is None:
                    args.out = Path("heatfields-out") / cmd
                folder = RunFolder(args.out, run_name, overwrite=bool(getattr(args, "overwrite", False)),
                                   mode=getattr(args, "run_folder_mode", "atomic"))
                signals.folder = folder
                path = folder.prepare()
                args.out = folder.root if getattr(args, "run_folder_parent", False) else path
            if html_mode is not None:
                from .viz.html import set_plotly_default

                set_plotly_default(html_mode, js_dir=folder.root if folder is not None else None)
            code = int(args.func(args) or 0)
            if code != EXIT_OK:
                status, reason = "failed", f"the command returned exit status {code}"
    except (TaskFailedError, SolverError) as exc:
        code, status, reason = EXIT_FAILED, "failed", _one_line(exc)
        if debug:
            traceback.print_exc()
        print(f"{prog}: failed: {_translate(reason, sub)}", file=sys.stderr)
    except HeatfieldsError as exc:
        code, status, reason = EXIT_USAGE, "error", _one_line(exc)
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {_translate(reason, sub)}", file=sys.stderr)
    except _Terminated:
        code, status, reason = EXIT_TERMINATED, "interrupted", "terminated (SIGTERM)"
        print(f"{prog}: terminated", file=sys.stderr)
    except KeyboardInterrupt:
        code, status, reason = EXIT_INTERRUPTED, "interrupted", "interrupted"
        if debug:
            traceback.print_exc()
        print(f"{prog}: interrupted (no output folder was left)" if folder is not None and folder.mode == "atomic"
              else f"{prog}: interrupted", file=sys.stderr)
    except BrokenPipeError:  # stdout closed early (piped into head); commands print their summary last
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (the interpreter closes it at exit)
        except OSError:
            pass
    except Exception as exc:  # a bug: one line, the traceback on request
        code, status, reason = EXIT_BUG, "crashed", f"{type(exc).__name__}: {_one_line(exc)}"
        if debug:
            traceback.print_exc()
        print(f"{prog}: internal error (a bug in heatfields, please report it): {reason}"
              + ("" if debug else "; run again with --debug or HEATFIELDS_DEBUG=1 for the traceback"),
              file=sys.stderr)
    finally:
        _progress.set_enabled(None)
        if html_mode is not None:
            from .viz.html import set_plotly_default

            set_plotly_default("inline")
    if folder is not None:
        wrote_some = folder.path is not None and folder.path.is_dir() and any(folder.path.iterdir())
        if code in (EXIT_OK, EXIT_FAILED) or (folder.mode == "resume" and wrote_some):
            from .commands import manifest

            data = manifest(command=cmd, argv=argv, args=args, status=status, exit_code=code, reason=reason,
                            started=started, warnings_=cap.records, out=folder.final)
            try:
                final = folder.commit(data)
            except (OSError, HeatfieldsError) as exc:
                folder.discard()
                print(f"{prog}: error: could not finish the run folder {folder.final}: {_one_line(exc)}",
                      file=sys.stderr)
                return EXIT_USAGE
            files = sorted(p.name for p in final.iterdir()) if final.is_dir() else []
            if folder.mode == "atomic":
                shown = ", ".join(files[:12]) + (f", ... ({len(files)} files)" if len(files) > 12 else "")
                try:
                    print(f"wrote {final}/ ({shown})", flush=True)
                except BrokenPipeError:  # stdout closed early (piped into head): the run is complete
                    sys.stdout = open(os.devnull, "w")  # noqa: SIM115
            if code == EXIT_FAILED:
                print(f"{prog}: the failed run is recorded in {final}/run.json", file=sys.stderr)
        else:
            folder.discard()
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
