"""Maze contact model: Coulomb friction on the walls, its frictionless limit, and the
wall-contact / deviation metrics of an episode (thesis Sec. 5.4.2)."""

from __future__ import annotations

import numpy as np
import pytest

from heatfields.errors import InputError
from heatfields.imitation import Maze, MazeLayout, ReplayPolicy, maze_demonstrations, run_maze_episode
from heatfields.imitation.maze import MAZE_FRICTION, path_deviation

EPS = 1e-9


def _per_axis_reference(maze: Maze, p, d):
    """The frictionless per-axis model written out independently: x sweep at fixed y, then
    y sweep at the new x, each stopped at the first inflated face it would cross."""
    x, y = p
    R, b = maze._inflated, maze.bounds
    xn = x + d[0]
    for x0, x1, y0, y1 in R:
        if y0 < y < y1:
            if d[0] > 0 and x <= x0 + EPS < xn + EPS and xn > x0:
                xn = min(xn, x0 - EPS)
            if d[0] < 0 and x >= x1 - EPS and xn < x1:
                xn = max(xn, x1 + EPS)
    xn = float(np.clip(xn, b[0], b[1]))
    yn = y + d[1]
    for x0, x1, y0, y1 in R:
        if x0 < xn < x1:
            if d[1] > 0 and y <= y0 + EPS and yn > y0:
                yn = min(yn, y0 - EPS)
            if d[1] < 0 and y >= y1 - EPS and yn < y1:
                yn = max(yn, y1 + EPS)
    return np.array([xn, float(np.clip(yn, b[2], b[3]))])


def test_frictionless_is_the_per_axis_sliding_model():
    maze = Maze(MazeLayout(), friction=0.0)
    rng = np.random.default_rng(0)
    p = np.array(maze.layout.start)
    n_contact = 0
    for _ in range(4000):
        d = rng.normal(scale=0.03, size=2)
        q = maze.move(p, d)
        np.testing.assert_array_equal(q, _per_axis_reference(maze, p, d))
        n_contact += maze.last_contact.touching
        np.testing.assert_array_equal(maze.last_contact.friction, 0.0)
        p = q
    assert n_contact > 100  # the walk did hit walls


def test_coulomb_friction_on_a_vertical_and_a_horizontal_face():
    L = MazeLayout()
    maze = Maze(L, friction=0.5)
    face = L.walls_x[0] - 0.5 * L.wall_thickness - L.agent_radius
    # into a vertical face: 1 mm free, 1 mm penetration removed -> y shortened by 0.5 mm
    q, c = maze.resolve([face - 0.001, 0.2], [0.002, 0.02])
    assert q[0] == pytest.approx(face, abs=1e-8)
    assert q[1] == pytest.approx(0.2 + 0.02 - 0.5 * 0.001, abs=1e-8)
    assert c.blocked[0] == pytest.approx(0.001, abs=1e-8) and c.friction[1] == pytest.approx(0.0005, abs=1e-8)
    # a steep push (normal 49 mm, tangent 20 mm < mu * 49 mm): sticks, never reverses
    q, _ = maze.resolve([face - 0.001, 0.2], [0.05, 0.02])
    assert q[1] == pytest.approx(0.2, abs=1e-12)
    q, _ = maze.resolve([face - 0.001, 0.2], [0.05, -0.02])
    assert q[1] == pytest.approx(0.2, abs=1e-12)
    # onto the horizontal lower face of the upper wall segment, from inside the gap column
    top = L.gap_centers[0] + 0.5 * L.gap_width - L.agent_radius
    x0 = L.walls_x[0]
    q, c = maze.resolve([x0, top - 0.002], [0.01, 0.006])
    assert q[1] == pytest.approx(top, abs=1e-8)
    assert q[0] == pytest.approx(x0 + 0.01 - 0.5 * 0.004, abs=1e-8)
    # mu = 0 on the same steps: full tangential slide
    free = Maze(L, friction=0.0)
    assert free.move([face - 0.001, 0.2], [0.05, 0.02])[1] == pytest.approx(0.22)
    assert free.move([x0, top - 0.002], [0.01, 0.006])[0] == pytest.approx(x0 + 0.01)


def test_friction_never_enters_walls_and_default_is_documented():
    assert Maze().friction == MAZE_FRICTION == 0.5
    maze = Maze(MazeLayout(), friction=0.8)
    rng = np.random.default_rng(1)
    p = np.array(maze.layout.start)
    for _ in range(3000):
        p = maze.move(p, rng.normal(scale=0.03, size=2))
        assert not maze.collides(p)
    with pytest.raises(InputError, match="friction"):
        Maze(friction=-0.1)


def test_path_deviation_is_distance_to_segments():
    ref = [np.array([[0.0, 0.0], [1.0, 0.0]])]
    d = path_deviation(np.array([[0.5, 0.3], [-0.3, 0.4], [2.0, 0.0]]), ref)
    np.testing.assert_allclose(d, [0.3, 0.5, 1.0])
    with pytest.raises(InputError):
        path_deviation(np.zeros((3, 3)), ref)


class _Push:
    """Constant world-frame velocity command."""

    def __init__(self, v):
        self.v = np.array([v[0], v[1], 0.0, 0.0, 0.0, 0.0])

    def reset(self):
        pass

    def act(self, X, rng=None):
        return self.v


def test_episode_counts_contacts_and_time_in_contact():
    L = MazeLayout()
    # straight right from the start at y = 0.4 passes the first gap and hits the second wall
    # (its gap is at 0.6) at x = 0.615 and stays there
    res = run_maze_episode(_Push([0.15, 0.0]), Maze(L, friction=0.5), max_steps=60, dt=0.1)
    first = int(np.ceil((0.615 - 0.08) / 0.015))  # the step that reaches the face
    assert not res.success
    assert res.contacts == 1 and res.contact_steps == 60 - first + 1
    assert res.contact_time == pytest.approx(0.1 * res.contact_steps)
    assert res.path[-1, 0] == pytest.approx(0.615, abs=1e-8)


def test_replay_fails_on_displaced_gaps_under_friction():
    L = MazeLayout()
    ds = maze_demonstrations(L, 5, rng=0)
    rp = ReplayPolicy(ds, dt=0.1, v_max=0.15)
    nominal = run_maze_episode(rp, Maze(L), max_steps=300, reference=ds)
    assert nominal.success
    for off in ([0.06, -0.05], [-0.07, 0.06]):
        res = run_maze_episode(rp, Maze(L.shifted(off)), max_steps=300, reference=ds)
        assert not res.success and res.contact_steps > 100
