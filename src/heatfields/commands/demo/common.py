"""What every demo section returns: its checks, summary, figures and views."""

from __future__ import annotations

import html
import sys
import time
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Check", "SectionResult", "Progress", "checks_table"]


@dataclass
class Check:
    """One expected outcome of a section: ``passed`` is ``value`` compared by ``rule``.

    Attributes:
        name: what is checked (e.g. "metric fall").
        value: the measured number (or bool).
        rule: the expectation in words (e.g. ">= 0.3").
        passed: whether the measured value meets the rule.
        required: a failed required check fails the section (and the demo's exit status);
            a non-required one is reported only (a documented limitation).
    """

    name: str
    value: Any
    rule: str
    passed: bool
    required: bool = True

    def as_dict(self) -> dict:
        return {"name": self.name, "value": self.value, "rule": self.rule, "passed": bool(self.passed),
                "required": self.required}


@dataclass
class SectionResult:
    """Outcome of one section: ``status`` is "ok" when every required check passed, else "failed"."""

    key: str
    title: str
    checks: list[Check]
    summary: dict
    views: list = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    text: str = ""
    wall_time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return all(c.passed for c in self.checks if c.required)

    @property
    def status(self) -> str:
        return "ok" if self.ok else "failed"

    @property
    def failed_checks(self) -> list[Check]:
        return [c for c in self.checks if c.required and not c.passed]


class Progress:
    """Timestamped progress lines on stderr (silent with ``quiet``; the CLI's ``--quiet``).

    Library calls (``run_demo(..., quiet=False)``) print directly; the CLI's stage lines of
    :mod:`heatfields._progress` are printed by the stages the sections run.
    """

    def __init__(self, quiet: bool = False):
        self.quiet = bool(quiet)
        self.t0 = time.perf_counter()

    def __call__(self, msg: str) -> None:
        if not self.quiet:
            print(f"[demo {time.perf_counter() - self.t0:6.1f} s] {msg}", file=sys.stderr, flush=True)


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def checks_table(checks: list[Check]) -> str:
    """The checks as an HTML table (measured value, expectation, outcome)."""
    rows = "".join(
        f"<tr><td>{html.escape(c.name)}</td><td>{html.escape(_fmt(c.value))}</td><td>{html.escape(c.rule)}</td>"
        f"<td>{'pass' if c.passed else ('FAIL' if c.required else 'not met (reported only)')}</td></tr>"
        for c in checks)
    return ('<table class="checks"><tr><th>check</th><th>measured</th><th>expected</th><th>outcome</th></tr>'
            f"{rows}</table>")
