"""Fuzz test of the geometry loaders (issue 13): random truncations, byte flips, header edits
and junk of valid PLY (ascii / binary), PCD (ascii / binary), OBJ, OFF, XYZ and NPY files.
Every outcome must be a valid cloud / mesh or a :class:`~heatfields.errors.HeatfieldsError`:
never another exception type, never a hang (each load runs under a 5 s alarm). Seeded."""

from __future__ import annotations

import re
import signal
import warnings

import numpy as np
import pytest

from _shapes import fibonacci_sphere
from heatfields.errors import HeatfieldsError
from heatfields.geometry import Mesh, PointCloud, load, save

N_CASES_PER_FILE = 60  # x 8 files = 480 loads


class _Hang(Exception):
    pass


def _alarm(signum, frame):
    raise _Hang()


def _mutate(raw: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    kind = rng.choice(["truncate", "flip", "header-number", "junk-line", "duplicate", "zero-run"])
    b = bytearray(raw)
    if kind == "truncate":
        return kind, bytes(b[: int(rng.integers(0, len(b)))])
    if kind == "flip":
        for _ in range(int(rng.integers(1, 8))):
            i = int(rng.integers(0, len(b)))
            b[i] = int(rng.integers(0, 256))
        return kind, bytes(b)
    if kind == "header-number":
        head = raw[:400]
        nums = list(re.finditer(rb"\d+", head))
        if nums:
            m = nums[int(rng.integers(0, len(nums)))]
            new = str(rng.choice([0, 1, 2, -1, 17, 59, 61, 120, 10**6, 10**12, 2**63])).encode()
            return kind, raw[: m.start()] + new + raw[m.end() :]
        return kind, raw
    if kind == "junk-line":
        i = int(rng.integers(0, len(b)))
        return kind, raw[:i] + rng.choice([b"\nnan nan\n", b"\n1e999 0 0\n", b"\n\x00\xff\n", b"\nend_header\n",
                                           b"\nf 1 2\n", b"\nDATA ascii\n", b"\n-1 -1 -1\n"]) + raw[i:]
    if kind == "duplicate":
        return kind, raw + raw[len(raw) // 2 :]
    i = int(rng.integers(0, len(b)))
    n = int(rng.integers(1, 64))
    b[i : i + n] = bytes(min(n, len(b) - i))
    return kind, bytes(b)


@pytest.fixture(scope="module")
def originals(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    P = fibonacci_sphere(60)
    cols = (np.abs(P) * 255).astype(np.uint8)
    from heatfields.geometry.io import GeometryData

    files = {}
    save(d / "a.ply", GeometryData(P, colors=cols), binary=False)
    save(d / "b.ply", GeometryData(P, normals=P, colors=cols))
    save(d / "a.pcd", GeometryData(P, colors=cols), binary=False)
    save(d / "b.pcd", GeometryData(P, normals=P))
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=1)
    save(d / "m.obj", Mesh(np.asarray(m.vertices), np.asarray(m.faces)))
    m.export(d / "m.off")
    save(d / "p.xyz", GeometryData(P, normals=P))
    np.save(d / "p.npy", P)
    for p in sorted(d.iterdir()):
        files[p.suffix + ("-" + p.stem if p.suffix in (".ply", ".pcd") else "")] = p
    return files


def test_loader_fuzz(originals, tmp_path):
    rng = np.random.default_rng(20261217)
    outcomes = {"loaded": 0, "refused": 0}
    old = signal.signal(signal.SIGALRM, _alarm)
    try:
        for label, path in originals.items():
            raw = path.read_bytes()
            # the original loads
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                assert isinstance(load(path, units="m"), (PointCloud, Mesh))
            for i in range(N_CASES_PER_FILE):
                kind, data = _mutate(raw, rng)
                f = tmp_path / f"case{i}{path.suffix}"
                f.write_bytes(data)
                signal.alarm(5)
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        out = load(f, units="m", as_cloud=bool(i % 2))
                    assert isinstance(out, (PointCloud, Mesh))
                    pts = np.asarray(out.points if isinstance(out, PointCloud) else out.vertices)
                    assert pts.ndim == 2 and pts.shape[1] == 3 and np.all(np.isfinite(pts))
                    outcomes["loaded"] += 1
                except HeatfieldsError as exc:
                    assert str(exc), f"{label} {kind}: empty message"
                    outcomes["refused"] += 1
                except _Hang:
                    pytest.fail(f"{label} case {i} ({kind}) hung")
                except Exception as exc:  # noqa: BLE001  -- the point of the test
                    pytest.fail(f"{label} case {i} ({kind}) raised {type(exc).__name__}: {exc}")
                finally:
                    signal.alarm(0)
    finally:
        signal.signal(signal.SIGALRM, old)
    assert outcomes["loaded"] + outcomes["refused"] == N_CASES_PER_FILE * len(originals)
    # the mutations really break files (most are refused) and leave some intact enough to load
    assert outcomes["refused"] > 0.3 * N_CASES_PER_FILE * len(originals)
    assert outcomes["loaded"] > 0
