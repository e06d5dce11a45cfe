"""Matplotlib figures for orientation fields and their experiments (PNG through
:func:`heatfields._io.save_figure`). The non-interactive Agg backend is selected on import of
a figure function (:func:`pyplot`), so they work without a display."""

from __future__ import annotations

import numpy as np

__all__ = [
    "pyplot",
    "field_figure",
    "deviation_maps_figure",
    "errorbar_figure",
    "action_stats_figure",
]

_AXIS = ("#d62728", "#2ca02c", "#1f77b4")


def pyplot():
    """``matplotlib.pyplot``, with the non-interactive Agg backend selected when pyplot was not
    imported yet (a running session keeps its backend), so figures work without a display.
    Every figure in heatfields gets pyplot through this function."""
    import sys

    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:  # do not switch the backend of a running session
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _equal_3d(ax, P):
    c = 0.5 * (P.max(axis=0) + P.min(axis=0))
    r = 0.5 * float((P.max(axis=0) - P.min(axis=0)).max())
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)


def field_figure(points, frames=None, origins=None, *, color=None, keypoints=None, trajectories=(), title: str = "",
                 axis_length: float | None = None, axes=(0,), view=(20, -60), max_frames: int = 400,
                 keypoint_label: str = "keypoints"):
    """3-D view of a cloud ``(N, 3)`` with local axes (``axes``: 0 = x red, 1 = y green,
    2 = z blue) of ``frames`` ``(F, 3, 3)`` drawn at ``origins`` ``(F, 3)`` (default: frames
    are per cloud point, ``max_frames`` of them evenly subsampled) and trajectories
    ``[(name, (T, 3)), ...]``."""
    plt = pyplot()
    P = np.asarray(points, dtype=np.float64)
    fig = plt.figure(figsize=(6.4, 5.6))
    ax = fig.add_subplot(111, projection="3d")
    sel = np.linspace(0, P.shape[0] - 1, min(P.shape[0], 4000)).astype(int)
    c = None if color is None else np.asarray(color)[sel]
    ax.scatter(P[sel, 0], P[sel, 1], P[sel, 2], s=1.0, c="0.35" if c is None else c, cmap="viridis", alpha=0.5,
               depthshade=False)
    diag = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))
    L = axis_length or 0.05 * diag
    if frames is not None:
        F = np.asarray(frames)
        O = P if origins is None else np.asarray(origins, dtype=np.float64)
        if O.shape[0] != F.shape[0]:
            raise ValueError(f"frames {F.shape} and origins {O.shape} must have the same length")
        idx = np.linspace(0, F.shape[0] - 1, min(F.shape[0], max_frames)).astype(int)
        O, Fi = O[idx], F[idx]
        for a in axes:
            ax.quiver(O[:, 0], O[:, 1], O[:, 2], Fi[:, 0, a], Fi[:, 1, a], Fi[:, 2, a], length=L, color=_AXIS[a],
                      linewidth=0.8, arrow_length_ratio=0.3, normalize=True)
    if keypoints is not None and len(keypoints):
        K = np.atleast_2d(np.asarray(keypoints))
        ax.scatter(K[:, 0], K[:, 1], K[:, 2], s=40 if K.shape[0] < 20 else 6, c="#1f3fff", depthshade=False,
                   label=keypoint_label)
    for i, (name, T) in enumerate(trajectories):
        T = np.asarray(T)
        ax.plot(T[:, 0], T[:, 1], T[:, 2], lw=1.5, color=("k", "#ff7f0e", "#9467bd", "#8c564b")[i % 4], label=name)
    _equal_3d(ax, P)
    ax.view_init(*view)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    if title:
        ax.set_title(title)
    if trajectories or keypoints is not None:
        ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig


def deviation_maps_figure(maps: dict, extent=None, title: str = "", vmax: float | None = None):
    """Side-by-side heat maps of per-grid-point neighbour deviation [deg] (Fig. B.5 ii)."""
    plt = pyplot()
    n = len(maps)
    fig, axs = plt.subplots(1, n, figsize=(3.6 * n, 3.4), squeeze=False)
    vals = [np.asarray(v, dtype=float) for v in maps.values()]
    top = vmax if vmax is not None else max(float(np.nanpercentile(v, 99)) for v in vals)
    im = None
    for ax, (name, v) in zip(axs[0], maps.items()):
        im = ax.imshow(np.asarray(v, dtype=float), origin="lower", cmap="magma", vmin=0, vmax=top, extent=extent)
        ax.set_title(name, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    if im is not None:
        fig.colorbar(im, ax=axs[0].tolist(), shrink=0.8, label="neighbour angle [deg]")
    if title:
        fig.suptitle(title)
    return fig


def errorbar_figure(x, series: dict, xlabel: str = "", ylabel: str = "", title: str = "", logx: bool = True):
    """``series``: name -> (mean (K,), std (K,)) over the x values (Fig. 6.5 C-E i)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    for name, (m, s) in series.items():
        ax.errorbar(x, m, yerr=s, marker="o", capsize=3, label=name)
    if logx:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def action_stats_figure(t, stats: dict, title: str = ""):
    """Mean +- std of action components over time per representation (Fig. 6.3 C/D):
    ``stats``: name -> (mean (T, 3), std (T, 3))."""
    plt = pyplot()
    n = len(stats)
    fig, axs = plt.subplots(3, n, figsize=(2.6 * n, 5.6), sharex=True, squeeze=False)
    for j, (name, (m, s)) in enumerate(stats.items()):
        for i in range(3):
            ax = axs[i, j]
            ax.plot(t, m[:, i], color=_AXIS[i], lw=1)
            ax.fill_between(t, m[:, i] - s[:, i], m[:, i] + s[:, i], color=_AXIS[i], alpha=0.25, lw=0)
            ax.set_ylim(-1.6, 1.6)
            if i == 0:
                ax.set_title(name, fontsize=9)
            if j == 0:
                ax.set_ylabel(("v1", "v2", "v3")[i])
    for ax in axs[-1]:
        ax.set_xlabel("normalised time")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
