"""Package contract: root exports, CLI entry points, bench JSON format."""

import json
import subprocess
import sys

import pytest

import heatfields as hf

CONTRACT = ["PointCloud", "load", "laplacian", "HeatSolver", "SpectralBasis", "diffusion_time",
            "geodesic_distance", "HeatfieldsError"]


def test_all_names_exist():
    for name in hf.__all__:
        assert hasattr(hf, name), f"__all__ names {name!r} but heatfields has no such attribute"


@pytest.mark.parametrize("name", CONTRACT)
def test_contract_names_at_root(name):
    assert name in hf.__all__
    assert getattr(hf, name) is not None


def test_errors_share_one_root():
    for name in ("InputError", "GeometryError", "SolverError", "StabilityError", "FileFormatError",
                 "MissingDependencyError"):
        assert issubclass(getattr(hf, name), hf.HeatfieldsError)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "heatfields.cli", *args], capture_output=True, text=True, timeout=600)


def test_cli_help_and_info():
    r = _cli("--help")
    assert r.returncode == 0 and "bench" in r.stdout and "info" in r.stdout
    r = _cli("info")
    assert r.returncode == 0
    assert "sparse Cholesky" in r.stdout and "kd-tree" in r.stdout and "numba" in r.stdout


def test_cli_reports_heatfields_errors_cleanly():
    r = _cli("bench", "no-such-suite")
    assert r.returncode == 2
    assert "unknown bench suite" in r.stderr and "Traceback" not in r.stderr


def test_bench_core_json_format(tmp_path):
    out = tmp_path / "core.json"
    r = _cli("bench", "core", "--quick", "--json", str(out))
    assert r.returncode == 0, r.stderr
    records = json.loads(out.read_text())
    assert records, "bench core produced no records"
    keys = {"suite", "name", "n_points", "value", "unit", "baseline", "ratio"}
    for rec in records:
        assert set(rec) == keys
        assert rec["suite"] == "core"
        assert rec["value"] is not None and rec["value"] >= 0
        if rec["baseline"] is not None:
            assert rec["ratio"] is not None and rec["ratio"] > 0
