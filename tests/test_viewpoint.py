"""Normals of single-view scans (issue 9 part 3): the sensor position carried by the file (PCD
VIEWPOINT, PLY camera element) or given by the user, else the automatic rule of
heatfields.geometry.viewpoint, which decides where visibility decides and warns where the side
of an open scan is a guess. Scans are virtual: a dense surface sampled through a z-buffer
from a pinhole camera, one point per pixel, as an RGB-D frame."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from heatfields.errors import FileFormatError, HeatfieldsWarning
from heatfields.geometry.io import load, load_data, save
from heatfields.geometry.pointcloud import PointCloud
from heatfields.geometry.viewpoint import camera_side


def virtual_scan(P: np.ndarray, camera, target, pixel: float = 0.012, rng=0) -> np.ndarray:
    """The points of the dense surface samples ``P`` that a pinhole camera at ``camera`` looking
    at ``target`` sees first: image coordinates binned by ``pixel`` (radians), nearest point per
    pixel kept (a z-buffer), with 0.2 mm depth noise."""
    C = np.asarray(camera, dtype=float)
    z = np.asarray(target, dtype=float) - C
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0] if abs(z[2]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    V = P - C
    depth = V @ z
    front = depth > 1e-9
    u = np.floor((V @ x)[front] / depth[front] / pixel).astype(np.int64)
    v = np.floor((V @ y)[front] / depth[front] / pixel).astype(np.int64)
    dist = np.linalg.norm(V[front], axis=1)
    key = (u - u.min()) * (v.max() - v.min() + 1) + (v - v.min())
    order = np.lexsort((dist, key))
    first = order[np.r_[True, key[order][1:] != key[order][:-1]]]
    pts = P[front][first]
    ray = (pts - C) / np.linalg.norm(pts - C, axis=1, keepdims=True)
    return pts + np.random.default_rng(rng).normal(scale=2e-4, size=(pts.shape[0], 1)) * ray


def sphere_samples(n: int, radius: float) -> np.ndarray:
    i = np.arange(n) + 0.5
    zz = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5**0.5) * i
    r = np.sqrt(1.0 - zz * zz)
    return radius * np.stack([r * np.cos(phi), r * np.sin(phi), zz], axis=1)


def deep_bowl(n: int = 400_000, radius: float = 0.1) -> np.ndarray:
    """A sphere cut at z = 0.3 R, open at the top: deeper than a hemisphere (the wall overhangs)."""
    S = sphere_samples(n, radius)
    return S[S[:, 2] < 0.3 * radius]


def shallow_plate(n: int = 250_000, radius: float = 0.1) -> np.ndarray:
    """A plate: flat bottom of radius 0.6 R and a rim rising as a quarter circle to z = 0.15 R."""
    rng = np.random.default_rng(1)
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    t = rng.uniform(0, 2 * np.pi, n)
    rim = np.clip((r - 0.6 * radius) / (0.4 * radius), 0.0, 1.0)
    zz = 0.15 * radius * (1.0 - np.sqrt(1.0 - rim**2))
    return np.stack([r * np.cos(t), r * np.sin(t), zz], axis=1)


def facing(cloud: PointCloud, camera) -> float:
    """Fraction of normals facing the camera, n . (C - p) > 0."""
    return float(np.mean(np.einsum("ij,ij->i", cloud.normals, np.asarray(camera) - cloud.points) > 0))


BOWL_CAMERAS = [(0.0, 0.0, 0.12), (0.02, 0.01, 0.13), (-0.015, 0.02, 0.15)]
PLATE_CAMERAS = [(0.0, 0.0, 0.45), (0.12, 0.05, 0.4), (-0.1, -0.2, 0.35)]


@pytest.fixture(scope="module")
def bowl_scans():
    B = deep_bowl()
    return [(C, virtual_scan(B, C, (0.0, 0.0, -0.05))) for C in BOWL_CAMERAS]


@pytest.fixture(scope="module")
def plate_scans():
    Pl = shallow_plate()
    return [(C, virtual_scan(Pl, C, (0.0, 0.0, 0.0), pixel=0.006)) for C in PLATE_CAMERAS]


# ---------------------------------------------------------------------------- file viewpoints
@pytest.mark.parametrize("fmt", ["pcd", "ply", "ply-ascii"])
def test_file_viewpoint_orients_every_view(tmp_path, plate_scans, bowl_scans, fmt):
    """A PCD VIEWPOINT or a PLY camera element (view_px, view_py, view_pz): >= 99% of the
    normals face the camera, for concave scans from several positions."""
    for k, (C, pts) in enumerate(plate_scans + bowl_scans):
        path = tmp_path / f"scan{k}.{fmt[:3]}"
        save(path, PointCloud(pts, viewpoint=C), binary=fmt != "ply-ascii")
        assert np.allclose(load_data(path).viewpoint, C)
        cloud = load(path)
        assert cloud.normals_rule == "file"
        assert facing(cloud, C) >= 0.99
        assert cloud.normals_report["agreement"] > 0.9  # a single view: consistent with facing it


def test_ply_camera_element_as_range_scan_tools_write_it(tmp_path):
    """A PLY camera element with the full range-scan layout (view point, axes, focal, scales,
    viewport, k1..k4): only the view point is used; the file's other elements still load."""
    C = np.array([0.05, -0.02, 0.5])
    pts = virtual_scan(shallow_plate(60_000), C, (0.0, 0.0, 0.0), pixel=0.01)
    props = ["view_px", "view_py", "view_pz", "x_axisx", "x_axisy", "x_axisz", "y_axisx", "y_axisy", "y_axisz",
             "z_axisx", "z_axisy", "z_axisz", "focal", "scalex", "scaley", "centerx", "centery"]
    head = ["ply", "format ascii 1.0", f"element vertex {pts.shape[0]}", "property float x", "property float y",
            "property float z", "element camera 1"] + [f"property float {p}" for p in props]
    head += ["property int viewportx", "property int viewporty", "end_header"]
    body = [" ".join(f"{v:.7g}" for v in p) for p in pts]
    cam = list(C) + [1, 0, 0, 0, 1, 0, 0, 0, 1, 500, 1, 1, 320, 240]
    body.append(" ".join(f"{v:.7g}" for v in cam) + " 640 480")
    path = tmp_path / "range.ply"
    path.write_text("\n".join(head + body) + "\n")
    cloud = load(path)
    assert cloud.viewpoint_source == "file"
    np.testing.assert_allclose(cloud.viewpoint, C, rtol=1e-6)
    assert facing(cloud, C) >= 0.99


