"""Layer contract: every heatfields import (module- or function-level, absolute or relative)
goes down the layer order of ``docs/developing.md``, never up or sideways, and never reaches a
private name (a name or module segment starting with ``_``) of another package.

``LAYERS`` below must equal the table in ``docs/developing.md`` (checked), so the order is
stated in one place for readers and enforced here.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "heatfields"

# rank: a package imports only packages of strictly lower rank, the base layer (rank 0) and itself.
LAYERS = {
    "errors": 0, "_validation": 0, "_numba": 0, "_smallmat": 0, "_io": 0, "_progress": 0, "_version": 0,
    "spatial": 1, "lie": 1,
    "geometry": 2,
    "operators": 3,
    "diffusion": 4, "wos": 4, "robots": 4,
    "ergodic": 5, "fields": 5, "imitation": 5,
    "estimation": 6, "tasks": 6,
    "viz": 7,
    "experiments": 8,
    "bench": 9, "sweep": 9,
    "(root)": 10, "commands": 11, "cli": 12, "__main__": 13,
}
BASE = frozenset(k for k, v in LAYERS.items() if v == 0)
# third-party numerics that viz (drawing only: numpy, matplotlib, plotly) must not import
VIZ_FORBIDDEN_THIRD_PARTY = frozenset({"scipy", "numba", "potpourri3d", "robust_laplacian", "cholespy", "pykdtree",
                                       "trimesh", "sksparse", "mujoco"})


def _modname(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _package(mod: str) -> str:
    """The layer-table key of a module: ``heatfields.geometry.io`` -> ``geometry``."""
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else "(root)"


def _imports(root: Path):
    """``(path, line, importing module, imported module, imported name or None)`` for every
    heatfields import under ``root``; relative imports are resolved."""
    pkg = root.name
    for path in sorted(root.rglob("*.py")):
        mod = _modname(path, root)
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    base = base[: len(base) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if target.split(".")[0] != pkg:
                    continue
                for alias in node.names:
                    yield path, node.lineno, mod, target, alias.name
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] == pkg:
                        yield path, node.lineno, mod, alias.name, None


def violations(root: Path, layers: dict[str, int] = LAYERS) -> list[str]:
    base = {k for k, v in layers.items() if v == 0}
    out = []
    for path, line, src, mod, name in _imports(root):
        a = _package(src)
        target = mod
        if name and mod == root.name and name in layers:  # "from heatfields import geometry"
            target = f"{mod}.{name}"
        b = _package(target)
        if a == b:
            continue
        where = f"{path.relative_to(root.parent)}:{line}: {src} imports {target}" + (
            f".{name}" if name and target == mod else "")
        ra, rb = layers.get(a), layers.get(b)
        if ra is None or rb is None:
            out.append(f"{where}  (package not in the layer table)")
        elif b in base:
            continue
        elif a == "viz":
            out.append(f"{where}  (viz imports the base layer only)")
        elif rb >= ra:
            out.append(f"{where}  ({'upward' if rb > ra else 'sideways'}: {a} [{ra}] -> {b} [{rb}])")
        elif any(s.startswith("_") for s in target.split(".")[2:]) or (
                name is not None and name.startswith("_") and not name.startswith("__")):
            out.append(f"{where}  (private name of another package)")
    return out


def _doc_layers() -> dict[str, int]:
    """The layer table of ``docs/developing.md`` (section "Layers"): rows ``| rank | `pkg`, ... |``."""
    text = (ROOT / "docs" / "developing.md").read_text()
    m = re.search(r"^## Layers\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m, "docs/developing.md has no '## Layers' section"
    table = {}
    for row in re.finditer(r"^\|\s*(\d+)\s*\|([^|\n]*)\|", m.group(1), re.M):
        for name in re.findall(r"`([^`]+)`", row.group(2)):
            assert name not in table, f"{name} appears twice in the docs layer table"
            table[name] = int(row.group(1))
    return table


def test_docs_table_is_the_tested_table():
    assert _doc_layers() == LAYERS


def test_every_package_is_in_the_layer_table():
    found = {_package(_modname(p, SRC)) for p in SRC.rglob("*.py")}
    missing = sorted(found - set(LAYERS))
    assert not missing, f"packages/modules without a layer: {missing} (add them to docs/developing.md and here)"


def test_imports_follow_the_layer_order():
    v = violations(SRC)
    assert not v, f"{len(v)} layer violations:\n" + "\n".join(v)


def test_viz_imports_no_numerics_library():
    bad = []
    for path in sorted((SRC / "viz").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module] if isinstance(node, ast.ImportFrom) and not node.level and node.module else [])
            bad += [f"{path.name}:{node.lineno}: {n}" for n in names if n.split(".")[0] in VIZ_FORBIDDEN_THIRD_PARTY]
    assert not bad, bad


# ------------------------------------------------------------- the checker itself, on a toy tree
def _toy(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "heatfields"
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for d in [root, *[p for p in root.rglob("*") if p.is_dir()]]:
        (d / "__init__.py").touch()
    return root


TOY = {"geometry": 2, "operators": 3, "diffusion": 4, "wos": 4, "viz": 7, "errors": 0, "(root)": 10}


@pytest.mark.parametrize(("files", "expected"), [
    ({"operators/a.py": "from ..geometry import mesh\n"}, None),  # downward: fine
    ({"operators/a.py": "from ..errors import InputError\n"}, None),  # base: fine
    ({"geometry/a.py": "def f():\n    from ..operators.lap import L\n"}, "upward"),  # function-level
    ({"geometry/a.py": "import heatfields.diffusion.heat\n"}, "upward"),  # absolute
    ({"diffusion/a.py": "from heatfields.wos import Scene\n"}, "sideways"),
    ({"diffusion/a.py": "from ..geometry._impl import x\n"}, "private"),
    ({"diffusion/a.py": "from ..geometry.mesh import _helper\n"}, "private"),
    ({"viz/a.py": "from ..geometry import mesh\n"}, "viz imports the base layer only"),
    ({"viz/a.py": "from .. import geometry\n"}, "viz imports the base layer only"),
    ({"newpkg/a.py": "from ..geometry import mesh\n"}, "not in the layer table"),
    ({"geometry/a.py": "from . import _private_sibling\n"}, None),  # own package: fine
])
def test_checker_flags_each_kind_of_violation(tmp_path, files, expected):
    v = violations(_toy(tmp_path, files), TOY)
    if expected is None:
        assert v == []
    else:
        assert len(v) == 1 and expected in v[0], v
