"""Scans with stray fragments (issue 9 part 4): the field commands keep the piece holding the
keypoints (the largest for automatic keypoints) by default, report what they dropped, map
keypoint rows of the file through dropped rows, and refuse on request."""

from __future__ import annotations

import json

import numpy as np
import pytest

from heatfields.cli import main
from heatfields.errors import GeometryError
from heatfields.fields import OrientationField
from heatfields.geometry import shapes
from heatfields.geometry.io import save
from heatfields.geometry.pointcloud import PointCloud


def banana_with_fragments(n: int = 900, rng: int = 0):
    """A banana plus two small clusters well away from it (sensor speckle), fragments first in
    the file so that every banana row index is shifted."""
    g = np.random.default_rng(rng)
    B = shapes.banana(n).points
    far = B.max(axis=0) + 0.05
    f1 = far + g.normal(scale=0.002, size=(60, 3))
    f2 = far + [0.0, 0.08, 0.0] + g.normal(scale=0.002, size=(40, 3))
    return np.vstack([f1, f2, B]), 100


def test_field_keeps_the_largest_piece_by_default(tmp_path, capsys):
    P, off = banana_with_fragments()
    f = tmp_path / "frag.ply"
    save(f, P)
    out = tmp_path / "o"
    assert main(["field", "--cloud", str(f), "--out", str(out)]) == 0
    out = out / "frag"
    err = capsys.readouterr().err
    assert "dropped 2 disconnected piece(s) of 100 points (sizes [60, 40])" in err
    s = json.loads((out / "summary.json").read_text())
    fr = s["field"]["fragments"]
    assert fr == {"policy": "keep", "kept_points": 900, "dropped_pieces": 2, "dropped_points": 100,
                  "dropped_sizes": [60, 40]}
    z = np.load(out / "field.npz")
    np.testing.assert_array_equal(z["kept_index"], np.arange(off, off + 900))  # rows of the file
    np.testing.assert_allclose(z["points"], P[z["kept_index"]])


def test_refuse_fragments_exits_2_naming_the_pieces(tmp_path, capsys):
    P, _ = banana_with_fragments()
    f = tmp_path / "frag.ply"
    save(f, P)
    for flag in (["--fragments", "refuse"], ["--refuse-fragments"]):
        assert main(["field", "--cloud", str(f), "--out", str(tmp_path / "o"), *flag]) == 2
        err = capsys.readouterr().err
        assert "--fragments refuse: the cloud has 3 disconnected pieces (sizes [60, 40, 900])" in err


def test_user_keypoints_are_rows_of_the_file(tmp_path, capsys):
    """Keypoints 'i,j' index the file: here after 100 fragment rows and 3 non-finite rows (dropped
    on loading); the field's keypoints are at exactly those file rows."""
    P, off = banana_with_fragments()
    P = np.vstack([np.full((3, 3), np.nan), P])
    off += 3
    f = tmp_path / "frag_nan.npy"
    np.save(f, P)
    out = tmp_path / "o"
    i, j = off + 5, off + 700
    assert main(["field", "--cloud", str(f), "--keypoints", f"{i},{j}", "--beta", "50", "--out", str(out)]) == 0
    z = np.load(out / "frag_nan" / "field.npz")
    np.testing.assert_array_equal(np.sort(z["keypoint_rows"]), [i, j])
    np.testing.assert_allclose(z["points"][z["keypoint_indices"]], P[z["keypoint_rows"]])
    # a dropped row and a row past the end are named
    assert main(["field", "--cloud", str(f), "--keypoints", f"1,{j}", "--out", str(out), "--overwrite"]) == 2
    assert "row 1 of the file was dropped" in capsys.readouterr().err
    assert main(["field", "--cloud", str(f), "--keypoints", f"{i},{len(P) + 4}", "--out", str(out), "--overwrite"]) == 2
    assert "is not a point" in capsys.readouterr().err


def test_library_keypoint_piece_reports_dropped_sizes():
    P, off = banana_with_fragments()
    cloud = PointCloud(P)
    with pytest.raises(GeometryError, match="disconnected pieces"):
        OrientationField(cloud, keypoints="auto")
    f = OrientationField(cloud, keypoints="auto", disconnected="keypoint_piece")
    assert f.dropped_sizes == [60, 40] and f.n_points == 900
    np.testing.assert_array_equal(f.kept_index, np.arange(off, off + 900))
    # keypoints on a fragment keep that fragment instead
    g = OrientationField(cloud, keypoints=(0, 10), disconnected="keypoint_piece", beta=10)
    assert g.n_points == 60 and g.dropped_sizes == [900, 40]
