"""The main job ``heatfields demo`` and the ``field`` / ``peel`` / ``slice`` / ``surface-cover``
commands on a user's file."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from heatfields.cli import main
from heatfields.geometry import shapes
from heatfields.geometry.io import save


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory):
    from heatfields.commands.demo import run_demo

    out = tmp_path_factory.mktemp("demo")
    summary = run_demo(out, quick=True, seed=0)
    return out, summary


def test_demo_writes_html_pngs_and_summary(demo_out):
    out, summary = demo_out
    for name in ["index.html", "summary.json", *summary["figures"]]:
        assert (out / name).is_file() and (out / name).stat().st_size > 1000, name
    assert len([f for f in summary["figures"] if f.endswith(".png")]) >= 4
    s = json.loads((out / "summary.json").read_text())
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
    ws = s["workspace_slice"]
    assert ws["nearest_frame_over_ours_mean_angle"] > 1.0
    assert s["wall_time_s"] > 0


def test_demo_html_is_self_contained_with_the_data(demo_out):
    out, summary = demo_out
    text = (out / "index.html").read_text()
    assert not re.search(r"https?://", text), re.findall(r"https?://\S{0,40}", text)[:5]
    assert "cdn." not in text  # e.g. cdn.plot.ly, cdn.jsdelivr.net are neither loaded nor named
    # no <script src=...> or <link href=...> tags at all: everything is inline
    assert not re.search(r"<script[^>]+src=", text) and not re.search(r"<link[^>]+href=", text)
    assert "Plotly.newPlot" in text and len(text) > 3_000_000  # plotly.js inlined
    m = re.search(r'<script type="application/json" id="heatfields-data">(.*?)</script>', text, re.S)
    data = json.loads(m.group(1))
    names = [v["name"] for v in data["views"]]
    assert names == list(summary["objects"])
    ban = data["views"][0]
    assert ban["n_points"] == summary["objects"]["banana"]["n_points"]
    assert {"slice", "peel"} <= set(ban["trajectories"])
    # the trajectory coordinates themselves are in the plot data
    end = ban["trajectories"]["peel"]["end"]
    assert f"{end[0]}" in text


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
