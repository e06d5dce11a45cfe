"""A table-driven corpus of bad and degenerate inputs to the public API (issue 13): every case
names the exception or warning class it must raise AND a fragment of its message, so a case
fails when the error is right but unhelpful, or helpful but of the wrong class.

Files are built once per module in a temporary folder (valid files edited into bad ones).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

import heatfields as hf
import heatfields._validation  # noqa: F401  (the submodules named as hf.<module> below)
import heatfields.fields  # noqa: F401
import heatfields.geometry.io  # noqa: F401
import heatfields.geometry.voxel  # noqa: F401
import heatfields.imitation  # noqa: F401
from _shapes import fibonacci_sphere
from heatfields.errors import (
    ClampedParameterWarning,
    DegenerateResultWarning,
    FileFormatError,
    GeometryError,
    HeatfieldsWarning,
    InputError,
    TaskFailedError,
    UnitsWarning,
)
from heatfields.geometry import PointCloud, load, save


def _ellipsoid(n=1200, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(n, 3))
    P /= np.linalg.norm(P, axis=1)[:, None]
    return P * [0.05, 0.05, 0.12]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("corpus")
    P = fibonacci_sphere(300)
    f: dict[str, Any] = {"dir": d, "P": P}

    def put(name, data: bytes):
        p = d / name
        p.write_bytes(data)
        f[name] = p
        return p

    save(d / "ok_ascii.ply", P, binary=False)
    save(d / "ok_bin.ply", P)
    save(d / "ok_ascii.pcd", P, binary=False)
    save(d / "ok_bin.pcd", P)
    a = (d / "ok_ascii.ply").read_bytes()
    b = (d / "ok_bin.ply").read_bytes()
    pa = (d / "ok_ascii.pcd").read_bytes()
    pb = (d / "ok_bin.pcd").read_bytes()
    put("ply_a_less.ply", a.replace(b"vertex 300", b"vertex 100"))
    put("ply_a_more.ply", a.replace(b"vertex 300", b"vertex 400"))
    put("ply_b_less.ply", b.replace(b"vertex 300", b"vertex 100"))
    put("ply_b_trunc.ply", b[: len(b) - 100])
    put("pcd_a_less.pcd", pa.replace(b"POINTS 300", b"POINTS 100").replace(b"WIDTH 300", b"WIDTH 100"))
    put("pcd_b_less.pcd", pb.replace(b"POINTS 300", b"POINTS 100").replace(b"WIDTH 300", b"WIDTH 100"))
    put("pcd_self.pcd", pa.replace(b"WIDTH 300", b"WIDTH 299"))
    put("pcd_b_trunc.pcd", pb[: len(pb) - 50])
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=2)
    m.export(d / "ok.off")
    off = (d / "ok.off").read_text()
    nv, nf = len(m.vertices), len(m.faces)
    put("off_count.off", off.replace(f"{nv} {nf}", f"{nv - 50} {nf}", 1).encode())
    put("off_trunc.off", "\n".join(off.splitlines()[:-10]).encode())
    put("obj_trunc.obj", b"v 0 0 0\nv 1 0 0\nf 1 2 3\n")
    put("ragged.xyz", b"0 0 0\n1 0 0\n0 1\n")
    np.save(d / "wrong_shape.npy", np.zeros((10, 4)))
    f["wrong_shape.npy"] = d / "wrong_shape.npy"
    np.save(d / "ok.npy", P)
    put("trunc.npy", (d / "ok.npy").read_bytes()[:200])
    np.save(d / "mm.npy", P * 100.0)  # 2 m sphere in "mm" -> 346 m diagonal
    Q = P.copy()
    Q[[3, 7]] = np.nan
    np.save(d / "nan.npy", Q)
    np.save(d / "allnan.npy", np.full((20, 3), np.nan))
    save(d / "mesh.ply", hf.geometry.Mesh(np.asarray(m.vertices), np.asarray(m.faces)))
    (d / "folder.ply").mkdir()
    os.mkfifo(d / "fifo.ply")
    f.update({k: d / k for k in ("ok_ascii.ply", "ok_bin.ply", "ok.npy", "mm.npy", "nan.npy", "allnan.npy",
                                  "mesh.ply", "folder.ply", "fifo.ply", "ok.off")})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeatfieldsWarning)
        f["nan_cloud"] = load(d / "nan.npy")
    f["ellipsoid"] = PointCloud(_ellipsoid())
    f["sphere"] = PointCloud(fibonacci_sphere(1000))
    A = fibonacci_sphere(800)
    f["two_pieces"] = PointCloud(np.vstack([A, 0.5 * A[:300] + [4.0, 0, 0]]))
    return f


@dataclass
class Case:
    id: str
    run: Any  # f(files) -> anything
    expect: type  # an exception or a warning class
    fragment: str


def _field(cloud, **kw):
    from heatfields.fields import OrientationField

    return OrientationField(cloud, **kw)


def _fh(files):
    with open(files["ok.npy"], "rb") as fh:
        return load(fh)


def _inputs():
    from heatfields.commands import _inputs

    return _inputs


def _singular_field_fails(files):
    from heatfields.commands._fieldio import check_field_usable

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateResultWarning)
        f = _field(files["ellipsoid"], keypoints="auto", beta=1e-300)
    check_field_usable(f)


CASES = [
    # ---- load(): what is not a file name
    Case("load-None", lambda f: load(None), InputError, "got NoneType"),
    Case("load-int", lambda f: load(123), InputError, "got int"),
    Case("load-bytes", lambda f: load(b"ply\nformat ascii 1.0\n"), InputError, "got bytes"),
    Case("load-bytearray", lambda f: load(bytearray(b"x")), InputError, "got bytearray"),
    Case("load-file-object", _fh, InputError, "open file object"),
    Case("load-empty-string", lambda f: load(""), InputError, "empty string"),
    Case("load-list", lambda f: load(["a.ply"]), InputError, "got list"),
    Case("load_data-None", lambda f: hf.geometry.io.load_data(None), InputError, "file name"),
    # ---- load(): what is not a regular file (refused by stat, never opened)
    Case("load-directory", lambda f: load(f["folder.ply"]), FileFormatError, "is a directory"),
    Case("load-fifo", lambda f: load(f["fifo.ply"]), FileFormatError, "FIFO"),
    Case("load-device", lambda f: load("/dev/null", format="ply"), FileFormatError, "character device"),
    Case("load-missing", lambda f: load(f["dir"] / "missing.ply"), FileFormatError, "no such file"),
    Case("load-under-file", lambda f: load(f["ok.npy"] / "x.ply"), FileFormatError, "no such file"),
    Case("load-extension", lambda f: load(f["dir"] / "x.abc"), FileFormatError, "unknown file extension"),
    Case("load-format", lambda f: load(f["ok.npy"], format="nope"), FileFormatError, "unknown format"),
    # ---- header counts that disagree with the data
    Case("ply-ascii-fewer", lambda f: load(f["ply_a_less.ply"]), FileFormatError,
         "header says 100 'vertex' rows but the data holds 300"),
    Case("ply-ascii-more", lambda f: load(f["ply_a_more.ply"]), FileFormatError, "holds only 300"),
    Case("ply-binary-fewer", lambda f: load(f["ply_b_less.ply"]), FileFormatError,
         "header says 100 'vertex' records but the data holds 300"),
    Case("ply-binary-truncated", lambda f: load(f["ply_b_trunc.ply"]), FileFormatError, "295 whole records"),
    Case("pcd-ascii-fewer", lambda f: load(f["pcd_a_less.pcd"]), FileFormatError,
         "POINTS 100 of 3 values but the data holds 300 points"),
    Case("pcd-binary-fewer", lambda f: load(f["pcd_b_less.pcd"]), FileFormatError,
         "POINTS 100 but the data holds 300 points"),
    Case("pcd-width-vs-points", lambda f: load(f["pcd_self.pcd"]), FileFormatError, "disagrees with itself"),
    Case("pcd-binary-truncated", lambda f: load(f["pcd_b_trunc.pcd"]), FileFormatError, "whole points"),
    Case("off-count", lambda f: load(f["off_count.off"]), FileFormatError, "OFF header says 112 vertices"),
    Case("off-truncated", lambda f: load(f["off_trunc.off"]), FileFormatError, "310 face lines"),
    Case("obj-missing-vertex", lambda f: load(f["obj_trunc.obj"]), FileFormatError, "face indices out of range"),
    Case("xyz-ragged", lambda f: load(f["ragged.xyz"]), FileFormatError, "different numbers of columns"),
    Case("npy-shape", lambda f: load(f["wrong_shape.npy"]), FileFormatError, "(N, 3)"),
    Case("npy-truncated", lambda f: load(f["trunc.npy"]), FileFormatError, "truncated"),
    # ---- units, voxel, non-finite rows
    Case("load-units-bad", lambda f: load(f["ok.npy"], units="cm"), InputError, "units must be 'm', 'mm' or 'auto'"),
    Case("load-mm-auto", lambda f: load(f["mm.npy"]), UnitsWarning, "looks like a millimetre scan"),
    Case("load-voxel-negative", lambda f: load(f["ok.npy"], voxel=-1.0), InputError, "voxel size"),
    Case("load-voxel-nan", lambda f: load(f["ok.npy"], voxel=float("nan")), InputError, "voxel size"),
    Case("load-voxel-tiny", lambda f: load(f["ok.npy"], voxel=1e-30), InputError, "too small"),
    Case("load-voxel-huge", lambda f: load(f["ok.npy"], voxel=10.0), GeometryError, "more than k=16 points"),
    Case("load-voxel-mesh", lambda f: load(f["mesh.ply"], voxel=0.1), InputError, "as_cloud=True"),
    Case("load-nan-rows", lambda f: load(f["nan.npy"]), HeatfieldsWarning, "dropped 2 of 300 points"),
    Case("load-all-nan", lambda f: load(f["allnan.npy"]), FileFormatError, "every point has non-finite"),
    # ---- file rows after dropped rows
    Case("rows-dropped", lambda f: f["nan_cloud"].rows_to_indices([3]), InputError, "row 3 of the file was dropped"),
    Case("rows-past-end", lambda f: f["nan_cloud"].rows_to_indices([10**6]), InputError, "is not a point"),
    Case("rows-negative", lambda f: f["nan_cloud"].rows_to_indices([-1]), InputError, "negative"),
    Case("rows-text", lambda f: f["nan_cloud"].rows_to_indices(["a"]), InputError, "integer file rows"),
    Case("rows-fraction", lambda f: f["nan_cloud"].rows_to_indices([1.5]), InputError, "integer file rows"),
    Case("rows-huge", lambda f: f["nan_cloud"].rows_to_indices([99999999999999999999999]), InputError,
         "integer file rows"),
    # ---- PointCloud
    Case("cloud-None", lambda f: PointCloud(None), InputError, "NoneType"),
    Case("cloud-collinear", lambda f: PointCloud(np.c_[np.arange(50.0), np.zeros(50), np.zeros(50)]), GeometryError,
         "collinear"),
    Case("cloud-duplicates", lambda f: PointCloud(np.vstack([f["P"], f["P"][:5]])), GeometryError, "coincide"),
    Case("cloud-too-few", lambda f: PointCloud(f["P"][:10]), GeometryError, "more than k=16 points"),
    # ---- orientation fields
    Case("field-dropped-row", lambda f: _field(f["nan_cloud"], keypoints=(3, 50)), InputError,
         "row 3 of the file was dropped"),
    Case("field-row-overflow", lambda f: _field(f["ellipsoid"], keypoints=(0, 99999999999999999999999)), InputError,
         "must be an index"),
    Case("field-row-range", lambda f: _field(f["ellipsoid"], keypoints=(0, 10**9)), InputError, "out of range"),
    Case("field-kp-string", lambda f: _field(f["ellipsoid"], keypoints="ends"), InputError, "'auto' or 'boundary'"),
    Case("field-kp-far", lambda f: _field(f["ellipsoid"], keypoints=([0, 0, 5.0], [0, 0, -0.12])), InputError,
         "from the nearest surface point"),
    Case("field-beta-negative", lambda f: _field(f["ellipsoid"], beta=-1.0), InputError, "beta"),
    Case("field-beta-nan", lambda f: _field(f["ellipsoid"], beta=float("nan")), InputError, "beta"),
    Case("field-beta-tiny", lambda f: _field(f["ellipsoid"], keypoints="auto", beta=1e-300), DegenerateResultWarning,
         "are singular"),
    Case("field-singular-fails", _singular_field_fails, TaskFailedError, "singular at"),
    Case("field-boundary-closed", lambda f: _field(f["sphere"], keypoints="boundary", beta=10.0), GeometryError,
         "looks like a closed surface"),
    Case("boundary-closed", lambda f: hf.fields.boundary_keypoints(f["sphere"]), GeometryError, "closed surface"),
    Case("field-round-auto", lambda f: _field(f["sphere"], keypoints="auto"), GeometryError, "not elongated"),
    # ---- geodesic distances
    Case("geodesic-two-pieces", lambda f: hf.geodesic_distance(f["two_pieces"], [0]), DegenerateResultWarning,
         "300 of 1100 points (27.3%) are unreachable"),
    Case("geodesic-source-range", lambda f: hf.geodesic_distance(f["sphere"], [10**9]), InputError, "out of range"),
    Case("geodesic-not-geometry", lambda f: hf.geodesic_distance("cloud", [0]), InputError, "takes a PointCloud"),
    Case("geodesic-beta", lambda f: hf.GeodesicSolver(f["sphere"], beta=0.0), InputError, "beta"),
    # ---- voxel grid
    Case("voxel-zero", lambda f: hf.geometry.voxel.voxel_downsample(f["P"], 0.0), InputError, "voxel size"),
    Case("voxel-inf", lambda f: hf.geometry.voxel.voxel_downsample(f["P"], float("inf")), InputError, "voxel size"),
    Case("voxel-nan-points", lambda f: hf.geometry.voxel.voxel_downsample(np.full((5, 3), np.nan), 0.1), InputError,
         "NaN"),
    # ---- saving
    Case("save-None-path", lambda f: save(None, f["P"]), InputError, "file name"),
    Case("save-not-geometry", lambda f: save(f["dir"] / "x.ply", "points"), InputError, "save() takes"),
    Case("save-read-only-format", lambda f: save(f["dir"] / "x.stl", f["P"]), FileFormatError, "can be read but not"),
    # ---- the shared command-line input helpers (heatfields.commands._inputs)
    Case("kp-overflow", lambda f: _inputs().parse_keypoints_spec("0,99999999999999999999999"), InputError,
         "out of range"),
    Case("kp-three", lambda f: _inputs().parse_keypoints_spec("1,2,3"), InputError, "'x,y,z;x,y,z'"),
    Case("kp-words", lambda f: _inputs().parse_keypoints_spec("a,b"), InputError, "not an integer"),
    Case("kp-short-position", lambda f: _inputs().parse_keypoints_spec("1,2,3;4,5"), InputError,
         "three finite numbers"),
    Case("kp-inf-position", lambda f: _inputs().parse_keypoints_spec("inf,0,0;0,0,0"), InputError,
         "three finite numbers"),
    Case("kp-three-positions", lambda f: _inputs().parse_keypoints_spec("1,2,3;4,5,6;7,8,9"), InputError,
         "two points"),
    Case("kp-same-point", lambda f: _inputs().resolve_cli_keypoints(("positions", np.array([[0, 0, 1.0], [0, 0, 1.0]])),
                                                                     f["sphere"]), InputError, "the same point"),
    Case("kp-far-position", lambda f: _inputs().resolve_cli_keypoints(("positions", np.array([[0, 0, 3.0],
                                                                                               [0, 0, -1.0]])),
                                                                       f["sphere"]), HeatfieldsWarning,
         "point spacings"),
    Case("maze-shift", lambda f: _inputs().check_maze_shift(hf.imitation.MazeLayout(), [5, 5]), InputError,
         "valid offsets: DY1 in [-0.37, 0.57]"),
    Case("maze-shift-count", lambda f: _inputs().check_maze_shift(hf.imitation.MazeLayout(), [0.1]), InputError,
         "needs 2 offsets"),
    Case("eigs-clamped", lambda f: _inputs().clamp_int(100000, "--eigs", maximum=2998, why="N - 2"),
         ClampedParameterWarning, "--eigs 100000 clamped to 2998"),
    Case("spacing-tiny", lambda f: _inputs().check_length(1e-9, "--spacing", minimum=0.01), InputError,
         "outside [0.01, inf]"),
    Case("check-int-inf", lambda f: hf._validation.check_int(float("inf"), "steps"), InputError, "must be an integer"),
]


def test_corpus_is_large_and_ids_unique():
    assert len(CASES) >= 60
    assert len({c.id for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case, files):
    if issubclass(case.expect, Warning):
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            case.run(files)
        msgs = [str(w.message) for w in rec if issubclass(w.category, case.expect)]
        assert any(case.fragment in m for m in msgs), msgs
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HeatfieldsWarning)  # only the raised error is under test here
            with pytest.raises(case.expect) as exc:
                case.run(files)
        assert case.fragment in str(exc.value), str(exc.value)
