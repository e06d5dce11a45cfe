"""Package contract: root exports, CLI entry points, bench JSON format, import cost."""

import ast
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import heatfields as hf

CONTRACT = ["PointCloud", "load", "laplacian", "HeatSolver", "SpectralBasis", "diffusion_time",
            "geodesic_distance", "HeatfieldsError"]


def test_all_names_exist():
    for name in hf.__all__:
        assert hasattr(hf, name), f"__all__ names {name!r} but heatfields has no such attribute"


def test_dir_lists_the_lazy_names():
    assert set(hf.__all__) <= set(dir(hf))


def test_unknown_root_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no_such_name"):
        hf.no_such_name  # noqa: B018
    assert not hasattr(hf, "no_such_name")


def test_lazy_table_and_type_checking_block_agree():
    """``_EXPORTS`` (what ``__getattr__`` loads), the ``TYPE_CHECKING`` imports and ``__all__``
    name the same objects, and each lazy name resolves to the object of the module it names."""
    import importlib

    init = Path(hf.__file__)
    tree = ast.parse(init.read_text())
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING")
    tc = {}
    for node in block.body:
        assert isinstance(node, ast.ImportFrom) and node.level == 1
        for a in node.names:
            if a.name in hf._MODULES:  # "from .geometry import shapes", "from . import lie"
                tc[a.name] = f"{node.module}.{a.name}" if node.module else a.name
            else:
                tc[a.name] = node.module
    assert tc == hf._EXPORTS
    # eager: the version and every class the root imports from .errors at module level
    eager = {"__version__"} | {a.name for n in tree.body if isinstance(n, ast.ImportFrom) and n.module == "errors"
                               for a in n.names}
    assert {"HeatfieldsError", "InputError", "TaskFailedError", "HeatfieldsWarning"} <= eager
    assert set(hf.__all__) == set(hf._EXPORTS) | eager
    assert len(hf.__all__) == len(set(hf.__all__))
    for name, path in hf._EXPORTS.items():
        mod = importlib.import_module(f"heatfields.{path}")
        assert getattr(hf, name) is (mod if name in hf._MODULES else getattr(mod, name))


def _imported_after(code: str) -> set[str]:
    """Top-level package names in ``sys.modules`` after running ``code`` in a fresh interpreter."""
    r = subprocess.run([sys.executable, "-c", code + "\nimport sys; print(' '.join(sorted(sys.modules)))"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return {m.split(".")[0] for m in r.stdout.split()}


HEAVY = {"numba", "scipy", "matplotlib", "plotly", "potpourri3d", "robust_laplacian", "cholespy", "pykdtree",
         "trimesh"}


def test_import_heatfields_loads_no_heavy_dependency():
    loaded = _imported_after("import heatfields")
    assert not loaded & HEAVY, f"import heatfields imported {sorted(loaded & HEAVY)}"
    assert "heatfields" in loaded


def test_cli_help_loads_no_heavy_dependency():
    """``heatfields --help`` builds every sub-command parser: register() must stay cheap."""
    loaded = _imported_after("import contextlib, io\nfrom heatfields.cli import build_parser\n"
                             "with contextlib.redirect_stdout(io.StringIO()):\n    build_parser().format_help()")
    assert not loaded & HEAVY, f"building the CLI parser imported {sorted(loaded & HEAVY)}"


def test_first_use_of_a_lazy_name_imports_its_module():
    loaded = _imported_after("import heatfields\nheatfields.SpectralBasis")
    assert "scipy" in loaded


def test_one_version_source():
    from heatfields import _version

    root = Path(__file__).resolve().parents[1]
    meta = tomllib.loads((root / "pyproject.toml").read_text())
    assert "version" not in meta["project"] and "version" in meta["project"]["dynamic"]
    assert meta["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "heatfields._version.__version__"}
    assert hf.__version__ is _version.__version__
    r = _cli("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"heatfields {_version.__version__}"


def test_explore_command_methods_match_the_library():
    from heatfields.commands import explore as cmd
    from heatfields.estimation.explore import METHODS

    assert cmd.METHODS == METHODS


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
