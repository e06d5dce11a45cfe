"""The main job ``heatfields demo`` (its four sections, the page, ``--only`` and the exit status)
and the ``field`` / ``peel`` / ``slice`` / ``surface-cover`` commands on a user's file."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from heatfields.cli import main
from heatfields.geometry import shapes
from heatfields.geometry.io import save

SECTIONS = ["fields", "tactile", "wholebody", "imitation"]


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory):
    from heatfields.commands.demo import run_demo

    out = tmp_path_factory.mktemp("demo")
    summary = run_demo(out, quick=True, seed=0)
    return out, summary


def _section(out, key):
    return json.loads((out / key / "summary.json").read_text())


def test_demo_runs_every_section_and_writes_its_files(demo_out):
    out, summary = demo_out
    assert summary["sections_run"] == SECTIONS and list(summary["sections"]) == SECTIONS
    assert summary["exit_status"] == 0, {k: [c for c in v["checks"] if c["required"] and not c["passed"]]
                                         for k, v in summary["sections"].items()}
    for name in ["index.html", "summary.json", *summary["figures"]]:
        assert (out / name).is_file() and (out / name).stat().st_size > 1000, name
    assert len(summary["figures"]) >= 8 and all(f.endswith(".png") for f in summary["figures"])
    assert json.loads((out / "summary.json").read_text())["exit_status"] == 0
    for key in SECTIONS:
        s = summary["sections"][key]
        assert s["status"] == "ok" and s["wall_time_s"] > 0 and s["checks"]
        sec = _section(out, key)
        assert sec["checks"] == s["checks"] and sec["wall_time_s"] > 0
        assert all(c["passed"] for c in s["checks"] if c["required"])


def test_fields_section_invariants(demo_out):
    out, _ = demo_out
    s = _section(out, "fields")
    assert set(s["objects"]) == {"banana", "bent capsule", "pear scan (noise, half missing)", "bowl (inside)"}
    for name, obj in s["objects"].items():
        assert obj["frames_orthonormality_error"] < 1e-9 and abs(obj["frames_min_det"] - 1) < 1e-9
        assert obj["preprocessing_total_s"] > 0
        for task, st in obj["trajectories"].items():
            assert st["done"], (name, task)
            assert st["n_steps"] > 20
    for name in ("banana", "bent capsule", "pear scan (noise, half missing)"):
        # automatic keypoints near the true ends (the pear scan has noise and half missing)
        assert max(s["objects"][name]["keypoints"]["distance_to_true_ends_m"]) < 0.02, name
    assert {"peel", "slice"} <= set(s["objects"]["banana"]["trajectories"])
    assert "cover" in s["objects"]["bowl (inside)"]["trajectories"]
    assert s["workspace_slice"]["nearest_frame_over_ours_mean_angle"] > 1.0


def test_tactile_section_invariants(demo_out):
    out, _ = demo_out
    s = _section(out, "tactile")
    c = s["coverage"]
    # an open single-view scan whose normals all face the camera (the viewpoint rule)
    assert c["normals_facing_camera"] == 1.0 and c["target_points"] > 0
    assert c["n_points"] == pytest.approx(s["config"]["n_points"], rel=0.15)  # virtual_scan: within ~10%
    # the coverage metric decreases from its start by the acceptance figure, without a stall
    assert c["metric_final"] < c["metric_initial"]
    assert c["metric_fall"] == pytest.approx(1 - c["metric_final"] / c["metric_initial"], rel=1e-12)
    assert c["metric_fall"] >= 0.3 and c["target_reached"] >= 0.9 and c["guard_fraction"] < 0.2
    assert c["stalled"] is False and c["stall_step"] == -1
    g = s["gp"]
    assert g["rmse_final_kpa"] <= 0.75 * g["rmse_first_batch_kpa"]
    assert g["n_samples"] > 0 and g["stop_reason"] in ("rmse", "time", "plateau")
    # the 2 kPa threshold is reported, not required
    (thr,) = [ch for ch in s["checks"] if "threshold" in ch["name"]]
    assert thr["required"] is False and thr["passed"] == (g["stop_reason"] == "rmse")


def test_wholebody_section_invariants(demo_out):
    """Metric falls for both robots; the executed joint paths (recomputed here from the saved
    configurations) stay within the velocity, acceleration and jerk limits."""
    from heatfields.commands.demo.wholebody import planar_demo_arm
    from heatfields.robots.robot import franka_panda

    out, _ = demo_out
    s = _section(out, "wholebody")
    z = np.load(out / "wholebody" / "paths.npz")
    for key, robot, q in (("planar", planar_demo_arm(), z["planar_q"]), ("panda", franka_panda(), z["panda_q"])):
        r = s[key]
        assert q.shape == (r["steps"] + 1, robot.chain.n_joints)
        assert r["metric_final"] <= 0.8 * r["metric_initial"], key
        dt = r["dt_s"]
        v = np.diff(q, axis=0) / dt
        a = np.diff(v, axis=0) / dt
        j = np.diff(a, axis=0) / dt
        ch = robot.chain
        assert np.all(np.isfinite(ch.acceleration_limit)) and np.all(np.isfinite(ch.jerk_limit))
        assert np.max(np.abs(v) / ch.velocity_limit) <= 1 + 1e-9, key
        assert np.max(np.abs(a) / ch.acceleration_limit) <= 1 + 1e-9, key
        assert np.max(np.abs(j) / ch.jerk_limit) <= 1 + 1e-9, key
        assert np.max(np.abs(a) / ch.acceleration_limit) == pytest.approx(r["limit_ratios"]["acceleration"])
        assert np.max(np.abs(v)) > 0.05  # it moved
    assert s["panda"]["motion"]["min_floor_clearance"] >= 0 and s["panda"]["barrier_unmet_steps"] == 0


def test_imitation_section_invariants(demo_out):
    out, _ = demo_out
    s = _section(out, "imitation")
    assert s["default_friction"] == 0.5
    nom = s["runs"]["nominal"]
    assert nom["friction"] == 0.5 and nom["success"] and nom["wall_contacts"] == 0 and nom["contact_steps"] == 0
    assert nom["steps"] < s["config"]["max_steps"]
    free = s["runs"]["displaced, frictionless"]
    assert free["friction"] == 0.0 and free["success"] and free["displacement_m"] > s["free_play_m"]
    assert not s["runs"]["displaced, replay baseline"]["success"]  # beyond the free play: replay hits the wall
    # the displaced run under friction is reported whatever its outcome, and is not required
    fr = s["runs"]["displaced"]
    (chk,) = [c for c in s["checks"] if c["name"].startswith("displaced (mu = 0.5, ours)")]
    assert chk["required"] is False and chk["passed"] == fr["success"]
    if not fr["success"]:
        assert fr["steps"] == s["config"]["max_steps"] and fr["contact_steps"] > 0


def test_demo_page_is_self_contained_with_one_plotly_copy(demo_out):
    from plotly.offline import get_plotlyjs

    from heatfields.viz.html import external_urls

    out, summary = demo_out
    text = (out / "index.html").read_text()
    assert external_urls(text) == []
    assert not re.search(r"https?://", text), re.findall(r"https?://\S{0,40}", text)[:5]
    assert "cdn." not in text  # e.g. cdn.plot.ly, cdn.jsdelivr.net are neither loaded nor named
    assert not re.search(r"<script[^>]+src=", text) and not re.search(r"<link[^>]+href=", text)
    js = get_plotlyjs()
    # a stretch of the bundle's code without any URL (the page neutralises URLs) occurs once
    marker = next(js[i:i + 200] for i in range(len(js) // 2, len(js), 200) if "http" not in js[i:i + 200])
    assert text.count(marker) == 1
    assert len(js) * 0.9 < len(text) < len(js) * 1.6  # one copy plus the data
    m = re.search(r'<script type="application/json" id="heatfields-data">(.*?)</script>', text, re.S)
    data = json.loads(m.group(1))
    assert [s["key"] for s in data["sections"]] == SECTIONS
    assert all(s["status"] == "ok" for s in data["sections"])
    n_views = sum(len(s["views"]) for s in data["sections"])
    assert text.count("Plotly.newPlot(") == n_views >= 10
    fields = data["sections"][0]
    assert [v["name"] for v in fields["views"]] == list(_section(out, "fields")["objects"])
    peel_end = fields["views"][0]["trajectories"]["peel"]["end"]
    assert f"{peel_end[0]}" in text  # the trajectory coordinates themselves are in the plot data
    kinds = {v["kind"] for s in data["sections"] for v in s["views"]}
    assert kinds == {"scene", "plot"}
    for s in data["sections"]:  # every section explains itself and shows its checks
        sec = text[text.index(f'<section id="{s["key"]}">'):]
        sec = sec[: sec.index("</section>")]
        assert "What is shown" in sec and "Expected outcomes" in sec and "<table class=\"checks\">" in sec


def test_only_selects_sections_and_progress_goes_to_stderr(tmp_path, capsys):
    from heatfields.commands.demo import parse_sections

    assert parse_sections(None) == SECTIONS
    assert parse_sections(["imitation,fields"]) == ["fields", "imitation"]  # page order
    assert parse_sections(["wholebody", "fields"]) == ["fields", "wholebody"]
    out = tmp_path / "wb"
    assert main(["demo", "--quick", "--only", "wholebody", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert not (out / "summary.json").exists()
    out = out / "demo"  # the run folder (docs/cli.md), with its manifest
    assert json.loads((out / "run.json").read_text())["exit_code"] == 0
    assert "[demo" in cap.err and "section wholebody" in cap.err and "[demo" not in cap.out
    assert "wholebody: ok" in cap.out
    s = json.loads((out / "summary.json").read_text())
    assert s["sections_run"] == ["wholebody"] and list(s["sections"]) == ["wholebody"]
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["wholebody"]
    text = (out / "index.html").read_text()
    assert '<section id="wholebody">' in text and '<section id="fields">' not in text
    assert main(["demo", "--only", "maze", "--out", str(tmp_path / "bad")]) == 2
    assert "unknown section" in capsys.readouterr().err and not (tmp_path / "bad").exists()


def test_a_failing_section_gives_a_nonzero_exit(tmp_path, capsys, monkeypatch):
    """A step budget too short for the maze (the nominal run needs about 60 steps): the
    nominal run fails, the section says so and the demo exits 1."""
    from heatfields.commands.demo import imitation, run_demo

    s = run_demo(tmp_path / "a", only="imitation", configs={"imitation": imitation.ImitationConfig(max_steps=20)})
    assert s["exit_status"] == 1 and s["sections"]["imitation"]["status"] == "failed"
    failed = [c["name"] for c in s["sections"]["imitation"]["checks"] if c["required"] and not c["passed"]]
    assert "nominal (mu = 0.5): reached the goal" in failed
    assert capsys.readouterr().err == ""  # quiet by default in the library call
    assert "[failed]" in (tmp_path / "a" / "index.html").read_text()
    monkeypatch.setattr(imitation.ImitationConfig, "quick", classmethod(lambda cls: cls(max_steps=20)))
    assert main(["demo", "--quick", "--only", "imitation", "--out", str(tmp_path / "b")]) == 1
    out = capsys.readouterr().out
    assert "imitation: failed" in out and "FAILED: nominal" in out and "exit status 1" in out


def test_a_section_stopped_by_a_library_error_fails_and_the_others_run(tmp_path, monkeypatch):
    from heatfields.commands.demo import run_demo, wholebody
    from heatfields.errors import SolverError

    def broken(*args, **kwargs):
        raise SolverError("the factorisation did not converge")

    monkeypatch.setattr(wholebody, "run_wholebody", broken)
    s = run_demo(tmp_path, only="wholebody,imitation", quick=True)
    assert s["exit_status"] == 1 and s["sections"]["imitation"]["status"] == "ok"
    (chk,) = s["sections"]["wholebody"]["checks"]
    assert s["sections"]["wholebody"]["status"] == "failed" and "did not converge" in chk["value"]
    assert "did not converge" in (tmp_path / "index.html").read_text()
    assert json.loads((tmp_path / "wholebody" / "summary.json").read_text())["error"].startswith("SolverError")


def test_field_command_on_a_file(tmp_path, capsys):
    f = tmp_path / "banana.ply"
    save(f, shapes.banana(900))
    out = tmp_path / "field"
    assert main(["field", "--cloud", str(f), "--out", str(out)]) == 0
    out = out / "banana"  # the run folder is named by the input file stem
    s = json.loads((out / "summary.json").read_text())
    assert s["field"]["keypoints"]["kind"] == "auto" and s["field"]["frames_min_det"] > 0.999
    z = np.load(out / "field.npz")
    assert z["frames"].shape == (900, 3, 3)
    assert (out / "index.html").is_file() and (out / "field.png").is_file()
    assert main(["field", "--cloud", str(f), "--keypoints", "0,10", "--beta", "50", "--out", str(out.parent)]) == 2
    assert "already holds a run" in capsys.readouterr().err  # refused, the first run is untouched
    assert main(["field", "--cloud", str(f), "--keypoints", "0,10", "--beta", "50", "--out", str(out.parent),
                 "--overwrite"]) == 0
    assert json.loads((out / "summary.json").read_text())["field"]["beta"] == 50.0


def test_action_commands_on_a_file(tmp_path):
    ban = tmp_path / "banana.ply"
    save(ban, shapes.banana(900))
    bowl = tmp_path / "bowl.xyz"
    save(bowl, shapes.bowl(900))
    assert main(["peel", "--cloud", str(ban), "--n-peels", "2", "--out", str(tmp_path / "p"), "--walks", "64"]) == 0
    s = json.loads((tmp_path / "p" / "banana" / "summary.json").read_text())
    assert s["primitive"] == "peel" and s["trajectory"]["done"]
    assert main(["slice", "--cloud", str(ban), "--n-slices", "2", "--out", str(tmp_path / "s"), "--walks", "64"]) == 0
    assert main(["surface-cover", "--cloud", str(bowl), "--max-loops", "3", "--out", str(tmp_path / "c"),
                 "--walks", "64"]) == 0
    assert "cover_positions" in np.load(tmp_path / "c" / "bowl" / "field.npz").files


def test_commands_report_bad_input(tmp_path, capsys):
    f = tmp_path / "sphere.npy"
    np.save(f, shapes.sphere(600).points)
    assert main(["field", "--cloud", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "not elongated" in capsys.readouterr().err
    assert main(["field", "--cloud", str(f), "--keypoints", "1,1", "--out", str(tmp_path / "o")]) == 2
    assert "coincide" in capsys.readouterr().err
    assert main(["field", "--cloud", str(f), "--keypoints", "a,b", "--out", str(tmp_path / "o")]) == 2
    assert main(["field", "--cloud", str(tmp_path / "missing.ply")]) == 2
    assert "no such file" in capsys.readouterr().err