def test_user_viewpoint_overrides_the_file(tmp_path, plate_scans):
    C, pts = plate_scans[0]
    path = tmp_path / "p.pcd"
    # a wrong viewpoint in the file, level with the plate: facing it splits the flat bottom
    save(path, PointCloud(pts, viewpoint=[0.5, 0.0, 0.002]))
    with pytest.warns(HeatfieldsWarning, match="agree"):
        wrong = load(path)
        _ = wrong.normals
    cloud = load(path, viewpoint=C)
    assert cloud.normals_rule == "user"
    assert facing(cloud, C) >= 0.99


def test_pcd_default_identity_viewpoint_is_unknown(tmp_path):
    """PCL and Open3D write VIEWPOINT 0 0 0 1 0 0 0 for every cloud: it is not taken as the camera
    (a note says so), while a cloud saved by heatfields without a viewpoint reloads silently."""
    pts = shallow_plate(3000)
    path = tmp_path / "pcl.pcd"
    lines = ["VERSION 0.7", "FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "COUNT 1 1 1", f"WIDTH {len(pts)}",
             "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {len(pts)}", "DATA ascii"]
    path.write_text("\n".join(lines + [" ".join(f"{v:.6g}" for v in p) for p in pts]) + "\n")
    assert load_data(path).viewpoint is None
    with pytest.warns(HeatfieldsWarning, match="default identity pose"):
        load(path, warn_ambiguous=False)
    ours = tmp_path / "ours.pcd"
    save(ours, pts)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load(ours, warn_ambiguous=False).viewpoint is None


def test_bad_viewpoint_in_file_raises(tmp_path):
    path = tmp_path / "bad.pcd"
    path.write_text("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nVIEWPOINT 0 0 nan 1 0 0 0\nPOINTS 1\n"
                    "DATA ascii\n0 0 0\n")
    with pytest.raises(FileFormatError, match="VIEWPOINT"):
        load_data(path)


