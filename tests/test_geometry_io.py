"""File I/O: round trips for every format, hand-written files, every failure mode, real scans."""

import struct

import numpy as np
import pytest

from heatfields.errors import FileFormatError, HeatfieldsWarning, InputError
from heatfields.geometry import Mesh, PointCloud
from heatfields.geometry.io import GeometryData, load, load_data, save, target_mask, target_weights
from heatfields.geometry.shapes import icosphere


def _cloud(n=300, seed=0, normals=True, colors=True):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(n, 3))
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    P *= 0.05
    C = rng.integers(0, 256, size=(n, 3)).astype(np.uint8) if colors else None
    return PointCloud(P, normals=P / 0.05 if normals else None, colors=C)


# ---------------------------------------------------------------------- round trips
CLOUD_CASES = [
    ("ply", dict(binary=True)),
    ("ply", dict(binary=True, big_endian=True)),
    ("ply", dict(binary=False)),
    ("ply", dict(binary=True, dtype="float32")),
    ("ply", dict(binary=True, color_dtype="float32")),
    ("ply", dict(binary=False, dtype="float32", color_dtype="float32")),
    ("obj", {}),
    ("pcd", dict(binary=True)),
    ("pcd", dict(binary=False)),
    ("pcd", dict(binary=True, dtype="float64")),
    ("pcd", dict(binary=False, dtype="float64")),
    ("xyz", {}),
    ("npz", {}),
]


@pytest.mark.parametrize("ext,opts", CLOUD_CASES, ids=[f"{e}-{i}" for i, (e, _) in enumerate(CLOUD_CASES)])
def test_cloud_round_trip(tmp_path, ext, opts):
    c = _cloud()
    path = tmp_path / f"c.{ext}"
    save(path, c, **opts)
    back = load(path)
    assert isinstance(back, PointCloud) and back.n_points == c.n_points
    f32 = opts.get("dtype") == "float32" or (ext == "pcd" and "dtype" not in opts)
    tol = dict(rtol=0, atol=1e-8) if f32 else dict(rtol=0, atol=0)
    np.testing.assert_allclose(back.points, c.points, **tol)
    np.testing.assert_allclose(back.normals, c.normals, **(dict(atol=1e-7) if f32 else dict(atol=1e-15)))
    # uint8 colours survive exactly; float32 colours to float32 precision; OBJ writes floats
    np.testing.assert_allclose(back.colors, c.colors, atol=1e-7 if opts.get("color_dtype") == "float32" or ext == "obj" else 0)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temporary file left behind"


def test_npy_round_trip_points_and_normals(tmp_path):
    c = _cloud(colors=False)
    save(tmp_path / "a.npy", c)
    A = np.load(tmp_path / "a.npy")
    assert A.shape == (c.n_points, 6)
    back = load(tmp_path / "a.npy")
    np.testing.assert_array_equal(back.points, c.points)
    np.testing.assert_allclose(back.normals, c.normals, atol=1e-15)
    np.save(tmp_path / "b.npy", np.asarray(c.points))
    assert load(tmp_path / "b.npy").n_points == c.n_points


@pytest.mark.parametrize("ext,opts", [("ply", {}), ("ply", dict(binary=False)), ("ply", dict(big_endian=True)),
                                      ("obj", {}), ("npz", {})])
def test_mesh_round_trip(tmp_path, ext, opts):
    m = icosphere(0.1, 2)
    save(tmp_path / f"m.{ext}", m, **opts)
    back = load(tmp_path / f"m.{ext}")
    assert isinstance(back, Mesh)
    np.testing.assert_array_equal(back.faces, m.faces)
    np.testing.assert_allclose(back.vertices, m.vertices, atol=0)
    cloud = load(tmp_path / f"m.{ext}", as_cloud=True)
    assert isinstance(cloud, PointCloud) and cloud.n_points == m.n_vertices
    np.testing.assert_allclose(cloud.normals, m.vertex_normals, atol=1e-12)


def test_mesh_saved_as_points_only_formats(tmp_path):
    m = icosphere(0.1, 1)
    for ext in ("pcd", "xyz", "npy"):
        save(tmp_path / f"m.{ext}", m)
        back = load(tmp_path / f"m.{ext}")
        assert isinstance(back, PointCloud) and back.n_points == m.n_vertices


