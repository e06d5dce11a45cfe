"""Teleoperation in local frames (thesis Sec. 6.3.3, Fig. 6.4B): the axes of a 6-DoF input
device (a space mouse, a keyboard, or a recorded file) are mapped to the local frame of a
diffused orientation field at the tool.

With the local frame ``F = [e1, e2, e3]`` at the tool position ``x`` and an input twist
``(v, w)`` in local coordinates [m/s, rad/s]::

    v_world = F (v + c),   w_world = F w

* input x (``v_1``) slides along the surface towards / away from the goal keypoint while the
  surface distance is held;
* input z (``v_3``) approaches / retreats: it moves the commanded distance
  ``d_cmd <- max(d_cmd + v_3 dt, min_distance)``;
* input y (``v_2``) slides sideways keeping both the surface distance and the progress.

The correction ``c`` is a distance servo along local z, ``c_3 = gain (d_cmd - d(x)) / dt``
(``d`` the exact signed distance), and, while the x input is zero, a progress servo along
local x, ``c_1 = gain (s_hold - s(x)) / (|grad s| dt)`` (``s`` the smoothed progress of
:class:`~heatfields.tasks.smooth.SmoothedSurface`), both clipped to ``max_correction`` [m/s].
The desired tool orientation is the local frame itself (the tool stays aligned with the
surface and the task direction).

Recorded inputs are CSV (header ``t,vx,vy,vz[,wx,wy,wz]``) or JSON
(``[{"t": 0.0, "twist": [vx, vy, vz, wx, wy, wz]}, ...]`` or ``{"twists": [...]}``), held
(zero-order) from one sample to the next.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validation import as_finite_array, as_rng, check_int, check_nonnegative, check_positive
from ..errors import FileFormatError, InputError
from .smooth import SmoothedSurface

__all__ = ["map_twist", "TeleopTrajectory", "teleoperate", "load_twists", "resample_twists", "save_twists"]


def _as_twists(twist, n: int | None = None) -> np.ndarray:
    T = np.asarray(twist, dtype=np.float64)
    if T.ndim == 1:
        T = T[None, :]
    if T.ndim != 2 or T.shape[1] not in (3, 6):
        raise InputError(f"twists must have shape (6,), (Q, 6) or (Q, 3) (linear only), got {np.shape(twist)}")
    if not np.all(np.isfinite(T)):
        raise InputError("twists must be finite")
    if T.shape[1] == 3:
        T = np.hstack([T, np.zeros_like(T)])
    if n is not None and T.shape[0] not in (1, n):
        raise InputError(f"got {T.shape[0]} twists for {n} positions")
    return T


def map_twist(field, x, twist_local, *, hold_distance=None, gain: float = 0.5, dt: float = 0.02,
              max_correction: float | None = None, n_walks: int = 128, rng=None) -> np.ndarray:
    """World twists ``(Q, 6)`` [m/s, rad/s] for local input twists at tool positions ``x``.

    Args:
        field: an :class:`~heatfields.fields.OrientationField` or
            :class:`~heatfields.fields.FieldScene`.
        x: ``(3,)`` or ``(Q, 3)`` tool positions [m].
        twist_local: ``(6,)`` or ``(Q, 6)`` input ``(vx, vy, vz, wx, wy, wz)`` in the local frame
            (``(Q, 3)``: linear only).
        hold_distance: ``None`` (plain mapping ``v_world = F v``) or the commanded surface
            distance [m] (scalar or ``(Q,)``): adds the z servo ``gain (d_cmd - d) / dt``.
        gain, dt: servo gain (dimensionless, in (0, 1]) and control period [s].
        max_correction: clip of the servo velocity [m/s] (default: unlimited).
    """
    X = np.atleast_2d(as_finite_array(x, "x"))
    if X.shape[1] != 3:
        raise InputError(f"x must have shape (3,) or (Q, 3), got {np.shape(x)}")
    T = _as_twists(twist_local, X.shape[0])
    T = np.broadcast_to(T, (X.shape[0], 6))
    q = field.query(X, n_walks=n_walks, rng=rng)
    v = T[:, :3].copy()
    if hold_distance is not None:
        dt = check_positive(dt, "dt")
        c = check_positive(gain, "gain") * (np.asarray(hold_distance, dtype=np.float64) - q.distance) / dt
        if max_correction is not None:
            c = np.clip(c, -max_correction, max_correction)
        v[:, 2] = v[:, 2] + c
    F = q.frames
    return np.hstack([np.einsum("qij,qj->qi", F, v), np.einsum("qij,qj->qi", F, T[:, 3:])])


@dataclass
class TeleopTrajectory:
    """A teleoperated run.

    Attributes:
        times: ``(T,)`` control times [s].
        positions: ``(T + 1, 3)`` tool positions [m].
        frames: ``(T, 3, 3)`` local frames = desired tool orientations.
        inputs: ``(T, 6)`` local input twists.
        world_twists: ``(T, 6)`` commanded world twists.
        distance: ``(T,)`` exact signed surface distance at each step [m].
        commanded_distance: ``(T,)`` the distance held at each step [m].
        progress: ``(T,)`` smoothed progress at each step.
        dt: control period [s]; elapsed: wall time [s].
    """

    times: np.ndarray
    positions: np.ndarray
    frames: np.ndarray
    inputs: np.ndarray
    world_twists: np.ndarray
    distance: np.ndarray
    commanded_distance: np.ndarray
    progress: np.ndarray
    dt: float
    elapsed: float

    @property
    def n_steps(self) -> int:
        return int(self.inputs.shape[0])

    def mask(self, axis: str, deadband: float = 1e-12) -> np.ndarray:
        """Steps where only the given input axis ('x', 'y' or 'z') is active (linear part)."""
        i = "xyz".index(axis)
        act = np.abs(self.inputs[:, :3]) > deadband
        return act[:, i] & (act.sum(axis=1) == 1)

    def summary(self, settle: int = 3) -> dict:
        """Distance-tracking errors [m] during x-only and y-only input (the first ``settle``
        steps after each switch of the input axis left out), progress change during y input,
        path length."""
        path = float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())
        out: dict = {"n_steps": self.n_steps, "path_length_m": path}
        err = self.distance - self.commanded_distance
        for ax in ("x", "y"):
            m = self.mask(ax)
            keep = m.copy()
            for s in range(1, settle + 1):
                keep[s:] &= m[:-s]
            keep[:settle] &= False
            if np.any(keep):
                out[f"{ax}_distance_max_abs_m"] = float(np.abs(err[keep]).max())
                out[f"{ax}_distance_rmse_m"] = float(np.sqrt(np.mean(err[keep] ** 2)))
                out[f"{ax}_steps"] = int(keep.sum())
            if ax == "y" and np.any(m):
                segs = np.split(np.flatnonzero(m), np.flatnonzero(np.diff(np.flatnonzero(m)) > 1) + 1)
                out["y_progress_drift_max"] = float(max(abs(self.progress[s[-1]] - self.progress[s[0]]) for s in segs))
        return out


def teleoperate(field, x0, inputs, *, dt: float = 0.02, gain: float = 0.5, hold_progress: bool = True,
                min_distance: float = 0.0, max_correction: float = 0.2, deadband: float = 1e-9,
                n_walks: int = 128, rng=None, surface: SmoothedSurface | None = None) -> TeleopTrajectory:
    """Run a sequence of local input twists in closed loop on ``field`` from ``x0``.

    Args:
        field: an :class:`~heatfields.fields.OrientationField` (a scene of one surface).
        x0: ``(3,)`` start position [m].
        inputs: ``(T, 6)`` local input twists, one per control step (see :func:`resample_twists`).
        dt: control period [s].
        gain: servo gain in (0, 1].
        hold_progress: servo the progress while the x input is zero (y input keeps it).
        min_distance: the z input cannot command a distance below this [m].
        max_correction: clip of each servo velocity [m/s].
        deadband: inputs below this magnitude count as zero.
        n_walks: walks per frame query; rng: seed or Generator.
        surface: a prebuilt :class:`SmoothedSurface` of ``field`` (built if None).
    """
    x = as_finite_array(x0, "x0", shape=(3,)).copy()
    U = _as_twists(inputs)
    dt = check_positive(dt, "dt")
    gain = check_positive(gain, "gain")
    if gain > 1:
        raise InputError(f"gain must be in (0, 1] (a larger servo gain overshoots), got {gain}")
    min_distance = check_nonnegative(min_distance, "min_distance")
    gen = as_rng(rng)
    surf = SmoothedSurface(field) if surface is None else surface
    n = check_int(U.shape[0], "number of inputs", minimum=1)
    P = [x.copy()]
    Fs, W, D, C, S = [], [], [], [], []
    t0 = time.perf_counter()
    q = field.query(x[None, :], n_walks=n_walks, rng=gen)
    d_cmd = max(float(q.distance[0]), min_distance)
    s_hold = None
    for t in range(n):
        F = q.frames[0]
        d = float(q.distance[0])
        _, _, s_arr, g_arr = surf(x[None, :])
        s, gs = float(s_arr[0]), g_arr[0]
        u = U[t]
        v = np.where(np.abs(u[:3]) > deadband, u[:3], 0.0)
        d_cmd = max(d_cmd + v[2] * dt, min_distance)
        c = np.zeros(3)
        c[2] = np.clip(gain * (d_cmd - d) / dt, -max_correction, max_correction)
        if v[0] != 0.0 or not hold_progress:
            s_hold = None
        else:
            if s_hold is None:
                s_hold = s
            slope = float(np.linalg.norm(gs))
            if slope > 0:
                c[0] = np.clip(gain * (s_hold - s) / (slope * dt), -max_correction, max_correction)
        vw = F @ (v + c)
        ww = F @ u[3:]
        Fs.append(F)
        W.append(np.concatenate([vw, ww]))
        D.append(d)
        C.append(d_cmd)
        S.append(s)
        x = x + dt * vw
        P.append(x.copy())
        q = field.query(x[None, :], n_walks=n_walks, rng=gen)
    return TeleopTrajectory(
        times=dt * np.arange(n), positions=np.asarray(P), frames=np.asarray(Fs), inputs=U,
        world_twists=np.asarray(W), distance=np.asarray(D), commanded_distance=np.asarray(C),
        progress=np.asarray(S), dt=dt, elapsed=time.perf_counter() - t0,
    )


# ---------------------------------------------------------------------------- input files
_CSV_COLS = ("vx", "vy", "vz", "wx", "wy", "wz")


def load_twists(path) -> tuple[np.ndarray, np.ndarray]:
    """``(t (K,) [s], twists (K, 6))`` from a recorded input file (CSV or JSON, module doc)."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"input file {p}: no such file")
    try:
        if p.suffix.lower() == ".json":
            data = json.loads(p.read_text())
            rows = data.get("twists") if isinstance(data, dict) else data
            if not isinstance(rows, list) or not rows:
                raise FileFormatError(f"{p}: expected a list of {{'t': ..., 'twist': [...]}} or {{'twists': [...]}}")
            t = np.array([float(r["t"]) for r in rows])
            tw = [list(map(float, r["twist"])) for r in rows]
            if any(len(v) not in (3, 6) for v in tw):
                raise FileFormatError(f"{p}: each twist needs 3 or 6 numbers")
            V = np.array([v + [0.0] * (6 - len(v)) for v in tw])
        elif p.suffix.lower() in (".csv", ".txt"):
            with p.open(newline="") as fh:
                reader = csv.DictReader(fh)
                cols = [c.strip() for c in (reader.fieldnames or [])]
                need = ["t", "vx", "vy", "vz"]
                if any(c not in cols for c in need):
                    raise FileFormatError(f"{p}: CSV header must contain t,vx,vy,vz (optionally wx,wy,wz), got {cols}")
                rows = [{k.strip(): v for k, v in r.items()} for r in reader]
            if not rows:
                raise FileFormatError(f"{p}: no rows")
            t = np.array([float(r["t"]) for r in rows])
            V = np.array([[float(r[c]) if c in r and r[c] not in (None, "") else 0.0 for c in _CSV_COLS] for r in rows])
        else:
            raise FileFormatError(f"{p}: recorded inputs must be .csv or .json, got {p.suffix!r}")
    except (KeyError, ValueError, TypeError) as e:
        raise FileFormatError(f"{p}: cannot read recorded twists ({e})") from None
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(V))):
        raise FileFormatError(f"{p}: times and twists must be finite")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise FileFormatError(f"{p}: times must increase strictly")
    return t, V


