"""Inputs, scale and degenerate results (issue 13): the file-row map through non-finite rows
and voxel cells, keypoints by row and by position, units, the cost estimate and --voxel hint,
unreachable geodesic pieces, closed surfaces under boundary keypoints, parameter ranges."""

from __future__ import annotations

import io
import time
import warnings

import json

import numpy as np
import pytest

import heatfields as hf
import heatfields.fields  # noqa: F401  (hf.fields below)
from _shapes import fibonacci_sphere
from heatfields.cli import main
from heatfields.errors import DegenerateResultWarning, GeometryError, HeatfieldsWarning, InputError, UnitsWarning
from heatfields.geometry import PointCloud, load, save
from heatfields.geometry.voxel import voxel_downsample


def _ellipsoid(n, seed=0, axes=(0.05, 0.05, 0.12)):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(n, 3))
    P /= np.linalg.norm(P, axis=1)[:, None]
    return P * np.asarray(axes)


def _quiet_load(*a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeatfieldsWarning)
        return load(*a, **k)


# ------------------------------------------------------------------ the file-row map
def test_file_rows_through_nan_drops(tmp_path):
    P = _ellipsoid(500)
    bad = [0, 17, 18, 250, 499]
    Q = P.copy()
    Q[bad, 1] = np.nan
    Q[250, 2] = np.inf
    np.save(tmp_path / "c.npy", Q)
    with pytest.warns(HeatfieldsWarning, match=r"dropped 5 of 500 points .*file rows \[0, 17, 18, 250, 499\]"):
        c = load(tmp_path / "c.npy")
    keep = np.setdiff1d(np.arange(500), bad)
    np.testing.assert_array_equal(c.file_rows, keep)
    np.testing.assert_array_equal(c.points, P[keep])  # point i is file row file_rows[i]
    rows = np.array([1, 19, 498])
    np.testing.assert_array_equal(c.points[c.rows_to_indices(rows)], P[rows])
    for r in bad:
        with pytest.raises(InputError, match=f"row {r} of the file was dropped"):
            c.rows_to_indices([r])