def test_save_accepts_arrays_and_rejects_other_things(tmp_path):
    P = _cloud().points
    save(tmp_path / "p.ply", P)
    np.testing.assert_array_equal(load(tmp_path / "p.ply").points, P)
    with pytest.raises(InputError):
        save(tmp_path / "p.ply", "not geometry")
    with pytest.raises(FileFormatError, match="unknown file extension"):
        save(tmp_path / "p.abc", P)
    with pytest.raises(FileFormatError, match="read but not written"):  # STL is read-only (trimesh)
        save(tmp_path / "p.stl", P)


# ---------------------------------------------------------------------- hand-written files
def test_ascii_ply_with_quads_extra_elements_and_properties(tmp_path):
    txt = """ply
format ascii 1.0
comment a unit square as one quad, plus an edge element and an intensity property
element vertex 4
property float x
property float y
property float z
property uchar red
property uchar green
property uchar blue
property float intensity
element face 1
property list uchar int vertex_indices
element edge 1
property int vertex1
property int vertex2
end_header
0 0 0 255 0 0 0.5
1 0 0 0 0 0 0.25
1 1 0 255 0 0 1
0 1 0 0 10 0 0
4 0 1 2 3
0 2
"""
    (tmp_path / "q.ply").write_text(txt)
    d = load_data(tmp_path / "q.ply")
    np.testing.assert_array_equal(d.faces, [[0, 1, 2], [0, 2, 3]])  # fan triangulation
    assert d.colors.dtype == np.uint8 and d.colors[3].tolist() == [0, 10, 0]
    np.testing.assert_allclose(d.fields["intensity"], [0.5, 0.25, 1.0, 0.0])
    m = load(tmp_path / "q.ply")
    assert isinstance(m, Mesh) and m.area == pytest.approx(1.0)
    np.testing.assert_array_equal(target_mask(d), [True, False, True, False])


def test_binary_big_endian_ply_written_by_hand(tmp_path):
    # mixed polygon sizes force the variable-length list parser
    verts = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.0), (0.0, 1.0, 0.0), (0.5, 2.0, 0.0)]
    head = ("ply\nformat binary_big_endian 1.0\nelement vertex 5\nproperty double x\nproperty double y\n"
            "property double z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n").encode()
    body = b"".join(struct.pack(">ddd", *v) for v in verts)
    body += struct.pack(">B4i", 4, 0, 1, 2, 3) + struct.pack(">B3i", 3, 3, 2, 4)
    (tmp_path / "b.ply").write_bytes(head + body)
    d = load_data(tmp_path / "b.ply")
    np.testing.assert_array_equal(d.points, verts)
    np.testing.assert_array_equal(d.faces, [[0, 1, 2], [0, 2, 3], [3, 2, 4]])
    # and the same with one dangling byte removed is "truncated"
    (tmp_path / "t.ply").write_bytes(head + body[:-1])
    with pytest.raises(FileFormatError, match="t.ply.*truncated"):
        load_data(tmp_path / "t.ply")


def test_obj_face_forms_negative_indices_and_polygons(tmp_path):
    txt = """# a quad and a triangle, in every face-index form
o thing
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vn 0 0 1
vn 0 0 1
vn 0 0 1
vn 0 0 1
f 1/1/1 2/1/2 3/1/3 4/1/4
f -4//1 -2//3 -1//4   # relative indices
"""
    (tmp_path / "a.obj").write_text(txt)
    d = load_data(tmp_path / "a.obj")
    np.testing.assert_array_equal(d.faces, [[0, 1, 2], [0, 2, 3], [0, 2, 3]])
    np.testing.assert_allclose(d.normals, np.tile([0, 0, 1.0], (4, 1)))
    m = load(tmp_path / "a.obj")
    assert m.repairs["duplicate_faces"] == 1 and m.n_faces == 2
    (tmp_path / "b.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1/1 2/2 3/3\nf 1 2 4\n")
    assert load_data(tmp_path / "b.obj").faces.shape == (2, 3)
    (tmp_path / "c.obj").write_text("v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 1\n")
    c = load_data(tmp_path / "c.obj")
    assert c.faces is None
    np.testing.assert_array_equal(c.colors, np.eye(3))


