"""A table-driven corpus of bad and unusual command lines (issue 13): every case asserts the
exit-status class AND a fragment of the one-line message (usually the flag's name).

Exit statuses: 0 success, 1 the task ran but failed, 2 bad usage or input, 3 a bug, 130
interrupted. Most cases fail while parsing or before any computation, so the whole file is
cheap; the few that compute use clouds of a few hundred points. A few run as real processes
(SIGINT, SIGKILL leftovers, no traceback).
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from heatfields.cli import build_parser, main
from heatfields.commands import _args
from heatfields.commands._runtime import STAGING_PREFIX, RunFolder, safe_name

# the required arguments that let each command's parser reach the flag under test: input files
# must exist (they are checked when parsed) but are never read, since the cases fail while
# parsing or at the --out check, before any file is opened
_FILES = Path(tempfile.mkdtemp(prefix="heatfields-corpus-"))
atexit.register(shutil.rmtree, _FILES, True)
C, T = _FILES / "c.ply", _FILES / "t.csv"
C.write_text("not read\n")
T.write_text("not read\n")
REQUIRED = {
    "field": ["--cloud", C], "peel": ["--cloud", C], "slice": ["--cloud", C],
    "surface-cover": ["--cloud", C], "teleop": ["--cloud", C, "--input", T],
    "cover": ["--cloud", C], "explore": [], "explore-arm": [], "imitate": ["maze"],
    "reproduce": ["fig3.3"], "sweep": ["fig3.3"], "bench": ["core"], "demo": [], "info": [],
}
PARSER = build_parser()
SUBS = {name: p for a in PARSER._actions if isinstance(a, argparse._SubParsersAction) for name, p in a.choices.items()}


def _flag_actions():
    """(command, flag, bad value, expected fragment) for every option with a shared range type."""
    bad = {
        id(_args.nonneg_int): [("-1", ">= 0"), ("1.5", "integer"), ("abc", "integer"),
                               ("99999999999999999999999", "at most")],
        id(_args.pos_int): [("0", ">= 1"), ("-3", ">= 1"), ("x", "integer")],
        id(_args.pos_float): [("0", "> 0"), ("nan", "finite"), ("inf", "finite"), ("1e400", "finite")],
        id(_args.nonneg_float): [("-0.5", ">= 0"), ("nan", "finite")],
        id(_args.finite_float): [("inf", "finite"), ("x", "finite")],
        id(_args.probability): [("1.5", "[0.0, 1.0]"), ("-0.1", "[0.0, 1.0]")],
    }
    out = []
    for cmd, p in sorted(SUBS.items()):
        for a in p._actions:
            if not a.option_strings or a.type is None or id(a.type) not in bad:
                continue
            flag = a.option_strings[0]
            nargs = a.nargs if isinstance(a.nargs, int) else 1
            for value, frag in bad[id(a.type)]:
                out.append(pytest.param(cmd, flag, [value] * nargs, frag, id=f"{cmd} {flag} {value}"))
    return out


FLAG_CASES = _flag_actions()
WRITERS = sorted(n for n, p in SUBS.items() if p.get_default("run_folder") is not None)
SEEDED = sorted(n for n, p in SUBS.items() if any("--seed" in a.option_strings for a in p._actions))


def run(argv, capsys):
    """(exit status, stdout, stderr) of the CLI called in-process."""
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _error_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("[")]


# ------------------------------------------------------------------------- generated cases
def test_the_corpus_is_large_and_covers_every_command():
    assert len(FLAG_CASES) >= 80
    assert {c.values[0] for c in FLAG_CASES} >= set(WRITERS) - {"info"}
    assert set(SEEDED) >= {"field", "peel", "slice", "surface-cover", "teleop", "explore", "explore-arm", "imitate",
                           "reproduce", "demo"}
    assert set(WRITERS) >= {"field", "peel", "slice", "surface-cover", "teleop", "cover", "explore", "explore-arm",
                            "imitate", "reproduce", "sweep"}


@pytest.mark.parametrize("cmd, flag, values, frag", FLAG_CASES)
def test_a_bad_number_is_one_line_naming_the_flag(cmd, flag, values, frag, capsys):
    code, out, err = run([cmd, *REQUIRED[cmd], flag, *values], capsys)
    assert code == 2
    lines = _error_lines(err)
    assert len(lines) == 1, err
    assert lines[0].startswith(f"heatfields {cmd}: error: {flag}") and frag in lines[0], lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("cmd", SEEDED)
def test_seed_minus_one_is_refused_in_every_command(cmd, capsys):
    code, _, err = run([cmd, *REQUIRED[cmd], "--seed", "-1"], capsys)
    assert code == 2 and "--seed: expected an integer >= 0, got -1" in err and "Traceback" not in err


@pytest.mark.parametrize("cmd", WRITERS)
@pytest.mark.parametrize("kind", ["existing file", "under a file", "run folder is a file"])
def test_bad_out_is_refused_before_any_computation(cmd, kind, tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    out = {"existing file": f, "under a file": f / "sub", "run folder is a file": tmp_path}[kind]
    if kind == "run folder is a file":  # a file where the run folder would go
        name = SUBS[cmd].get_default("run_folder")(build_parser().parse_args([cmd, *map(str, REQUIRED[cmd])]))
        (tmp_path / name).write_text("x")
    code, _, err = run([cmd, *REQUIRED[cmd], "--out", out], capsys)
    assert code == 2 and "--out" in err and "Traceback" not in err, err
    assert len(_error_lines(err)) == 1, err
    # refused up front (cover/explore used to compute first): not one stage line was printed
    assert not [ln for ln in err.splitlines() if ln.lstrip().startswith("[")], err


@pytest.mark.parametrize("cmd", sorted(SUBS))
def test_help_shows_a_default_for_every_option_and_no_markup(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        SUBS[cmd].parse_args(["--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert "``" not in text and not re.search(r":(func|class|mod|meth|attr):`", text)
    for a in SUBS[cmd]._actions:
        if not a.option_strings or a.help == argparse.SUPPRESS or isinstance(a, argparse._HelpAction):
            continue
        if a.required or (isinstance(a, argparse._StoreConstAction) and not isinstance(a, argparse._StoreTrueAction)):
            continue
        h = SUBS[cmd]._get_formatter()._get_help_string(a)
        assert re.search(r"\bdefault\b", h, re.IGNORECASE), f"{cmd} {a.option_strings}: {h!r}"


# ------------------------------------------------------------------------- listed cases
CASES = [
    # (argv, exit status, fragment of stderr)
    (["nosuch"], 2, "invalid choice"),
    (["field"], 2, "--cloud"),
    (["field", "--cloud", "missing.ply"], 2, "--cloud: missing.ply: no such file"),
    (["field", "--cloud", _FILES], 2, "is a folder, not a file"),
    (["field", "--cloud", "/dev/null"], 2, "not a regular file"),
    (["cover", "--cloud", C, "--target", "missing.npy"], 2, "--target: missing.npy: no such file"),
    (["teleop", "--cloud", C, "--input", "missing.csv"], 2, "--input: missing.csv: no such file"),
    (["explore", "--cloud", "missing.ply"], 2, "--cloud: missing.ply: no such file"),
    (["explore-arm", "missing.npy", "--dx", "0.1"], 2, "target: missing.npy: no such file"),
    (["explore-arm", "--urdf", "missing.urdf", "--cloud", C], 2, "--urdf: missing.urdf: no such file"),
    (["explore-arm", "--urdf", C, "--robot", "panda", "--cloud", C], 2, "either --urdf FILE or --robot NAME"),
    (["bench", "nosuch"], 2, "unknown bench suite 'nosuch'"),
    (["bench", "core", "--json", _FILES], 2, "--json"),
    (["sweep", "missing.toml"], 2, "missing.toml"),
    (["field", "--cloud", C, "--nosuch"], 2, "unrecognized arguments: --nosuch"),
    (["peel", "--cloud", C, "--step", "0"], 2, "--step: expected a finite number > 0, got 0"),
    (["peel", "--cloud", C, "--start", "0.2"], 2, "--start was renamed to --start-progress"),
    (["slice", "--cloud", C, "--start", "0.2"], 2, "--start was renamed to --start-progress"),
    (["surface-cover", "--cloud", C, "--start", "0.2"], 2, "--start was renamed to --start-progress"),
    (["teleop", "--cloud", C, "--input", T, "--start", "0,0,0"], 2, "renamed to --start-position"),
    (["peel", "--cloud", C, "--start-progress", "2"], 2, "--start-progress: expected"),
    (["explore-arm", "--steps", "0"], 2, "--steps: expected an integer >= 1, got 0"),
    (["explore-arm", "--speed", "1.5"], 2, "--speed"),
    (["explore-arm", "--place", "0", "0"], 2, "--place"),
    (["explore", "--stop", "rmse,never"], 2, "--stop: expected comma-separated rules"),
    (["explore", "--stiffness", "red"], 2, "--stiffness and --stiffness-range need --cloud"),
    (["imitate", "maze", "--shift", "5", "5"], 2, "--shift DY1 = 5 m moves gap 1"),
    (["imitate", "maze", "--demos", "10000"], 2, "--demos: expected an integer in [1, 200]"),
    (["imitate", "nosuch"], 2, "invalid choice"),
    (["cover", "--cloud", C, "--eigs", "1"], 2, "--eigs: expected an integer >= 2"),
    (["sweep", "fig3.3", "--workers", "0"], 2, "--workers: expected an integer >= 1"),
    (["reproduce", "fig3.3", "--retries", "-1"], 2, "--retries: expected an integer >= 0"),
    (["reproduce", "no-such-experiment"], 2, "unknown experiment 'no-such-experiment'"),
    (["reproduce", "table4.1", "--option", "runs"], 2, "--option: expected KEY=VALUE with KEY a name"),
    (["reproduce", "table4.1", "--option", "2x=3"], 2, "--option: expected KEY=VALUE with KEY a name"),
    (["reproduce", "table4.1", "--option", "runs=NaN"], 2, "runs: expected a finite value"),
    (["reproduce", "table4.2", "--quick", "--option", "runs=1"], 2, "--option runs: expected an integer >= 2, got 1"),
    (["reproduce", "fig3.3", "--option", "runs=2", "--workers", "1"], 2, "--option applies to a single reproduction"),
    (["demo", "--seed", "-1"], 2, "--seed: expected an integer >= 0"),
    (["demo", "--seed", "99999999999999999999999"], 2, "--seed: expected an integer >= 0 (at most"),
    (["field", "--cloud", C, "--beta", "1e-400"], 2, "--beta: expected a finite number > 0"),
    (["field", "--cloud", C, "--plotly", "web"], 2, "--plotly: invalid choice"),
]


@pytest.mark.parametrize("argv, status, frag", CASES, ids=[" ".join(map(str, c[0])) for c in CASES])
def test_listed_command_lines(argv, status, frag, tmp_path, capsys):
    code, _, err = run([*argv, "--out", tmp_path / "o"] if argv[0] in WRITERS and len(argv) > 1 else argv, capsys)
    assert code == status and frag in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()  # nothing was written


def test_no_command_prints_help_and_version_works(capsys):
    assert main([]) == 0 and "<command>" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--version"])
    assert main(["--version"]) == 0 and "heatfields" in capsys.readouterr().out


def test_cover_keeps_start_as_the_point_index_it_was():
    a = build_parser().parse_args(["cover", "--cloud", str(C), "--start", "5"])
    b = build_parser().parse_args(["cover", "--cloud", str(C), "--start-point", "5"])
    assert a.start == b.start == 5


def test_argument_types_directly():
    assert _args.nonneg_int("0") == 0 and _args.pos_int("1e3") == 1000 and _args.probability("1") == 1.0
    assert _args.triplet("1,2,3.5") == (1.0, 2.0, 3.5)
    for conv, text in [(_args.triplet, "1,2"), (_args.triplet, "1,2,nan"), (_args.pos_int, "2.5"),
                       (_args.nonneg_int, str(2**63)), (_args.finite_float, "-inf")]:
        with pytest.raises(argparse.ArgumentTypeError):
            conv(text)


# ------------------------------------------------------------------------- cases that compute
@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from heatfields.geometry import save, shapes

    d = tmp_path_factory.mktemp("corpus")
    save(d / "banana.ply", shapes.banana(300, rng=0))
    np.save(d / "bowl.npy", shapes.bowl(300, rng=0).points)
    P = shapes.banana(300, rng=1).points
    np.save(d / "dup.npy", np.vstack([P, P[:5]]))
    np.save(d / "..npy", P)  # a file name that must not lead outside --out
    return d


def test_keypoints_out_of_range_and_overflow(files, tmp_path, capsys):
    for kp, frag in [("0,99999999999999999999999", "--keypoints"), ("0,-1", "--keypoints"),
                     ("0,5000", "--keypoints: row 5000 is not a point"), ("a,b", "--keypoints: 'a' is not an integer row")]:
        code, _, err = run(["field", "--cloud", files / "banana.ply", "--keypoints", kp, "--out", tmp_path, "-q"],
                           capsys)
        assert code == 2 and frag in err and "Traceback" not in err, (kp, err)
        assert not (tmp_path / "banana").exists() and not list(tmp_path.glob(f"{STAGING_PREFIX}*"))


def test_python_argument_names_become_flags(files, tmp_path, capsys):
    code, _, err = run(["field", "--cloud", files / "dup.npy", "--out", tmp_path, "-q"], capsys)
    assert code == 2 and "--merge-duplicates" in err and "on_duplicates" not in err, err
    code, _, err = run(["field", "--cloud", files / "dup.npy", "--out", tmp_path, "-q", "--merge-duplicates"], capsys)
    assert code == 0, err


def test_unreadable_cloud_is_one_line(tmp_path, capsys):
    (tmp_path / "bad.ply").write_text("not a ply file\n")
    code, _, err = run(["field", "--cloud", tmp_path / "bad.ply", "--out", tmp_path / "o", "-q"], capsys)
    assert code == 2 and "bad.ply" in err and len(_error_lines(err)) == 1, err
    assert not (tmp_path / "o").exists()  # the --out folders made for the run are removed again


def test_run_folder_manifest_refusal_overwrite_and_shared_plotly(files, tmp_path, capsys):
    out = tmp_path / "o"
    code, so, err = run(["field", "--cloud", files / "banana.ply", "--out", out, "--seed", "3", "--plotly", "file"],
                        capsys)
    assert code == 0, err
    run_dir = out / "banana"
    assert f"wrote {run_dir}/" in so
    assert "[" in err and "orientation field" in err  # stage lines on stderr when not --quiet
    m = json.loads((run_dir / "run.json").read_text())
    assert m["status"] == "ok" and m["exit_code"] == 0 and m["seed"] == 3 and m["command"] == "field"
    assert m["argv"][:2] == ["heatfields", "field"] and m["versions"]["numpy"] == np.__version__
    stages = [st["stage"] for st in m["timings"]["stages"] if st["depth"] == 0]  # nested stages are indented
    assert stages[:3] == ["loading", "orientation field", "writing outputs"]
    assert all(st["seconds"] >= 0 for st in m["timings"]["stages"]) and m["timings"]["wall_s"] > 0
    import hashlib

    (inp,) = [i for i in m["inputs"] if i["flag"] == "cloud"]
    data = (files / "banana.ply").read_bytes()
    assert inp["bytes"] == len(data) and inp["sha256"] == hashlib.sha256(data).hexdigest()
    # one plotly.js at the root of --out, the page refers to it
    html = (run_dir / "index.html").read_text()
    assert (out / "plotly.min.js").stat().st_size > 1_000_000 and len(html) < 500_000
    assert 'src="../plotly.min.js"' in html
    # a second run into the same folder is refused, with the first untouched
    before = sorted(p.name for p in run_dir.iterdir())
    code, _, err = run(["field", "--cloud", files / "banana.ply", "--out", out, "--seed", "4"], capsys)
    assert code == 2 and "already holds a run" in err and "--overwrite" in err
    assert sorted(p.name for p in run_dir.iterdir()) == before
    assert json.loads((run_dir / "run.json").read_text())["seed"] == 3
    # --overwrite replaces it as a whole; --quiet silences the stage lines
    code, _, err = run(["field", "--cloud", files / "banana.ply", "--out", out, "--seed", "4", "--overwrite", "-q"],
                       capsys)
    assert code == 0 and "[" not in err, err
    assert json.loads((run_dir / "run.json").read_text())["seed"] == 4
    assert not list(out.glob(f"{STAGING_PREFIX}*"))


def test_warnings_printed_once_and_recorded(files, tmp_path, capsys):
    code, _, err = run(["field", "--cloud", files / "bowl.npy", "--keypoints", "0,100", "--out", tmp_path, "-q"],
                       capsys)
    assert code == 0, err
    lines = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    assert lines and len(lines) == len(set(lines))
    m = json.loads((tmp_path / "bowl" / "run.json").read_text())
    assert m["warnings"] and all(w["category"].endswith("Warning") for w in m["warnings"])
    assert len(m["warnings"]) == len(lines)


def test_dotted_file_name_stays_inside_out(files, tmp_path, capsys):
    out = tmp_path / "o"
    code, _, err = run(["field", "--cloud", files / "..npy", "--out", out, "-q"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["run"]  # '..npy' -> stem '.' -> 'run'
    assert (out / "run" / "field.npz").is_file()
    assert not (tmp_path / "field.npz").exists()


@pytest.mark.parametrize("name, safe", [("..", "run"), (".", "run"), ("../../etc", "_.._etc"), ("a/b", "a_b"),
                                        ("scan 1", "scan_1"), (".hidden", "hidden"), ("", "run"), ("x\x00y", "x_y")])
def test_safe_names(name, safe):
    assert safe_name(name) == safe
    assert Path("/r", safe_name(name)).resolve().parent == Path("/r").resolve()


def test_failed_task_exits_1_and_keeps_its_folder(tmp_path, capsys):
    code, so, err = run(["imitate", "maze", "--steps", "3", "--demos", "2", "--out", tmp_path, "-q"], capsys)
    assert code == 1, err
    assert "heatfields imitate: failed: ours did not reach the goal within 3 steps" in err
    m = json.loads((tmp_path / "maze" / "run.json").read_text())
    assert m["status"] == "failed" and m["exit_code"] == 1 and "did not reach the goal" in m["reason"]
    assert (tmp_path / "maze" / "summary.json").is_file()
    assert json.loads((tmp_path / "maze" / "summary.json").read_text())["success"] is False


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_leftovers_of_a_killed_run_are_removed(tmp_path, capsys):
    stale = tmp_path / f"{STAGING_PREFIX}banana-{_dead_pid()}-0badc0de"
    (stale / "half").mkdir(parents=True)
    alive = tmp_path / f"{STAGING_PREFIX}banana-{os.getpid()}-0000beef"  # a live process's: kept
    alive.mkdir()
    (tmp_path / "banana.ply").write_text("not a ply file\n")  # fails after the run folder is prepared
    code, _, err = run(["field", "--cloud", tmp_path / "banana.ply", "--out", tmp_path, "-q"], capsys)
    assert code == 2 and "banana.ply" in err
    assert "removed" in err and stale.name in err and not stale.exists()
    assert alive.exists()


def test_a_bug_is_one_line_with_the_way_to_the_traceback(monkeypatch, tmp_path, capsys):
    import heatfields.commands.imitate as imitate

    def broken(args):
        raise TypeError("unsupported operand")

    monkeypatch.setattr(imitate, "_run", broken)
    code, _, err = run(["imitate", "maze", "--out", tmp_path], capsys)
    assert code == 3 and "internal error" in err and "TypeError: unsupported operand" in err
    assert "HEATFIELDS_DEBUG=1" in err and "Traceback" not in err
    assert not (tmp_path / "maze").exists() and not list(tmp_path.glob(f"{STAGING_PREFIX}*"))
    code, _, err = run(["imitate", "maze", "--out", tmp_path, "--debug"], capsys)
    assert code == 3 and "Traceback" in err


def test_interrupt_in_process_leaves_no_folder(monkeypatch, tmp_path, capsys):
    import heatfields.commands.imitate as imitate

    def interrupted(args):
        (Path(args.out) / "partial.txt").write_text("half")
        raise KeyboardInterrupt

    monkeypatch.setattr(imitate, "_run", interrupted)
    code, _, err = run(["imitate", "maze", "--out", tmp_path], capsys)
    assert code == 130 and "interrupted" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_run_folder_unit(tmp_path):
    rf = RunFolder(tmp_path / "a" / "b", "x")
    p = rf.prepare()
    assert p.name.startswith(STAGING_PREFIX) and p.parent == tmp_path / "a" / "b"
    (p / "f.txt").write_text("1")
    assert rf.commit({"status": "ok"}) == tmp_path / "a" / "b" / "x"
    assert json.loads((tmp_path / "a" / "b" / "x" / "run.json").read_text())["status"] == "ok"
    rf2 = RunFolder(tmp_path / "a" / "b", "x")
    with pytest.raises(Exception, match="already holds a run"):
        rf2.prepare()
    rf3 = RunFolder(tmp_path / "a" / "b", "x", overwrite=True)
    (rf3.prepare() / "g.txt").write_text("2")
    rf3.commit(None)
    assert sorted(q.name for q in (tmp_path / "a" / "b" / "x").iterdir()) == ["g.txt"]


# ------------------------------------------------------------------------- real processes
def _cli(*args, **kw):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("HEATFIELDS_DEBUG", None)
    return subprocess.Popen([sys.executable, "-m", "heatfields", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, **kw)


def test_subprocess_errors_have_no_traceback(tmp_path):
    for argv, status in [(["field", "--cloud", tmp_path / "missing.ply"], 2), (["peel", "--cloud", "c", "--seed", "-1"], 2),
                         (["explore-arm", "--steps", "0"], 2)]:
        p = _cli(*argv, cwd=tmp_path)
        out, err = p.communicate(timeout=120)
        assert p.returncode == status and "Traceback" not in err and len(_error_lines(err)) == 1, err


def _wait_for(cond, timeout=120.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if cond():
            return True
        time.sleep(0.1)
    return False


@pytest.mark.parametrize("sig, status, word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")])
def test_signal_exits_with_its_status_and_leaves_no_partial_folder(tmp_path, sig, status, word):
    out = tmp_path / "o"
    p = _cli("explore", "--points", "300", "--eigs", "30", "--max-time", "100000", "--rmse", "0", "--out", out)
    assert _wait_for(lambda: any(out.glob(f"{STAGING_PREFIX}*")) or p.poll() is not None)
    time.sleep(1.0)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == status and word in err and "Traceback" not in err, err
    assert not out.exists() or list(out.iterdir()) == []  # no partial run folder, no staging folder


def test_sigint_in_demo_exits_130_without_traceback(tmp_path):
    p = _cli("demo", "--quick", "--out", tmp_path / "d", cwd=tmp_path)
    assert _wait_for(lambda: (tmp_path / "d").exists() or p.poll() is not None)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err, err


def test_sigkill_leftover_is_cleaned_by_the_next_run(tmp_path, capsys):
    out = tmp_path / "o"
    p = _cli("explore", "--points", "300", "--eigs", "30", "--max-time", "100000", "--rmse", "0", "--out", out)
    assert _wait_for(lambda: any(out.glob(f"{STAGING_PREFIX}*")))
    p.kill()
    p.wait()
    (left,) = list(out.glob(f"{STAGING_PREFIX}*"))
    assert not (out / "dimple").exists()  # a killed run is never mistaken for a finished one
    # the next run into the same place (here one that then fails on its input, which is quick)
    (tmp_path / "dimple.ply").write_text("not a ply file\n")
    code = main(["explore", "--cloud", str(tmp_path / "dimple.ply"), "--stiffness", "red", "--out", str(out), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and "removed" in err and left.name in err, err
    assert not left.exists() and not (out / "dimple").exists()


def test_library_names_are_translated_to_flags():
    from heatfields.cli import _translate

    p = SUBS["cover"]
    assert _translate("stall_window must be >= 1, got 0", p) == "--stall-window must be >= 1, got 0"
    assert _translate("metric_every must be >= 1", p) == "--metric-every must be >= 1"
    assert _translate("an_unknown_name must be >= 1", p) == "an_unknown_name must be >= 1"
    assert "--merge-duplicates" in _translate("3 points coincide. Pass on_duplicates='merge' to merge them", SUBS["field"])
    assert "on_duplicates" not in _translate("x. Pass on_duplicates='merge' to merge them", p)


def test_debug_environment_variable_shows_the_traceback(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("HEATFIELDS_DEBUG", "1")
    (tmp_path / "bad.ply").write_text("not a ply file\n")
    code, _, err = run(["field", "--cloud", tmp_path / "bad.ply", "--out", tmp_path / "o"], capsys)
    assert code == 2 and "Traceback" in err and "FileFormatError" in err


def test_strip_rst_and_help_of_the_top_level(capsys):
    from heatfields.cli import strip_rst

    assert strip_rst("see :func:`heatfields.geometry.load` and ``--out``") == "see heatfields.geometry.load and '--out'"
    assert strip_rst(":class:`~heatfields.fields.OrientationField`") == "heatfields.fields.OrientationField"
    assert main(["--help"]) == 0
    assert "Exit status: 0 success" in capsys.readouterr().out


def test_unwritable_out_is_refused(monkeypatch, tmp_path, capsys):
    import heatfields.commands._runtime as rt

    monkeypatch.setattr(rt.os, "access", lambda path, mode: False)  # as a user without write permission sees it
    code, _, err = run(["imitate", "maze", "--out", tmp_path / "o"], capsys)
    assert code == 2 and "--out" in err and "is not writable" in err


def test_clamped_eigenpairs_are_a_warning_in_stderr_and_run_json(files, tmp_path, capsys):
    """'cover --eigs 100000' used to be clamped without a word."""
    from heatfields.geometry import shapes

    P = shapes.bowl(80, rng=0).points
    np.save(tmp_path / "bowl.npy", P)
    np.save(tmp_path / "q.npy", (P[:, 0] > 0).astype(float))
    code, _, err = run(["cover", "--cloud", tmp_path / "bowl.npy", "--target", tmp_path / "q.npy", "--steps", "3",
                        "--eigs", "100000", "--plotly", "cdn", "--out", tmp_path / "o", "-q"], capsys)
    assert code == 0, err
    (line,) = [ln for ln in err.splitlines() if "--eigs 100000" in ln]
    assert line.startswith("warning: ") and line.endswith("[ClampedParameterWarning]") and "clamped to 78" in line
    m = json.loads((tmp_path / "o" / "bowl" / "run.json").read_text())
    assert any(w["category"] == "ClampedParameterWarning" for w in m["warnings"])
    assert json.loads((tmp_path / "o" / "bowl" / "summary.json").read_text())["n_eigs"] == 78


def test_library_messages_name_what_the_command_line_can_change(files, tmp_path, capsys):
    tiny = tmp_path / "tiny.xyz"
    tiny.write_text("0 0 0\n1 0 0\n0 1 0\n")
    code, _, err = run(["field", "--cloud", tiny, "--out", tmp_path / "a", "-q"], capsys)
    assert code == 2 and "give a cloud with more points" in err and "smaller k" not in err, err
    code, _, err = run(["cover", "--cloud", files / "banana.ply", "--target", files / "banana.ply", "--out",
                        tmp_path / "b", "-q"], capsys)
    assert code == 2 and "--target" in err and "not a .npy array file" in err and "allow_pickle" not in err, err


def test_first_run_note_when_the_numba_cache_is_empty(tmp_path, capsys, monkeypatch):
    import heatfields._numba as nb

    pkg = tmp_path / "pkg"
    (pkg / "sub" / "__pycache__").mkdir(parents=True)
    (pkg / "sub" / "__pycache__" / "mod.cpython-311.pyc").write_bytes(b"")
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert nb.cache_is_cold(str(pkg)) == nb.HAVE_NUMBA  # only .pyc files: nothing compiled yet
    (pkg / "sub" / "__pycache__" / "mod.kernel-12.py311.nbi").write_bytes(b"")
    assert nb.cache_is_cold(str(pkg)) is False
    # the CLI says so once per command, on stderr with the progress lines, and not with --quiet
    monkeypatch.setattr(nb, "cache_is_cold", lambda root=None: True)
    code, _, err = run(["info"], capsys)
    assert code == 0 and "first run on this install: numba compiles" in err
    code, _, err = run(["info", "--quiet"], capsys)
    assert code == 0 and "first run" not in err
    monkeypatch.setattr(nb, "cache_is_cold", lambda root=None: False)
    assert "first run" not in run(["info"], capsys)[2]