def test_file_rows_through_voxel_cells(tmp_path):
    P = _ellipsoid(20000, seed=1)
    Q = P.copy()
    Q[5] = np.nan
    np.save(tmp_path / "c.npy", Q)
    s = 0.01
    c = _quiet_load(tmp_path / "c.npy", voxel=s)
    finite_rows = np.delete(np.arange(len(P)), 5)
    vr = voxel_downsample(P[finite_rows], s)
    assert c.n_points == vr.n_points < len(P) // 5
    assert 5 not in set(c.file_rows.tolist())
    # each output point is its cell's centroid (closed form: the mean of the members) ...
    for i in (0, c.n_points // 2, c.n_points - 1):
        members = finite_rows[vr.members(i)]
        np.testing.assert_allclose(vr.points[i], P[members].mean(axis=0), atol=1e-15)
        # ... and its provenance row is the member nearest the centroid, in the same cell
        d = np.linalg.norm(P[members] - vr.points[i], axis=1)
        assert finite_rows[vr.rows[i]] == members[np.argmin(d)]
    np.testing.assert_array_equal(np.sort(c.file_rows), np.sort(finite_rows[vr.rows]))
    assert int(vr.counts.sum()) == len(P) - 1
    # a row merged into another row's cell is refused by name; a representative row resolves
    non_rep = np.setdiff1d(finite_rows, c.file_rows)[0]
    with pytest.raises(InputError, match=f"row {non_rep} of the file was dropped.*voxel cell"):
        c.rows_to_indices([non_rep])
    r = int(c.file_rows[10])
    assert np.linalg.norm(c.points[c.rows_to_indices([r])[0]] - P[r]) <= np.sqrt(3) * s


def test_cli_keypoint_rows_and_positions_refer_to_the_file(tmp_path, capsys):
    P = _ellipsoid(3000, seed=2)
    Q = np.vstack([np.full((4, 3), np.nan), P])  # rows 0..3 dropped: file row r is P[r - 4]
    f = tmp_path / "c.npy"
    np.save(f, Q)
    top, bottom = int(np.argmax(P[:, 2])) + 4, int(np.argmin(P[:, 2])) + 4
    out = tmp_path / "rows"
    assert main(["field", "--cloud", str(f), "--keypoints", f"{top},{bottom}", "--beta", "50", "--out", str(out)]) == 0
    z = np.load(out / "c" / "field.npz")  # the run folder OUT/<file stem>
    np.testing.assert_array_equal(np.sort(z["keypoint_rows"]), np.sort([top, bottom]))
    np.testing.assert_allclose(z["points"][z["keypoint_indices"]], Q[z["keypoint_rows"]])
    # by position: the nearest file rows (brute force), with the distance printed
    a, b = np.array([0.0, 0.01, 0.125]), np.array([0.0, -0.01, -0.125])
    capsys.readouterr()
    out2 = tmp_path / "pos"
    assert main(["field", "--cloud", str(f), "--keypoints", "0,0.01,0.125;0,-0.01,-0.125", "--beta", "50",
                 "--out", str(out2)]) == 0
    err = capsys.readouterr().err
    want = [int(np.argmin(np.linalg.norm(P - x, axis=1))) + 4 for x in (a, b)]
    assert f"-> file row {want[0]} at" in err and f"-> file row {want[1]} at" in err
    z2 = np.load(out2 / "c" / "field.npz")
    np.testing.assert_array_equal(np.sort(z2["keypoint_rows"]), np.sort(want))
    # a dropped row is named, an overflowing one is a clean usage error
    bad = str(tmp_path / "bad")  # a fresh --out: an existing run folder is refused before the keypoints are read
    assert main(["field", "--cloud", str(f), "--keypoints", f"2,{bottom}", "--out", bad]) == 2
    assert "row 2 of the file was dropped" in capsys.readouterr().err
    assert main(["field", "--cloud", str(f), "--keypoints", "0,99999999999999999999999", "--out", bad]) == 2
    assert "out of range" in capsys.readouterr().err


# ------------------------------------------------------------------ header counts
@pytest.mark.parametrize("ext,binary", [("ply", False), ("ply", True), ("pcd", False), ("pcd", True)])
def test_header_count_mismatch_names_both_counts(tmp_path, ext, binary):
    rng = np.random.default_rng(3)
    for n_true in (40, 173):
        P = rng.normal(size=(n_true, 3))
        f = tmp_path / f"c.{ext}"
        save(f, P, binary=binary)
        raw = f.read_bytes()
        key = b"element vertex " if ext == "ply" else b"POINTS "
        for n_said in (n_true // 2, n_true + 7):
            bad = raw.replace(key + str(n_true).encode(), key + str(n_said).encode())
            if ext == "pcd":
                bad = bad.replace(f"WIDTH {n_true}".encode(), f"WIDTH {n_said}".encode())
            f.write_bytes(bad)
            with pytest.raises(hf.errors.FileFormatError) as exc:
                load(f)
            msg = str(exc.value)
            assert str(n_said) in msg and str(n_true) in msg and str(f) in msg, msg


def test_off_header_counts(tmp_path):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=1)
    m.export(tmp_path / "m.off")
    text = (tmp_path / "m.off").read_text()
    assert load(tmp_path / "m.off").n_vertices == len(m.vertices)
    (tmp_path / "bad.off").write_text(text.replace(f"{len(m.vertices)} {len(m.faces)}", f"{len(m.vertices)} 10", 1))
    with pytest.raises(hf.errors.FileFormatError, match=f"says {len(m.vertices)} vertices and 10 faces but the file "
                       f"holds {len(m.vertices)} vertex lines and {len(m.faces)} face lines"):
        load(tmp_path / "bad.off")


# ------------------------------------------------------------------ units
def test_units_auto_detection_and_scaling(tmp_path):
    P = _ellipsoid(400)
    D = float(np.linalg.norm(P.max(0) - P.min(0)))
    np.save(tmp_path / "mm.npy", P * 1000.0)  # ~270 mm across
    with pytest.warns(UnitsWarning, match=r"looks like a millimetre scan.*units='mm'.*--units mm"):
        load(tmp_path / "mm.npy")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = load(tmp_path / "mm.npy", units="mm")  # scaled, silent
        load(tmp_path / "mm.npy", units="m")  # kept, silent
    np.testing.assert_allclose(c.points, P * 1000.0 * 1e-3, rtol=1e-15)
    # the threshold: a 19 m object passes, a 21 m one warns
    for diag, warns in ((19.0, False), (21.0, True)):
        np.save(tmp_path / "s.npy", P * (diag / D))
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            load(tmp_path / "s.npy")
        assert any(issubclass(w.category, UnitsWarning) for w in rec) == warns


# ------------------------------------------------------------------ estimate and --voxel hint
def test_cost_model_invariants():
    """The cost model's shape (its constants were calibrated by timing on the development
    machine, see estimate_cost; no timing is asserted here): linear in N, monotone, and the
    eigenpairs clamped to N - 2 as the commands clamp them."""
    from heatfields.commands._inputs import estimate_cost

    f1, f2 = (estimate_cost("field", n) for n in (50_000, 100_000))
    assert f2["bytes"] == pytest.approx(2 * f1["bytes"]) and f2["seconds"] == pytest.approx(2 * f1["seconds"])
    # the spectral model: linear in N for a fixed number of eigenpairs, eigenpairs clamped to N - 2
    a, b = (estimate_cost("cover", n, n_eigs=200) for n in (10_000, 20_000))
    assert b["bytes"] == pytest.approx(2 * a["bytes"])
    assert estimate_cost("cover", 100, n_eigs=10**5)["model"].startswith("98 eigenpairs")


def test_preflight_hint_gives_a_voxel_reaching_the_target(tmp_path):
    from heatfields.commands._inputs import TARGET_POINTS, preflight

    rng = np.random.default_rng(5)
    P = np.c_[rng.uniform(0, 0.3, (300_000, 2)), 1e-4 * rng.normal(size=300_000)]  # dense 30 cm plate
    buf = io.StringIO()
    info = preflight(P, "field", label="plate", out=buf)
    text = buf.getvalue()
    assert "estimate: plate has 300000 points" in text and "hint: plate is far denser" in text
    assert f"--voxel {info['suggested_voxel_m']:g} gives" in text
    n_after = voxel_downsample(P, info["suggested_voxel_m"]).n_points
    assert n_after == info["suggested_points"]
    assert 0.6 * TARGET_POINTS <= n_after <= 1.5 * TARGET_POINTS
    quiet = io.StringIO()
    preflight(P[:20_000], "field", label="small", out=quiet)
    assert quiet.getvalue() == ""  # nothing to say about a small cloud


def test_preflight_refuses_a_job_larger_than_the_available_memory(monkeypatch):
    from heatfields.commands import _inputs

    rng = np.random.default_rng(6)
    P = np.c_[rng.uniform(0, 0.3, (250_000, 2)), 1e-4 * rng.normal(size=250_000)]
    est = _inputs.estimate_cost("field", 250_000)["bytes"]
    monkeypatch.setattr(_inputs, "available_memory", lambda: int(est / 2))  # half of what the job needs
    with pytest.raises(InputError, match=r"is available; down-sample with --voxel [0-9.e-]+ \(the hint above\)"):
        _inputs.preflight(P, "field", label="plate", out=io.StringIO())
    monkeypatch.setattr(_inputs, "available_memory", lambda: int(4 * est))  # enough: only the estimate
    info = _inputs.preflight(P, "field", label="plate", out=io.StringIO())
    assert info["estimate"]["bytes"] == est


# ------------------------------------------------------------------ degenerate results
def test_geodesic_is_inf_on_the_unreachable_piece():
    A = fibonacci_sphere(1500)
    B = 0.5 * fibonacci_sphere(400) + [5.0, 0.0, 0.0]
    c = PointCloud(np.vstack([A, B]))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        d = hf.geodesic_distance(c, [0])
    msgs = [str(w.message) for w in rec if issubclass(w.category, DegenerateResultWarning)]
    assert any("400 of 1900 points (21.1%) are unreachable" in m for m in msgs), msgs
    assert np.all(np.isinf(d[1500:])) and np.all(np.isfinite(d[:1500]))
    great = np.arccos(np.clip(A @ A[0], -1, 1))  # unit sphere: the great-circle distance
    far = great > 0.1
    assert np.mean(np.abs(d[:1500][far] - great[far]) / great[far]) < 0.03
    # a source on each piece: both finite, zero at the sources, no warning
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        d2 = hf.geodesic_distance(c, [0, 1500])
    assert not [w for w in rec if issubclass(w.category, DegenerateResultWarning)]
    assert np.all(np.isfinite(d2)) and abs(d2[0]) < 1e-9 and abs(d2[1500]) < 1e-9
    np.testing.assert_allclose(d2[:1500], d[:1500], atol=1e-9)  # pieces are independent


def test_boundary_keypoints_on_closed_and_open_surfaces():
    rng = np.random.default_rng(6)
    S = rng.normal(size=(2000, 3))
    S /= np.linalg.norm(S, axis=1)[:, None]
    with pytest.raises(GeometryError, match="looks like a closed surface"):
        hf.fields.boundary_keypoints(PointCloud(S))
    H = rng.normal(size=(4000, 3))
    H /= np.linalg.norm(H, axis=1)[:, None]
    H = H[H[:, 2] > 0]
    hemi = PointCloud(H)
    b = hf.fields.boundary_keypoints(hemi)
    z = hemi.points[b, 2]
    # only points near the rim: most within 3 spacings; none beyond the wide test's band (0.7 of its
    # 48-neighbour radius, about 5.5 h on this sampling)
    assert np.percentile(z, 90) < 3 * hemi.h and z.max() < 6 * hemi.h
    ang = np.sort(np.arctan2(hemi.points[b, 1], hemi.points[b, 0]))
    assert np.max(np.diff(np.r_[ang, ang[0] + 2 * np.pi])) < 0.2  # ... all around the rim
    assert 0.5 * 2 * np.pi / hemi.h < b.size < 3 * 2 * np.pi / hemi.h


def test_singular_field_warns_and_the_command_fails(tmp_path, capsys):
    np.save(tmp_path / "e.npy", _ellipsoid(1500))
    rc = main(["field", "--cloud", str(tmp_path / "e.npy"), "--beta", "1e-300", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 1  # TaskFailedError: the task ran, its result is unusable (bad usage is 2)
    assert "are singular" in err and "singular at" in err and "try --beta 10 to 1000" in err
    assert (tmp_path / "o" / "e" / "summary.json").exists()  # written first, for inspection
    m = json.loads((tmp_path / "o" / "e" / "run.json").read_text())
    assert m["exit_code"] == 1 and "singular" in m["reason"]


def test_surface_cover_spacing_is_checked_against_the_cloud(tmp_path, capsys):
    H = fibonacci_sphere(3000)
    np.save(tmp_path / "h.npy", H[H[:, 2] > 0.2])
    rc = main(["surface-cover", "--cloud", str(tmp_path / "h.npy"), "--spacing", "1e-9", "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "--spacing 1e-09 m is outside" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused before any computation


def test_voxel_larger_than_the_object_is_a_usage_error(tmp_path, capsys):
    np.save(tmp_path / "e.npy", _ellipsoid(800))
    assert main(["field", "--cloud", str(tmp_path / "e.npy"), "--voxel", "10", "--out", str(tmp_path / "o")]) == 2
    assert "--voxel 10 m leaves 1 point(s) of e.npy" in capsys.readouterr().err
    assert main(["field", "--cloud", str(tmp_path / "e.npy"), "--voxel", "-1", "--out", str(tmp_path / "o")]) == 2
    assert "--voxel must be finite and > 0" in capsys.readouterr().err


def test_imitate_refuses_out_of_wall_shifts_and_absurd_demos(tmp_path, capsys):
    assert main(["imitate", "maze", "--shift", "5", "5", "--out", str(tmp_path / "o")]) == 2
    assert "valid offsets: DY1 in [-0.37, 0.57], DY2 in [-0.57, 0.37] m" in capsys.readouterr().err
    assert main(["imitate", "maze", "--demos", "10000", "--out", str(tmp_path / "o")]) == 2
    assert "--demos: expected an integer in [1, 200], got 10000" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cover_clamps_eigs_out_loud(tmp_path, capsys):
    P = fibonacci_sphere(120)
    np.save(tmp_path / "s.npy", P)
    np.save(tmp_path / "t.npy", (P[:, 2] > 0.5).astype(float))
    out = tmp_path / "o"
    main(["cover", "--cloud", str(tmp_path / "s.npy"), "--target", str(tmp_path / "t.npy"), "--eigs", "100000",
          "--steps", "20", "--stall-window", "10", "--out", str(out)])
    err = capsys.readouterr().err
    assert "--eigs 100000 clamped to 118" in err
    import json

    s = json.loads((out / "s" / "summary.json").read_text())
    assert s["n_eigs"] == 118 and s["n_eigs_asked"] == 100000
    assert any("clamped to 118" in w for w in s["warnings"])


@pytest.mark.parametrize("command", ["field", "surface-cover", "cover"])
def test_fifo_and_folder_clouds_are_refused_without_opening(tmp_path, capsys, command):
    import os

    fifo = tmp_path / "pipe.ply"
    os.mkfifo(fifo)  # opening it for reading would block forever
    (tmp_path / "dir.ply").mkdir()
    for path, what in ((fifo, "is a FIFO (named pipe)"), (tmp_path / "dir.ply", "is a folder")):
        assert main([command, "--cloud", str(path), "--out", str(tmp_path / "o")]) == 2
        assert what in capsys.readouterr().err
