"""Link meshes: path resolution, bounding capsules, and blue-noise agents on meshes (Eq. 3.4)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from heatfields.errors import FileFormatError, InputError
from heatfields.robots import bounding_capsule, load_bundled, load_urdf, mesh_capsules, mesh_poisson_disk_sample
from heatfields.robots.meshes import area_uniform_points, resolve_mesh_path
from heatfields.spatial import KDTree


def _distance_to_mesh(P, mesh):
    """Distance of each point to the nearest triangle's plane among triangles whose prism holds it
    (enough to tell points on the surface, 0, from points off it)."""
    V = np.asarray(mesh.vertices)[np.asarray(mesh.faces)]
    a, b, c = V[:, 0], V[:, 1], V[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    out = np.full(len(P), np.inf)
    for i, p in enumerate(P):
        h = np.einsum("fj,fj->f", p - a, n)
        x = p - h[:, None] * n
        # barycentric inside test
        inside = np.ones(len(V), dtype=bool)
        for u, v in ((a, b), (b, c), (c, a)):
            inside &= np.einsum("fj,fj->f", np.cross(v - u, x - u), n) >= -1e-12
        if inside.any():
            out[i] = np.abs(h[inside]).min()
    return out


def _box(extents):
    return trimesh.creation.box(extents=extents)


def test_mesh_agents_keep_the_minimum_spacing_and_cover_the_surface():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    h = 0.02
    P = mesh_poisson_disk_sample(mesh, h, rng=0)
    d, _ = KDTree(P).query(P, k=2)
    assert d[:, 1].min() >= h * (1 - 1e-9)  # no two agents closer than the spacing
    # on the surface: within the chordal sag of the 320-triangle sphere
    r = np.linalg.norm(P, axis=1)
    assert np.all(r <= 0.1 + 1e-12) and np.all(r >= 0.1 * np.cos(np.deg2rad(10)))
    # maximal: every surface point lies within the spacing of an agent (plus the candidates' gap)
    Q, _ = area_uniform_points(mesh.vertices, mesh.faces, 20_000, rng=1)
    dq, _ = KDTree(P).query(Q, k=1)
    assert dq.max() <= 1.2 * h
    # blue-noise density: between 1/2 and 1 of the hexagonal packing density 2 / (sqrt 3 h^2)
    n_hex = mesh.area * 2 / (np.sqrt(3) * h**2)
    assert 0.5 * n_hex <= len(P) <= n_hex


def test_mesh_agents_are_area_uniform():
    """On a 0.4 x 0.1 x 0.1 box the agents on each face are in proportion to the face's area: the
    four long faces (0.04 m^2 each) get 4 times the agents of the two end faces (0.01 m^2)."""
    mesh = _box([0.4, 0.1, 0.1])
    P = mesh_poisson_disk_sample(mesh, 0.01, rng=3)
    on_end = np.isclose(np.abs(P[:, 0]), 0.2, atol=1e-12)
    n_end, n_long = on_end.sum(), (~on_end).sum()
    frac = n_end / len(P)
    assert frac == pytest.approx(2 * 0.01 / (4 * 0.04 + 2 * 0.01), rel=0.15)
    # and along the long axis the count per slab of equal area is flat (no clustering)
    hist, _ = np.histogram(P[~on_end, 0], bins=8, range=(-0.2, 0.2))
    assert hist.min() >= 0.8 * hist.mean() and hist.max() <= 1.2 * hist.mean()
    assert n_long > 0


def test_area_uniform_points_follow_triangle_areas():
    # two triangles, areas 1 and 3 (chi-square style bound on 40,000 draws: sd of the fraction 0.002)
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [2, 0, 1], [5, 0, 1], [2, 2, 1]], dtype=float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    P, k = area_uniform_points(V, F, 40_000, rng=0)
    assert np.mean(k == 1) == pytest.approx(0.75, abs=0.01)
    # uniform inside a triangle: the mean is the centroid
    np.testing.assert_allclose(P[k == 0].mean(0), V[:3].mean(0), atol=0.02)


def test_bounding_capsule_contains_the_points_and_is_tight_on_a_cylinder():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(500, 3)) * [0.3, 0.05, 0.02] + [1, 2, 3]
    c = bounding_capsule(P)
    assert np.all(c.signed_distance(P) <= 0)
    # a capsule's own surface points give back that capsule
    from heatfields.geometry.primitives import Capsule

    ref = Capsule([0, 0, 0], [0, 0, 0.5], 0.1)
    S = ref.sample_surface(4000, rng)
    fit = bounding_capsule(S)
    # 4,000 samples leave gaps of about 1 cm on the caps: the fit is tight to a fraction of that
    assert fit.radius == pytest.approx(0.1, rel=2e-3)
    assert fit.length == pytest.approx(0.5, abs=2e-3)
    np.testing.assert_allclose(np.abs(fit.axis), [0, 0, 1], atol=1e-3)
    # the union of mesh_capsules contains every point of every triangle (capsules are convex)
    mesh = trimesh.util.concatenate([_box([0.3, 0.05, 0.05]), _box([0.05, 0.3, 0.05]).apply_translation([0.15, 0.15, 0])])
    caps = mesh_capsules(mesh)
    Q, _ = area_uniform_points(mesh.vertices, mesh.faces, 5000, rng=2)
    assert np.all(np.min([cc.signed_distance(Q) for cc in caps], axis=0) <= 1e-12)
    assert sum(cc.volume for cc in caps) <= bounding_capsule(mesh.vertices).volume


def test_mesh_paths_resolve_package_relative_and_file_urls(tmp_path):
    pkg = tmp_path / "my_robot"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    _box([0.1, 0.1, 0.1]).export(pkg / "meshes" / "b.stl")
    f = pkg / "meshes" / "b.stl"
    assert resolve_mesh_path("package://my_robot/meshes/b.stl", pkg / "urdf") == f  # URDF inside its package
    assert resolve_mesh_path("../meshes/b.stl", pkg / "urdf") == f.resolve()
    assert resolve_mesh_path(f"file://{f}", tmp_path) == f
    assert resolve_mesh_path("package://other/meshes/b.stl", tmp_path, {"other": pkg}) == f
    with pytest.raises(FileFormatError, match="package_dirs"):
        resolve_mesh_path("package://nowhere/b.stl", tmp_path)
    # a URDF whose scaled mesh is read: the bounding capsule follows the scale
    (pkg / "urdf" / "r.urdf").write_text(
        '<robot name="r"><link name="a"/><link name="b"><collision><origin xyz="0 0 0.5"/><geometry>'
        '<mesh filename="package://my_robot/meshes/b.stl" scale="2 2 2"/></geometry></collision></link>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" velocity="1"/></joint></robot>')
    r = load_urdf(pkg / "urdf" / "r.urdf")
    g = r.geometry("b")
    np.testing.assert_allclose(g.mesh.bounds, [[-0.1, -0.1, 0.4], [0.1, 0.1, 0.6]], atol=1e-12)
    assert np.all(np.min([c.signed_distance(g.mesh.vertices) for c in g.capsules], axis=0) <= 0)


def test_meshed_panda_agents_lie_on_the_link_meshes():
    r = load_bundled("panda_meshes")
    agents = r.sample_agents(["panda_link5", "panda_link6", "panda_link7"], 0.02, rng=0, surface="mesh")
    for name, P in agents.items():
        mesh = r.geometry(name).mesh
        assert _distance_to_mesh(P, mesh).max() < 1e-9 and len(P) > 20
        d, _ = KDTree(P).query(P, k=2)
        assert d[:, 1].min() >= 0.02 * (1 - 1e-9)
        # the capsules contain the mesh (they are the collision barriers)
        caps = r.geometry(name).capsules
        assert np.all(np.min([c.signed_distance(mesh.vertices) for c in caps], axis=0) <= 0)
    with pytest.raises(InputError, match="no mesh"):
        load_bundled("panda").sample_agents(["panda_link7"], 0.02, surface="mesh")


def test_wholebody_explorer_with_mesh_agents_explores_within_the_limits():
    from heatfields.ergodic import HEDAC
    from heatfields.ergodic.arm_command import motion_statistics
    from heatfields.ergodic.wholebody import WholeBodyExplorer
    from heatfields.geometry.grid import Grid
    from heatfields.robots.robot import sample_configurations

    robot = load_bundled("panda_meshes")
    grid = Grid((25, 25, 25), 0.02, origin=(0.25, -0.25, 0.05))
    h = HEDAC(grid, np.ones(grid.shape), alpha=4 * grid.dx**2, n_k=3, coverage_gain=0.2)
    links = ["panda_link7", "panda_link6", "panda_link5"]
    q0 = sample_configurations(robot, grid, 1, np.random.default_rng(4), link=7, floor=0.0)[0]
    ex = WholeBodyExplorer(robot, h, q0, active_links=links, agent_spacing=0.03, dt=0.05, speed=1.0, reach="allow",
                           agent_surface="mesh", rng=0)
    for name in links:  # the agents are the mesh samples, not capsule samples
        assert _distance_to_mesh(ex.agents[name], robot.geometry(name).mesh).max() < 1e-9
    e0 = ex.ergodicity()
    qs = [ex.q.copy()]
    for _ in range(60):
        ex.step()
        qs.append(ex.q.copy())
    m = motion_statistics(np.asarray(qs), 0.05, robot)
    assert m["acceleration_exceed_fraction"] == 0.0 and m["min_floor_clearance"] > 0
    assert ex.ergodicity() < e0
    with pytest.raises(InputError, match="agent_surface"):
        WholeBodyExplorer(robot, h, q0, active_links=links, agent_surface="points", reach="allow")