def test_round_trip_keeps_the_viewpoint(tmp_path):
    pts = shallow_plate(2000)
    C = np.array([0.01, 0.02, 0.3])
    for name in ("a.ply", "b.pcd"):
        save(tmp_path / name, PointCloud(pts, viewpoint=C), dtype="float64")
        back = load(tmp_path / name)
        np.testing.assert_array_equal(back.viewpoint, C)
        np.testing.assert_allclose(back.points, pts)


# ---------------------------------------------------------------------------- automatic rule
def test_auto_rule_decides_deep_bowls_by_visibility(bowl_scans):
    """Scans of a bowl deeper than a hemisphere from its opening: its normals span more than a
    hemisphere, which no camera outside could see; the rule finds the inside, with no warning."""
    for C, pts in bowl_scans:
        cloud = PointCloud(pts, warn_ambiguous=True)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            f = facing(cloud, C)
        assert cloud.normals_report["rule"] == "auto"
        assert "visibility" in cloud.normals_report["detail"]
        assert not cloud.normals_report["ambiguous"]
        assert f >= 0.99


def open_box(n: int = 200_000, a: float = 0.1, h: float = 0.06) -> np.ndarray:
    """A box without lid: bottom and four walls (thin), open towards +z."""
    g = np.random.default_rng(2)
    m = n // 5
    parts = [np.c_[g.uniform(-a / 2, a / 2, (m, 2)), np.zeros(m)]]
    for ax in range(2):
        for sgn in (-1.0, 1.0):
            p = np.zeros((m, 3))
            p[:, ax] = sgn * a / 2
            p[:, 1 - ax] = g.uniform(-a / 2, a / 2, m)
            p[:, 2] = g.uniform(0.0, h, m)
            parts.append(p)
    return np.vstack(parts)


@pytest.mark.parametrize("camera", [(0.0, 0.0, 0.3), (0.02, 0.01, 0.25)])
def test_auto_rule_sees_into_an_open_box(camera):
    """An open box from above: the bottom faces up and the walls face inward, which no camera on
    the outside could see at once (the outer walls face away from one another)."""
    cloud = PointCloud(virtual_scan(open_box(), camera, (0.0, 0.0, 0.02), pixel=0.006))
    assert facing(cloud, camera) >= 0.99
    assert "visibility" in cloud.normals_report["detail"] and not cloud.normals_report["ambiguous"]


def test_auto_rule_warns_on_an_ambiguous_open_scan(tmp_path, plate_scans):
    """A plate seen from above is a height field: the same points are seen as well from below.
    The rule says so (warning, report) and keeps the convex side -- which is the underside here,
    as the warning explains."""
    C, pts = plate_scans[0]
    path = tmp_path / "plate.ply"
    save(path, pts)
    cloud = load(path)
    with pytest.warns(HeatfieldsWarning, match="camera side cannot be told"):
        f = facing(cloud, C)
    assert cloud.normals_report["ambiguous"]
    assert f < 0.01  # the convex side of a plate seen from above is its underside


def test_camera_side_closed_surface_points_outward():
    S = sphere_samples(2000, 0.2) + [0.3, 0.0, 0.1]
    d = camera_side(S, -(S - [0.3, 0.0, 0.1]))  # inward normals given
    assert d.rule == "closed" and d.sign == -1 and not d.ambiguous


def test_camera_side_is_rigid_invariant(bowl_scans):
    from scipy.spatial.transform import Rotation

    _, pts = bowl_scans[1]
    R = Rotation.from_rotvec([0.3, -1.1, 0.5]).as_matrix()
    a = PointCloud(pts)
    b = PointCloud(pts @ R.T + [1.0, -2.0, 0.5])
    np.testing.assert_allclose(b.normals, a.normals @ R.T, atol=1e-8)


# ---------------------------------------------------------------------------- closed-surface certificate
def _capped_sphere(n: int = 3000, radius: float = 0.1, cap: float = 0.8) -> np.ndarray:
    """A sphere with the cap z > cap R removed: open, yet no outside camera sees one side of it."""
    S = sphere_samples(n, radius)
    return S[S[:, 2] < cap * radius] + [0.2, -0.1, 0.05]


