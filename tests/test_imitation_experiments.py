"""Ch. 5 reproductions: experiment options (``reproduce fig5.10 --sim``), the Wilson interval
of the success tables, and (slow) the CI-sized Fig. 5.9 / 5.10 runs."""

from __future__ import annotations

import numpy as np
import pytest

import heatfields.experiments as ex
from heatfields.errors import InputError
from heatfields.experiments.imitation import wilson_interval


def test_wilson_interval_closed_form():
    # k = 0: [0, z^2 / (n + z^2)]; symmetric in k <-> n - k
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and hi == pytest.approx(1.96**2 / (20 + 1.96**2))
    a, b = wilson_interval(5, 20)
    c, d = wilson_interval(15, 20)
    assert a == pytest.approx(1 - d) and b == pytest.approx(1 - c)
    assert a < 0.25 < b
    # it shrinks like 1/sqrt(n) around p
    w1 = np.diff(wilson_interval(50, 100))[0]
    w2 = np.diff(wilson_interval(5000, 10000))[0]
    assert w1 / w2 == pytest.approx(10.0, rel=0.02)


def test_options_reach_the_experiment_and_unused_ones_are_refused(tmp_path, monkeypatch):
    seen = {}

    def uses(ctx):
        seen["sim"] = ctx.option("sim", "kinematic")
        return {}

    def ignores(ctx):
        return {}

    monkeypatch.setattr(ex, "registry", lambda: {"uses": uses, "ignores": ignores})
    s = ex.run_experiment("uses", tmp_path, options={"sim": "mujoco"})
    assert seen["sim"] == "mujoco" and s["options"] == {"sim": "mujoco"}
    ex.run_experiment("uses", tmp_path, options={"sim": None})  # not given on the command line
    assert seen["sim"] == "kinematic"
    with pytest.raises(InputError, match="does not take"):
        ex.run_experiment("ignores", tmp_path, options={"sim": "mujoco"})


def test_fig5_10_rejects_an_unknown_simulator(tmp_path):
    with pytest.raises(InputError, match="--sim"):
        ex.run_experiment("fig5.10", tmp_path, options={"sim": "bullet"})


def test_reproduce_cli_has_the_sim_option():
    from heatfields.cli import build_parser

    args = build_parser().parse_args(["reproduce", "fig5.10", "--sim", "mujoco", "--quick"])
    assert args.sim == "mujoco"


@pytest.mark.slow
def test_fig5_9_quick_both_frictions(tmp_path):
    s = ex.run_experiment("fig5.9", tmp_path, quick=True)
    for mu in ("mu0", "mu0.5"):
        # nominal layout: ours succeeds every time without touching a wall
        assert s[f"{mu}_ours_nominal_successes"] == s[f"{mu}_ours_nominal_runs"]
        assert s[f"{mu}_ours_nominal_max_contacts"] == 0
        assert s[f"{mu}_ours_nominal_max_aperture_deviation_m"] < s["free_play_m"]
        assert s[f"{mu}_replay_successes"] == 0  # displaced gaps block pure replay
    assert s["mu0_ours_successes"] >= s["mu0_replay_successes"]


@pytest.mark.slow
def test_fig5_10_quick_in_mujoco(tmp_path):
    pytest.importorskip("mujoco")
    s = ex.run_experiment("fig5.10", tmp_path, quick=True, options={"sim": "mujoco"})
    assert s["simulator"] == "mujoco" and s["n_trials"] == 3
    assert s["replay_successes"] == 0  # 3.2-4.2 mm off with 0.5 mm clearance: replay lands on the rim
    for row in s["table"]:
        for m in ("ours", "ours_thesis", "replay"):
            assert row[f"{m}_success"] == (row[f"{m}_max_depth_mm"] >= s["success_depth_mm"] - 1e-9)
