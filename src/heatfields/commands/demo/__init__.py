"""``heatfields demo [--only SECTION ...]``: the main job, on built-in procedural objects, no downloads.

Four sections, each a thesis part run end to end on built-in data:

* ``fields`` -- diffused orientation fields (Ch. 6): automatic end keypoints, slicing, peeling
  and coverage in local frames on a banana, a bent capsule, a noisy half pear scan and a bowl;
  workspace diffusion against the nearest-frame baseline on a slice (Table B.1);
* ``tactile`` -- tactile ergodic coverage (PC-HEDAC, Ch. 4) of an open single-view scan made by
  the library's virtual depth camera, and heat-kernel GP palpation of a stiffness map on it;
* ``wholebody`` -- whole-body ergodic exploration (Ch. 3) with a planar 3-link arm and the
  Franka Panda under the smooth joint command;
* ``imitation`` -- adaptive ergodic imitation in the maze (Ch. 5): nominal and displaced gaps
  under the default wall friction mu = 0.5, the frictionless case and the replay baseline.

``--only fields,tactile`` (or repeated ``--only``) runs a subset. Writes into ``--out``:

* ``index.html`` -- one self-contained page: per section an explanation (what is shown, the
  thesis equations, the key numbers and what they mean), its checks, interactive 3-D views and
  2-D plots; one inlined plotly.js and no external URL;
* ``<section>/`` -- the section's PNG figures and ``summary.json`` (numbers and checks);
* ``summary.json`` -- per section its status, checks and wall time, and the exit status.

**Exit status.** Every section states its expected outcomes as checks (measured value, rule,
pass/fail; see each section module). A check is *required* or *reported only* (a documented
limitation such as the displaced maze under friction, or a baseline expected to fail). A
section is "ok" when all its required checks pass, else "failed" (the page and stderr say which
checks failed); a section the library stops with an error (a :class:`~heatfields.errors.HeatfieldsError`
other than bad input) is "failed" with the error as its check, and the other sections still
run. The demo exits 0 only when every section it ran is "ok", else 1.
"""

from __future__ import annotations

import argparse
import html
import time
from pathlib import Path

__all__ = ["register", "run_demo", "SECTIONS", "parse_sections"]

#: section keys, in page order
SECTIONS = ("fields", "tactile", "wholebody", "imitation")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="main job: orientation fields, tactile coverage, whole-body exploration and the imitation maze on "
             "built-in objects -> heatfields-out/demo/",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--out", type=Path, default=Path("heatfields-out"),
                   help="parent folder; the run folder is OUT/demo/ (replaced by each demo run, built-in data only)")
    p.add_argument("--seed", type=int, default=0, help="random seed (noise, walks, start configurations)")
    p.add_argument("--points", type=int, default=3000, help="points per object of the fields section (default 3000)")
    p.add_argument("--quick", action="store_true", help="small clouds, grids and runs (a few seconds; for tests)")
    p.add_argument("--only", action="append", default=None, metavar="SECTION",
                   help=f"run only these sections: {', '.join(SECTIONS)} (comma list or repeated; default all)")
    # the run-folder contract of docs/cli.md: OUT/demo/ written in a staging sibling and renamed
    # when complete; the demo always replaces its own folder (its inputs are built in)
    p.set_defaults(func=_run, run_folder=lambda a: "demo", overwrite=True)


def parse_sections(only) -> list[str]:
    """Section keys from ``--only`` values (None: all; each value a name or a comma list), in
    page order; an unknown name raises :class:`~heatfields.errors.InputError`."""
    from ...errors import InputError

    if only is None:
        return list(SECTIONS)
    if isinstance(only, str):
        only = [only]
    names = [n.strip() for v in only for n in str(v).split(",") if n.strip()]
    bad = [n for n in names if n not in SECTIONS]
    if bad or not names:
        raise InputError(f"--only: unknown section(s) {bad or names!r}; choose from {', '.join(SECTIONS)}")
    return [s for s in SECTIONS if s in names]


def _run(args) -> int:
    quiet = bool(getattr(args, "quiet", False))  # a global --quiet of the CLI, when it has one
    summary = run_demo(args.out, seed=args.seed, n_points=args.points, quick=args.quick, only=args.only, quiet=quiet)
    for key, s in summary["sections"].items():
        failed = "; ".join(f"{c['name']} = {c['value']} (expected {c['rule']})" for c in s["checks"]
                           if c["required"] and not c["passed"])
        print(f"{key}: {s['status']} in {s['wall_time_s']:.1f} s (CPU {s['cpu_time_s']:.1f} s)"
              + (f" -- FAILED: {failed}" if failed else ""))
    print(f"index.html, summary.json and {len(summary['figures'])} figures "
          f"in {summary['wall_time_s']:.1f} s; exit status {summary['exit_status']}")
    return int(summary["exit_status"])