def _consistent_piece(P: np.ndarray):
    from heatfields.geometry.pointcloud import _mst_signs, pca_normals

    idx = PointCloud(P).knn[1]
    n0 = pca_normals(P, idx)
    sign, _, _ = _mst_signs(n0, idx)
    return n0 * sign[:, None]


def _programmes_only(monkeypatch):
    """camera_side without the certificate: the linear programmes decide every piece (the old path)."""
    from heatfields.geometry import viewpoint

    monkeypatch.setattr(viewpoint, "_back_facing_bound", lambda *a, **k: 0.0)


def test_closed_certificate_decides_like_the_programmes(monkeypatch, bowl_scans, plate_scans):
    """The octree certificate only ever short-cuts to the decision the programmes reach: a capped
    sphere (closed rule, both signs), deep bowls (visibility) and a plate (ambiguous), where it
    must leave the decision to the programmes."""
    pieces = [(_capped_sphere(), None), (_capped_sphere(cap=0.3), None)]
    pieces += [(pts, None) for _, pts in bowl_scans[:1]] + [(pts, None) for _, pts in plate_scans[:1]]
    fast = []
    for P, _ in pieces:
        N = _consistent_piece(P)
        fast.append([camera_side(P, s * N) for s in (1, -1)])
    assert fast[0][0].rule == "closed" and fast[0][1].rule == "closed"
    assert fast[2][0].rule == "visibility" and fast[3][0].rule == "convex side"
    _programmes_only(monkeypatch)
    for (P, _), got in zip(pieces, fast):
        N = _consistent_piece(P)
        for s, d in zip((1, -1), got):
            ref = camera_side(P, s * N)
            assert (d.sign, d.rule, d.ambiguous) == (ref.sign, ref.rule, ref.ambiguous)


def test_closed_certificate_bounds_every_admissible_camera():
    """The certified fraction is a lower bound of the back-facing fraction from any camera the
    programmes may return: in the 20-diameter box and in front of one of the planes (sampled)."""
    from heatfields.geometry.viewpoint import STANDOFF, _back_facing_bound, _directions

    P = _capped_sphere()
    N = _consistent_piece(P)
    diam = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))
    rng = np.random.default_rng(3)
    for s in (1, -1):
        lb = _back_facing_bound(P, s * N, diam, 0.05)
        assert lb > 0.05
        W = np.array(_directions((s * N).mean(axis=0)))
        h = (P @ W.T).min(axis=0) - STANDOFF * diam
        # cameras: random in the box, and just in front of the planes (the closest to the scan)
        C = P.mean(axis=0) + rng.uniform(-20 * diam, 20 * diam, (20000, 3))
        X = P.mean(axis=0) + rng.normal(scale=diam, size=(20000, 3))
        t = rng.integers(0, W.shape[0], 20000)
        depth = np.einsum("ij,ij->i", X, W[t]) - h[t] + rng.uniform(0.0, diam, 20000)
        C = np.vstack([C, X - depth[:, None] * W[t]])
        adm = ((C @ W.T) <= h).any(axis=1) & (np.abs(C - P.mean(axis=0)) <= 20 * diam).all(axis=1)
        assert adm.sum() > 5000
        frac = np.mean(((s * N) @ C[adm].T - np.einsum("ij,ij->i", s * N, P)[:, None]) < -1e-9 * diam, axis=0)
        assert frac.min() >= lb


def test_closed_certificate_on_the_bottle_scan(shared_data, monkeypatch):
    """The issue's scene: the bottle has a few open-boundary points, so its piece goes to the
    camera-side rule; the certificate decides it (closed, outward) as the programmes do, and the
    cloud's normals are the same either way."""
    f = shared_data / "bottle.obj"
    if not f.exists():
        pytest.skip("bottle.obj not in ../shared/data")
    V = np.asarray(load(f, as_cloud=True, on_duplicates="merge").points)
    P = V[np.random.default_rng(0).choice(V.shape[0], 12000, replace=False)]
    fast = PointCloud(P).normals
    _programmes_only(monkeypatch)
    ref = PointCloud(P)
    np.testing.assert_array_equal(fast, ref.normals)
    assert ref.normals_report["detail"].endswith("closed")