def test_pcd_ascii_and_binary_written_by_hand(tmp_path):
    pts = np.array([[0.1, 0.2, 0.3], [1.0, -2.0, 3.5], [0.0, 0.0, 1.0]], dtype=np.float32)
    rgb = [(255, 0, 0), (1, 2, 3), (0, 128, 255)]
    packed = [struct.unpack("<f", struct.pack("<I", (r << 16) | (g << 8) | b))[0] for r, g, b in rgb]
    head = ("VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 3\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\n")
    body = b"".join(struct.pack("<ffff", *p, f) for p, f in zip(pts, packed))
    (tmp_path / "b.pcd").write_bytes((head + "DATA binary\n").encode() + body)
    rows = "\n".join(f"{p[0]:.9g} {p[1]:.9g} {p[2]:.9g} {f!r}" for p, f in zip(pts, packed))
    (tmp_path / "a.pcd").write_text(head + "DATA ascii\n" + rows + "\n")
    for name in ("a.pcd", "b.pcd"):
        d = load_data(tmp_path / name)
        np.testing.assert_array_equal(d.points, pts.astype(np.float64))
        np.testing.assert_array_equal(d.colors, rgb)
    # integer rgb (TYPE U) and a padding field with COUNT 2
    head2 = ("VERSION 0.7\nFIELDS x y z _ rgb\nSIZE 4 4 4 1 4\nTYPE F F F U U\nCOUNT 1 1 1 2 1\nWIDTH 3\n"
             "HEIGHT 1\nPOINTS 3\nDATA ascii\n")
    rows2 = "\n".join(f"{p[0]} {p[1]} {p[2]} 0 0 {(r << 16) | (g << 8) | b}" for p, (r, g, b) in zip(pts.tolist(), rgb))
    (tmp_path / "c.pcd").write_text(head2 + rows2 + "\n")
    np.testing.assert_array_equal(load_data(tmp_path / "c.pcd").colors, rgb)


def test_xyz_column_layouts(tmp_path):
    c = _cloud(50, colors=False)
    P, N = np.asarray(c.points), np.asarray(c.normals)
    np.savetxt(tmp_path / "n.xyz", np.c_[P, N])
    d = load_data(tmp_path / "n.xyz")
    np.testing.assert_allclose(d.normals, N, atol=1e-15) and None
    assert d.colors is None
    col = np.random.default_rng(0).integers(0, 256, (50, 3))
    np.savetxt(tmp_path / "c.xyz", np.c_[P, col], fmt="%.17g")
    d = load_data(tmp_path / "c.xyz")
    assert d.normals is None and d.colors.dtype == np.uint8
    np.testing.assert_array_equal(d.colors, col)
    np.savetxt(tmp_path / "9.txt", np.c_[P, N, col], delimiter=",", header="x,y,z,nx,ny,nz,r,g,b")
    d = load_data(tmp_path / "9.txt")
    np.testing.assert_allclose(d.points, P, atol=1e-15)
    np.testing.assert_array_equal(d.colors, col)
    np.savetxt(tmp_path / "u.xyz", np.c_[P, 300 + 0 * col])
    with pytest.raises(FileFormatError, match="neither unit normals nor colours"):
        load_data(tmp_path / "u.xyz")
    assert load_data(tmp_path / "u.xyz", columns="xyzrgb").colors is not None


def test_nonfinite_points_are_dropped_with_a_warning(tmp_path):
    c = _cloud(100)
    P = np.array(c.points)
    P[[3, 50]] = np.nan
    save(tmp_path / "n.ply", GeometryData(P, colors=np.asarray(c.colors)))
    with pytest.warns(HeatfieldsWarning, match="dropped 2 of 100"):
        back = load(tmp_path / "n.ply")
    assert back.n_points == 98
    np.testing.assert_allclose(back.colors, np.delete(np.asarray(c.colors), [3, 50], axis=0))


# ---------------------------------------------------------------------- failure modes
def _truncate(path, keep):
    raw = path.read_bytes()
    path.write_bytes(raw[: int(len(raw) * keep)] if isinstance(keep, float) else raw[:keep])


@pytest.mark.parametrize("ext,opts,keep", [
    ("ply", dict(binary=True), 0.6),
    ("ply", dict(binary=False), 0.6),
    ("pcd", dict(binary=True), 0.6),
    ("pcd", dict(binary=False), 0.6),
    ("npz", {}, 0.5),
    ("npy", {}, 0.5),
    ("ply", dict(binary=True), 40),   # inside the header
    ("pcd", dict(binary=True), 40),
])
def test_truncated_files_raise(tmp_path, ext, opts, keep):
    path = tmp_path / f"t.{ext}"
    save(path, icosphere(1.0, 2) if ext == "ply" else _cloud(), **opts)
    _truncate(path, keep)
    with pytest.raises(FileFormatError) as err:
        load(path)
    assert "t." + ext in str(err.value)
    assert any(w in str(err.value) for w in ("truncated", "malformed", "header", "no 'end_header'"))


