"""Statistics per cell: mean, sample standard deviation and a t-based 95% confidence interval.

For the ``n`` values ``x_i`` of a metric in one cell:

    mean = (1/n) sum x_i,   s = sqrt( sum (x_i - mean)^2 / (n - 1) ),
    CI95 = mean -/+ t_{0.975, n-1} s / sqrt(n)

(Student's t quantile with ``n - 1`` degrees of freedom, ``scipy.stats.t.ppf``). Booleans count
as 0/1, so the mean of a success flag is a success rate; ``None`` (a value the unit did not
produce, e.g. a completion time of a failed episode) is left out and ``n`` says how many values
entered.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from collections.abc import Iterable

from ..errors import HeatfieldsWarning, InputError

__all__ = ["cell_stats", "aggregate", "to_csv", "to_markdown"]

STAT_KEYS = ("n", "mean", "std", "ci_low", "ci_high")


def cell_stats(values: Iterable[float], level: float = 0.95) -> dict:
    """``{"n", "mean", "std", "ci_low", "ci_high"}`` of ``values`` (std and CI None for n < 2)."""
    x = [float(v) for v in values]
    n = len(x)
    if n == 0:
        return {"n": 0, "mean": None, "std": None, "ci_low": None, "ci_high": None}
    mean = math.fsum(x) / n
    if n == 1:
        return {"n": 1, "mean": mean, "std": None, "ci_low": None, "ci_high": None}
    from scipy.stats import t

    std = math.sqrt(math.fsum((v - mean) ** 2 for v in x) / (n - 1))
    half = float(t.ppf(0.5 + level / 2, n - 1)) * std / math.sqrt(n)
    return {"n": n, "mean": mean, "std": std, "ci_low": mean - half, "ci_high": mean + half}


def _value(v, metric: str, rec: dict):
    if v is None:
        return None
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
        return float(v) if math.isfinite(v) else None
    raise InputError(f"metric {metric!r} of unit {rec.get('params')} seed {rec.get('seed')} is "
                     f"{type(v).__name__}, not a number; list only scalar results under 'metrics'")


def _thesis_value(thesis: Iterable[dict], cell: dict, metric: str):
    for entry in thesis:
        if metric in entry and all(entry.get(k) == v for k, v in cell.items() if k in entry):
            if any(k in entry for k in cell):
                return entry[metric]
    return None


def aggregate(cells: list[dict], metrics: list[str], records: Iterable[dict], thesis: Iterable[dict] = ()) -> list[dict]:
    """One row per (cell, metric): the cell's parameters, ``metric``, the statistics of the ok
    records of that cell, ``failed`` (units of the cell without a result) and ``thesis``."""
    by_cell: dict[str, list[dict]] = {}
    for rec in records:
        by_cell.setdefault(_cell_key(rec["cell"]), []).append(rec)
    thesis = list(thesis)
    ok_all = [r for recs in by_cell.values() for r in recs if r.get("status") == "ok"]
    returned = set().union(*(r["metrics"] for r in ok_all)) if ok_all else set()
    for m in metrics:
        if ok_all and m not in returned:
            warnings.warn(f"metric {m!r} is returned by none of the {len(ok_all)} units; they return "
                          f"{sorted(returned)}", HeatfieldsWarning, stacklevel=2)
    rows = []
    for cell in cells:
        recs = by_cell.get(_cell_key(cell), [])
        ok = [r for r in recs if r.get("status") == "ok"]
        for m in metrics:
            vals = [_value(r["metrics"].get(m), m, r) for r in ok]
            st = cell_stats(v for v in vals if v is not None)
            rows.append({**cell, "metric": m, **st, "failed": len(recs) - len(ok), "thesis": _thesis_value(thesis, cell, m)})
    return rows


def _cell_key(cell: dict) -> str:
    return repr(sorted(cell.items()))


def to_csv(rows: list[dict]) -> str:
    """The rows as CSV text (floats with full precision; empty for missing values)."""
    if not rows:
        return ""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()


def _fmt(x) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def to_markdown(rows: list[dict], cell_names: list[str], title: str = "") -> str:
    """A Markdown table: the cell, the metric, n, mean ± std, the 95% CI and the thesis's value."""
    have_thesis = any(r["thesis"] is not None for r in rows)
    head = [*cell_names, "metric", "n", "mean ± std", "95% CI"] + (["thesis"] if have_thesis else [])
    lines = ([f"# {title}", ""] if title else []) + ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        ms = _fmt(r["mean"]) + ("" if r["std"] is None else f" ± {_fmt(r['std'])}")
        ci = "—" if r["ci_low"] is None else f"[{_fmt(r['ci_low'])}, {_fmt(r['ci_high'])}]"
        n = f"{r['n']}" + (f" ({r['failed']} failed)" if r["failed"] else "")
        cells = [str(r[c]) for c in cell_names] + [r["metric"], n, ms, ci] + ([_fmt(r["thesis"])] if have_thesis else [])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