def save_twists(path, t, twists) -> Path:
    """Write a recorded input file (CSV or JSON by suffix) readable by :func:`load_twists`."""
    from .._io import write_json, write_text

    t = as_finite_array(t, "t").ravel()
    V = _as_twists(twists)
    if V.shape[0] != t.size:
        raise InputError(f"got {t.size} times and {V.shape[0]} twists")
    p = Path(path)
    if p.suffix.lower() == ".json":
        return write_json(p, [{"t": float(a), "twist": v.tolist()} for a, v in zip(t, V)])
    lines = ["t," + ",".join(_CSV_COLS)] + [",".join(repr(float(z)) for z in (a, *v)) for a, v in zip(t, V)]
    return write_text(p, "\n".join(lines) + "\n")


def resample_twists(t, twists, dt: float, duration: float | None = None) -> np.ndarray:
    """``(T, 6)`` inputs at the control period ``dt`` [s] (zero-order hold of the samples;
    steps before the first sample are zero) up to ``duration`` (default: last time + dt)."""
    t = as_finite_array(t, "t").ravel()
    V = _as_twists(twists)
    dt = check_positive(dt, "dt")
    end = float(t[-1]) + dt if duration is None else check_positive(duration, "duration")
    n = max(int(round(end / dt)), 1)
    tc = dt * np.arange(n)
    j = np.searchsorted(t, tc + 1e-12 * dt, side="right") - 1
    out = np.where((j >= 0)[:, None], V[np.clip(j, 0, None)], 0.0)
    return out
