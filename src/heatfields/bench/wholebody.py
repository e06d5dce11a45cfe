"""Whole-body ergodic control: Franka control rate (1/2/3 active links, 50^3 grid, N_k=3) and 2D HEDAC steps/s.

The 2D HEDAC baseline is the numpy-vectorised stencil (``backend="numpy"``, the same control
step otherwise); the pure-Python double loop is kept as a second, clearly named record.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import BenchRecord

SUITE = "wholebody"


def naive_explicit_steps(u: np.ndarray, src: np.ndarray, c: float, keep: float, dt: float, n_steps: int) -> np.ndarray:
    """The baseline: the same Neumann explicit step (Eq. 3.1-3.2) as a pure-Python double loop."""
    nx, ny = u.shape
    a = u.tolist()
    s = src.tolist()
    for _ in range(n_steps):
        b = [[0.0] * ny for _ in range(nx)]
        for i in range(nx):
            im, ip = (i - 1 if i > 0 else 0), (i + 1 if i < nx - 1 else nx - 1)
            ai, aim, aip, bi, si = a[i], a[im], a[ip], b[i], s[i]
            for j in range(ny):
                jm, jp = (j - 1 if j > 0 else 0), (j + 1 if j < ny - 1 else ny - 1)
                uc = ai[j]
                bi[j] = keep * uc + c * (aim[j] + aip[j] + ai[jm] + ai[jp] - 4.0 * uc) + dt * si[j]
        a = b
    u[:, :] = np.asarray(a)
    return u


def _rate(step, n: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        step()
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    return n / (time.perf_counter() - t0)


def _hedac_records(quick: bool) -> list[BenchRecord]:
    from ..ergodic.hedac import HEDAC, HEDACAgents
    from ..geometry.grid import Grid

    recs = []
    g = Grid((100, 100), 0.01)
    X = g.centers()
    target = np.exp(-((X - [0.3, 0.6]) ** 2).sum(-1) / 0.02) + np.exp(-((X - [0.7, 0.3]) ** 2).sum(-1) / 0.01)
    start = np.array([[0.5, 0.5], [0.2, 0.2], [0.8, 0.8], [0.5, 0.1]])
    for n_k in (10, 100):
        h = HEDAC(g, target, alpha=(3 * g.dx) ** 2, n_k=n_k)
        agents = HEDACAgents(h, start, speed=g.dx)
        n = (200 if n_k == 10 else 40) if quick else (2000 if n_k == 10 else 300)
        rate = _rate(agents.step, n)
        # numpy-vectorised stencil (same HEDAC step otherwise)
        hn = HEDAC(g, target, alpha=(3 * g.dx) ** 2, n_k=n_k, backend="numpy")
        rate_np = _rate(HEDACAgents(hn, start, speed=g.dx).step, max(n // 10, 5))
        # naive baseline: the same control step with the stencil as a Python loop
        hb = HEDAC(g, target, alpha=(3 * g.dx) ** 2, n_k=n_k)
        ab = HEDACAgents(hb, start, speed=g.dx)
        st = hb._stepper
        c, keep = st.alpha * st.dt / g.dx**2, 1.0 - st.dt * st.decay

        def naive_step():
            hb.deposit(ab.positions)
            naive_explicit_steps(hb.field, hb.source, c, keep, st.dt, n_k)
            grad = hb.gradient(ab.positions)
            nrm = np.linalg.norm(grad, axis=1, keepdims=True)
            ab.positions += ab.speed * np.where(nrm > 0, grad / np.where(nrm > 0, nrm, 1.0), 0.0)
            np.clip(ab.positions, g.origin, g.upper, out=ab.positions)

        rate_naive = _rate(naive_step, 2 if n_k == 100 else 5, warmup=1)
        # the headline record: compiled stepper against the numpy-vectorised stencil
        recs.append(BenchRecord(SUITE, f"hedac2d_100x100_Nk{n_k}_steps_per_s", g.n_cells, rate, "steps/s",
                                baseline=rate_np, higher_is_better=True))
        recs.append(BenchRecord(SUITE, f"hedac2d_100x100_Nk{n_k}_numpy_stencil_vs_python_loop_steps_per_s", g.n_cells,
                                rate_np, "steps/s", baseline=rate_naive, higher_is_better=True))
    return recs


def _franka_records(quick: bool) -> list[BenchRecord]:
    from ..experiments.wholebody import FrankaConfig, franka_config_explorer, franka_setup, sample_franka_configurations

    cfg = FrankaConfig()
    grid, robot, agents = franka_setup(cfg)
    q0 = sample_franka_configurations(robot, grid, 1, np.random.default_rng(0))[0]
    n_agents = sum(len(v) for v in agents.values())
    recs = []
    n = 100 if quick else 400
    for k, active in ((1, ["link7"]), (2, ["link7", "link6"]), (3, ["link7", "link6", "link5"])):
        ex = franka_config_explorer(cfg, grid, robot, agents, q0, active)
        rate = _rate(ex.step, n, warmup=5)
        exb = franka_config_explorer(cfg, grid, robot, agents, q0, active)
        exb.hedac._stepper.backend = "numpy"  # baseline: vectorised-numpy stencil, rest identical
        rate_b = _rate(exb.step, max(n // 4, 10), warmup=2)
        recs.append(BenchRecord(SUITE, f"franka_50cube_Nk3_{k}link_rate", n_agents, rate, "Hz", baseline=rate_b,
                                higher_is_better=True))
    return recs


def run(quick: bool = False, data_dir: Path | None = None) -> list[BenchRecord]:
    """Control rates (higher is better); baselines are measured in this process (see records)."""
    return _franka_records(quick) + _hedac_records(quick)