def _configs(quick: bool):
    from .imitation import ImitationConfig
    from .tactile import TactileConfig
    from .wholebody import WholeBodyConfig

    if quick:
        return TactileConfig.quick(), WholeBodyConfig.quick(), ImitationConfig.quick()
    return TactileConfig(), WholeBodyConfig(), ImitationConfig()


def run_demo(out_dir="heatfields-out/demo", *, seed: int = 0, n_points: int = 3000, quick: bool = False, only=None,
             quiet: bool = True, configs: dict | None = None) -> dict:
    """Run the selected sections into ``out_dir`` and write the page; returns the summary dict.

    Args:
        out_dir: output folder (created).
        seed: root seed of every section.
        n_points: points per object of the fields section.
        quick: reduced sizes (tests).
        only: section keys (see :func:`parse_sections`; None: all).
        quiet: no progress lines on stderr.
        configs: per-section settings replacing the defaults, ``{"tactile": TactileConfig(...),
            "wholebody": WholeBodyConfig(...), "imitation": ImitationConfig(...)}``.
    """
    from ..._io import write_json
    from ..._validation import check_int
    from ...errors import HeatfieldsError, InputError
    from ...viz.page import PageSection, write_page
    from .common import Check, Progress, SectionResult, checks_table
    from .fields import run_fields
    from .imitation import run_imitation
    from .tactile import run_tactile
    from .wholebody import run_wholebody

    keys = parse_sections(only)
    seed = check_int(seed, "seed", minimum=0)
    n_points = check_int(n_points, "points", minimum=100)
    t_start, c_start = time.perf_counter(), time.process_time()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = Progress(quiet)
    tcfg, wcfg, icfg = _configs(quick)
    configs = configs or {}
    runners = {
        "fields": lambda d: run_fields(d, seed=seed, n_points=n_points, quick=quick, say=say),
        "tactile": lambda d: run_tactile(d, seed=seed, config=configs.get("tactile", tcfg), say=say),
        "wholebody": lambda d: run_wholebody(d, seed=seed, config=configs.get("wholebody", wcfg), say=say),
        "imitation": lambda d: run_imitation(d, seed=seed, config=configs.get("imitation", icfg), say=say),
    }
    results = []
    for key in keys:
        say(f"== section {key}")
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            r = runners[key](out / key)
        except HeatfieldsError as exc:  # the library reported that the task failed: the section failed
            if isinstance(exc, InputError):
                raise
            r = SectionResult(key, key, [Check("section ran to the end", f"{type(exc).__name__}: {exc}", "no error",
                                               False)], {"error": f"{type(exc).__name__}: {exc}"},
                              text=f"<p>The section stopped with {html.escape(type(exc).__name__)}: "
                                   f"{html.escape(str(exc))}</p>")
            write_json(out / key / "summary.json", {**r.summary, "checks": [c.as_dict() for c in r.checks]})
        r.wall_time_s = time.perf_counter() - t0
        r.summary["cpu_time_s"] = time.process_time() - c0
        say(f"== section {key}: {r.status} in {r.wall_time_s:.1f} s"
            + ("" if r.ok else " (failed: " + "; ".join(c.name for c in r.failed_checks) + ")"))
        results.append(r)
    ok = all(r.ok for r in results)
    sections = []
    for r in results:
        status = (f"<p><b>Outcome: {r.status}</b> ({r.wall_time_s:.1f} s). Expected outcomes (a required check that "
                  "fails makes the demo exit 1):</p>" + checks_table(r.checks))
        sections.append(PageSection(r.key, r.title, r.text + status, views=r.views, status=r.status,
                                    info={"wall_time_s": r.wall_time_s, "checks": [c.as_dict() for c in r.checks]}))
    header = ("<p>The main job of heatfields: each section runs one part of the thesis end to end on built-in "
              "procedural data (no downloads) and states what it expected. The demo exits 0 only when every "
              f"section below is ok. Seed {seed}{', quick sizes' if quick else ''}.</p>")
    write_page(out / "index.html", sections, title="heatfields demo", header=header)
    summary = {
        "seed": seed, "quick": quick, "sections_run": keys,
        "sections": {r.key: {"status": r.status, "wall_time_s": r.wall_time_s,
                             "cpu_time_s": r.summary["cpu_time_s"], "folder": r.key,
                             "checks": [c.as_dict() for c in r.checks]} for r in results},
        "figures": [f"{r.key}/{f}" for r in results for f in r.figures],
        "html": "index.html",
        "exit_rule": "0 when every section run is ok (all its required checks pass), else 1",
        "exit_status": 0 if ok else 1,
        "wall_time_s": time.perf_counter() - t_start,
        "cpu_time_s": time.process_time() - c_start,
    }
    write_json(out / "summary.json", summary)
    say(f"done in {summary['wall_time_s']:.1f} s: " + ", ".join(f"{r.key} {r.status}" for r in results))
    return summary