def test_truncated_obj_raises(tmp_path):
    save(tmp_path / "m.obj", icosphere(1.0, 1))
    lines = (tmp_path / "m.obj").read_text().splitlines()
    (tmp_path / "f.obj").write_text("\n".join(lines[:-1] + ["f 1 2"]) + "\n")  # last face cut
    with pytest.raises(FileFormatError, match="f.obj.*at least 3"):
        load(tmp_path / "f.obj")
    (tmp_path / "v.obj").write_text("v 0 0 0\nv 1 0 0\nv 0.5 1")
    with pytest.raises(FileFormatError, match="v.obj.*needs 3"):
        load(tmp_path / "v.obj")
    (tmp_path / "e.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf")
    with pytest.raises(FileFormatError, match="empty OBJ 'f' line"):
        load(tmp_path / "e.obj")


@pytest.mark.parametrize("name,content,match", [
    ("a.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty double x\n", "end_header"),
    ("b.ply", b"plx\n", "magic"),
    ("c.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
     "x/y/z"),
    ("d.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n", "unknown PLY property"),
    ("e.ply", b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
     b"end_header\n1 2 3\n4 five 6\n", "malformed"),
    ("f.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
     b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n",
     "out of range"),
    ("g.obj", b"# nothing here\n", "no vertices"),
    ("h.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", "1-based"),
    ("i.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "out of range"),
    ("j.obj", b"\xff\xfe\x00binary", "UTF-8"),
    ("k.pcd", b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 1\nDATA binary_compressed\n",
     "binary_compressed"),
    ("l.pcd", b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nPOINTS 1\nDATA ascii\n1 2\n", "x/y/z"),
    ("m.pcd", b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 1\nDATA ascii\n1 2 3\n", "lengths differ"),
    ("n.pcd", b"hello world\n", "unexpected PCD header"),
    ("o.xyz", b"0 0 0\n1 1 1\n2 2\n", "different numbers of columns"),
    ("p.xyz", b"# only a comment\n", "no data rows"),
    ("q.npz", b"PK\x03\x04 not really a zip", "npz"),
    ("r.npy", b"\x93NUMPY garbage", "npy"),
])
def test_malformed_files_raise(tmp_path, name, content, match):
    (tmp_path / name).write_bytes(content)
    with pytest.raises(FileFormatError, match=match) as err:
        load(tmp_path / name)
    assert name in str(err.value)


def test_unknown_missing_and_unreadable(tmp_path):
    with pytest.raises(FileFormatError, match=r"x\.abc.*unknown file extension"):
        load(tmp_path / "x.abc")
    with pytest.raises(FileFormatError, match="no such file"):
        load(tmp_path / "missing.ply")
    (tmp_path / "dir.ply").mkdir()
    with pytest.raises(FileFormatError, match="directory"):
        load(tmp_path / "dir.ply")
    with pytest.raises(FileFormatError, match="unknown format"):
        load(tmp_path / "x.ply", format="abc")
    np.savez(tmp_path / "w.npz", foo=np.zeros((4, 3)), bar=np.zeros(2))
    with pytest.raises(FileFormatError, match="no 'points'"):
        load(tmp_path / "w.npz")
    np.save(tmp_path / "w.npy", np.zeros((4, 4)))
    with pytest.raises(FileFormatError, match=r"\(N, 3\)"):
        load(tmp_path / "w.npy")
    assert issubclass(FileFormatError, OSError)


# ---------------------------------------------------------------------- target channel
def test_target_weights_from_colours():
    cols = np.array([[255, 0, 0], [0, 0, 0], [255, 255, 255], [128, 0, 0]], dtype=np.uint8)
    np.testing.assert_allclose(target_weights(cols), [1, 0, 1, 128 / 255])
    np.testing.assert_allclose(target_weights(cols, exclusive=True), [1, 0, 0, 128 / 255])
    np.testing.assert_array_equal(target_mask(cols), [True, False, True, True])
    np.testing.assert_array_equal(target_mask(cols, threshold=0.9), [True, False, True, False])
    with pytest.raises(InputError, match="no colours"):
        target_weights(PointCloud(np.random.default_rng(0).normal(size=(40, 3))))


# ---------------------------------------------------------------------- real scans
@pytest.mark.parametrize("name,n", [("plate_shapes.ply", 7876), ("cup_X.ply", 1734), ("bun270_X.ply", 31701)])
def test_real_scans_load_with_binary_red_target(shared_data, name, n):
    path = shared_data / name
    if not path.exists():
        pytest.skip(f"{path} not present")
    d = load_data(path)
    assert d.points.shape == (n, 3) and d.points.dtype == np.float64
    assert d.colors.dtype == np.uint8
    red = d.colors[:, 0]
    assert set(np.unique(red).tolist()) <= {0, 255}
    c = load(path)
    assert c.n_points == n and c.name == path.stem
    mask = target_mask(c)
    assert mask.sum() == int(np.sum(red == 255)) > 0
    np.testing.assert_array_equal(target_weights(path), red / 255.0)
    assert 0.0005 < c.h < 0.005  # RGB-D scans: millimetre spacing


def test_bottle_mesh(shared_data):
    path = shared_data / "bottle.obj"
    if not path.exists():
        pytest.skip(f"{path} not present")
    m = load(path)
    assert m.n_vertices == 19660
    assert m.repairs["degenerate_faces"] == 14 and m.n_faces == 39330 - 14
    ext = np.ptp(np.asarray(m.vertices), axis=0)
    np.testing.assert_allclose(ext, [0.067, 0.221, 0.073], atol=0.002)  # README: 6.7 x 22 x 7.3 cm
    d = load_data(path)
    dots = np.einsum("ij,ij->i", d.normals[m.kept_vertex_index], m.vertex_normals)
    assert np.median(dots) > 0.99  # the file's normals agree with the area-weighted ones
    q = np.asarray(m.vertices)[::97] + 0.003 * np.asarray(m.vertex_normals)[::97]
    _, dist, _ = m.closest_point(q)
    assert np.all(dist <= 0.003 + 1e-12) and np.median(dist) > 0.0025


# ---------------------------------------------------------------------- registry, trimesh formats
@pytest.mark.parametrize("ext", ["stl", "off", "glb"])
def test_trimesh_formats_read_back_what_trimesh_wrote(tmp_path, ext):
    import trimesh

    V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) * 0.25 + 0.125
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    path = tmp_path / f"tet.{ext}"
    trimesh.Trimesh(V, F, process=False).export(str(path))
    d = load_data(path)
    assert d.format == ext and d.faces.shape == (4, 3)
    tol = 1e-7 if ext != "off" else 1e-12  # STL and GLB store float32
    if ext == "stl":  # per-triangle corners, merged on reading: the same vertex set
        got = d.points[np.lexsort(d.points.T[::-1])]
        np.testing.assert_allclose(got, V[np.lexsort(V.T[::-1])], atol=tol)
    else:
        np.testing.assert_allclose(d.points, V, atol=tol)
    # the faces describe the same triangles (as vertex position sets)
    tri = lambda P, T: sorted(tuple(sorted(map(tuple, np.round(P[t], 6)))) for t in T)  # noqa: E731
    assert tri(d.points, d.faces) == tri(V, F)
    m = load(path)
    assert isinstance(m, Mesh) and m.is_closed
    np.testing.assert_allclose(m.volume, (0.25**3) / 6, rtol=1e-5)


def test_format_registry_round_trips_every_writable_format(tmp_path):
    from heatfields.geometry.io import FORMATS, SUPPORTED_FORMATS, FileFormat, get_format, register_format

    P = _cloud().points
    for name, fmt in FORMATS.items():
        assert all(SUPPORTED_FORMATS[s] == name for s in fmt.suffixes)
        if fmt.write is None:
            continue
        path = tmp_path / f"p{fmt.suffixes[0]}"
        save(path, P)
        np.testing.assert_allclose(load_data(path).points, P, atol=1e-6 if name == "pcd" else 0)
    # a new format is one registration: here a reader of ".pts" as text columns
    register_format(FileFormat("pts", (".pts",), get_format("xyz").read, get_format("xyz").write, ("columns",)))
    try:
        save(tmp_path / "p.pts", P)
        np.testing.assert_array_equal(load(tmp_path / "p.pts").points, P)
    finally:
        FORMATS.pop("pts")
        SUPPORTED_FORMATS.pop(".pts")
