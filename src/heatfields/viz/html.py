"""A self-contained interactive 3-D viewer: one HTML file with plotly.js embedded.

:class:`SceneView` collects what to draw for one object (cloud, keypoints, frame axes,
trajectories); :func:`write_viewer` writes several views into one page. The page loads
nothing from the network: plotly.js is inlined (``include_plotlyjs=True``), MathJax is off,
and the URL literals that the bundle keeps for features we never use (map tiles, geo data
from cdn.plot.ly, the MathJax CDN, Chart Studio) are removed, so the file contains no
external URL at all (only the escaped XML namespace ``http:\\/\\/www.w3.org/2000/svg``,
an identifier that is never fetched); a test checks this. The data shown are also
stored as JSON in ``<script type="application/json" id="heatfields-data">``.

Where plotly.js comes from is the ``plotly`` argument of :func:`write_viewer` and
:func:`write_figure_page`: ``"inline"`` (the default: one offline file, about 4.8 MB),
``"file"`` (one shared ``plotly.min.js`` written once into ``js_dir``, by default the page's
folder, and referenced by a relative path: a tree of pages holds one copy) or ``"cdn"`` (a
script URL of the same plotly.js version; needs a network). ``set_plotly_default(mode,
js_dir)`` changes the default for the pages written afterwards (the CLI's ``--plotly``).
"""

from __future__ import annotations

import html
import json
import re
from dataclasses import dataclass, field

import numpy as np

from .._io import to_jsonable, write_text
from .._validation import as_points

__all__ = ["SceneView", "write_viewer", "write_figure_page", "viewer_html", "external_urls", "set_plotly_default",
           "PLOTLY_MODES"]

PLOTLY_MODES = ("inline", "file", "cdn")
_PLOTLY_DEFAULT: dict = {"mode": "inline", "js_dir": None}
PLOTLY_JS_NAME = "plotly.min.js"

_URL = re.compile(r"(https?):(//)")
_FULL_URL = re.compile(r"https?://([A-Za-z0-9.\-]+)([^\s\"'<>)\\`]*)")
_AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")  # x red, y green, z blue (thesis figures)
_TRAJ_COLORS = ("#111111", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")


def _r(a, nd: int = 5):
    """Rounded nested lists of Python floats (compact JSON numbers instead of plotly's base64
    blobs); non-finite values become None (a gap in plotly)."""
    arr = np.round(np.asarray(a, dtype=np.float64), nd)
    if np.all(np.isfinite(arr)):
        return arr.tolist()
    obj = arr.astype(object)
    obj[~np.isfinite(arr)] = None
    return obj.tolist()


@dataclass
class SceneView:
    """What to draw for one object.

    Attributes:
        name: title of the view.
        points: ``(N, 3)`` cloud [m].
        color: optional ``(N,)`` scalar shown as the point colour (e.g. progress).
        color_label: title of the colour bar (default "progress").
        keypoints: optional ``(K, 3)`` positions.
        frame_origins, frames: optional ``(F, 3)`` and ``(F, 3, 3)``: axes drawn as segments.
        axis_length: length of the drawn axes [m] (default 4% of the bounding-box diagonal).
        trajectories: list of ``(name, (T, 3) positions)``.
        info: small JSON-able dict shown under the plot and stored in the data block.
    """

    name: str
    points: np.ndarray
    color: np.ndarray | None = None
    color_label: str = "progress"
    keypoints: np.ndarray | None = None
    frame_origins: np.ndarray | None = None
    frames: np.ndarray | None = None
    axis_length: float | None = None
    trajectories: list = field(default_factory=list)
    info: dict = field(default_factory=dict)
    max_points: int = 6000

    def traces(self) -> tuple[list, dict]:
        """Plotly ``(data, layout)`` as plain JSON-able dicts (no plotly validation: fast)."""
        P = as_points(self.points, "points")
        sel = np.arange(P.shape[0])
        if sel.size > self.max_points:
            sel = np.linspace(0, P.shape[0] - 1, self.max_points).astype(int)
        diag = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))
        L = self.axis_length or 0.04 * diag
        traces = []
        marker = dict(size=2, color="#555555", opacity=0.7)
        if self.color is not None:
            c = np.asarray(self.color, dtype=np.float64)[sel]
            marker = dict(size=2, color=_r(c, 4), colorscale="Viridis", opacity=0.8, showscale=True,
                          colorbar=dict(title=dict(text=self.color_label), len=0.5))
        traces.append(dict(type="scatter3d", x=_r(P[sel, 0]), y=_r(P[sel, 1]), z=_r(P[sel, 2]), mode="markers",
                           marker=marker, name="point cloud"))
        if self.keypoints is not None and len(self.keypoints):
            K = as_points(self.keypoints, "keypoints")
            traces.append(dict(type="scatter3d", x=_r(K[:, 0]), y=_r(K[:, 1]), z=_r(K[:, 2]), mode="markers",
                               marker=dict(size=6 if K.shape[0] < 20 else 3, color="#1f3fff"), name="keypoints"))
        if self.frames is not None and self.frame_origins is not None:
            O = as_points(self.frame_origins, "frame_origins")
            F = np.asarray(self.frames, dtype=np.float64)
            for a, (lab, col) in enumerate(zip(("x", "y", "z"), _AXIS_COLORS)):
                tip = O + L * F[:, :, a]
                coords = []
                for i in range(3):
                    seg = np.stack([O[:, i], tip[:, i]], axis=1)
                    col_i = [[u, v, None] for u, v in np.round(seg, 5).tolist()]
                    coords.append([v for trip in col_i for v in trip])
                traces.append(dict(type="scatter3d", x=coords[0], y=coords[1], z=coords[2], mode="lines",
                                   line=dict(color=col, width=3), name=f"local {lab}",
                                   visible=True if lab != "y" else "legendonly"))
        for i, (tname, T) in enumerate(self.trajectories):
            T = as_points(T, f"trajectory {tname}")
            traces.append(dict(type="scatter3d", x=_r(T[:, 0]), y=_r(T[:, 1]), z=_r(T[:, 2]), mode="lines",
                               line=dict(color=_TRAJ_COLORS[i % len(_TRAJ_COLORS)], width=5), name=tname))
        layout = dict(
            title=dict(text=self.name), height=640, margin=dict(l=0, r=0, t=40, b=0),
            scene=dict(aspectmode="data", xaxis=dict(title=dict(text="x [m]")), yaxis=dict(title=dict(text="y [m]")),
                       zaxis=dict(title=dict(text="z [m]"))),
            legend=dict(itemsizing="constant"),
        )
        return traces, layout

    def figure(self):
        """The view as a ``plotly.graph_objects.Figure`` (validated; slower than :meth:`traces`)."""
        import plotly.graph_objects as go

        data, layout = self.traces()
        return go.Figure(data=data, layout=layout)

    def data(self) -> dict:
        d = {"name": self.name, "n_points": int(np.asarray(self.points).shape[0]), "info": self.info}
        if self.keypoints is not None:
            d["keypoints"] = _r(self.keypoints)
        d["trajectories"] = {n: {"n_points": int(np.asarray(T).shape[0]), "start": _r(np.asarray(T)[0]),
                                 "end": _r(np.asarray(T)[-1])} for n, T in self.trajectories}
        return d


def _escape_urls(text: str) -> str:
    return _URL.sub(r"\1:\\/\\/", text)


def _neutralise_bundle(js: str) -> str:
    """Remove the URL literals of the plotly.js bundle: every one names a resource of a
    feature these pages never use (map tiles and styles, geo topojson from cdn.plot.ly, the
    MathJax CDN, Chart Studio, licence links in comments) and becomes an empty string; the
    XML namespace identifiers ``http://www.w3.org/...`` (never fetched, needed by
    ``createElementNS``) are kept in the escaped form ``http:\\/\\/www.w3.org/...``, the same
    JavaScript string."""

    def repl(m):
        if m.group(1) == "www.w3.org":
            return _escape_urls(m.group(0))
        return ""

    return _escape_urls(_FULL_URL.sub(repl, js))


def external_urls(text: str) -> list[str]:
    """Every ``http(s)://`` URL literal in ``text`` (an empty list for our viewer pages)."""
    return re.findall(r"https?://[^\s\"'<>)]+", text)


def _show(value) -> str:
    """Human-readable value: numpy scalars and arrays as plain numbers (no ``np.float64(...)``)."""
    from .._io import to_jsonable

    v = to_jsonable(value)
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list) and all(isinstance(x, float) for x in v):
        return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
    return str(v)


def set_plotly_default(mode: str = "inline", js_dir=None) -> None:
    """Where pages written from now on get plotly.js (see the module docstring)."""
    _PLOTLY_DEFAULT["mode"] = _check_mode(mode)
    _PLOTLY_DEFAULT["js_dir"] = js_dir


def _check_mode(mode: str) -> str:
    from ..errors import InputError

    if mode not in PLOTLY_MODES:
        raise InputError(f"plotly must be one of {list(PLOTLY_MODES)}, got {mode!r}")
    return mode


def _plotly_script(page_path, mode: str | None, js_dir) -> str:
    """The ``<script>`` element that loads plotly.js into the page written at ``page_path``."""
    import os
    from pathlib import Path

    from plotly.offline import get_plotlyjs

    mode = _check_mode(_PLOTLY_DEFAULT["mode"] if mode is None else mode)
    if mode == "inline":
        return f"<script type=\"text/javascript\">{_neutralise_bundle(get_plotlyjs())}</script>"
    if mode == "cdn":
        from plotly.offline import get_plotlyjs_version

        return f'<script src="https://cdn.plot.ly/plotly-{get_plotlyjs_version()}.min.js" charset="utf-8"></script>'
    page = Path(page_path)
    folder = Path(js_dir) if js_dir is not None else (
        Path(_PLOTLY_DEFAULT["js_dir"]) if _PLOTLY_DEFAULT["js_dir"] is not None else page.parent)
    js = folder / PLOTLY_JS_NAME
    text = _neutralise_bundle(get_plotlyjs())
    if not js.is_file() or js.stat().st_size != len(text.encode()):
        write_text(js, text)
    rel = os.path.relpath(js, page.parent).replace(os.sep, "/")
    return f'<script src="{html.escape(rel)}" charset="utf-8"></script>'


def _page(title: str, body: str, script: str) -> str:
    head = (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<title>{html.escape(title)}</title>"
        "<style>body{font-family:sans-serif;margin:1.5em;max-width:1100px}section{margin-bottom:2em}"
        ".info{font-size:0.9em;color:#333}</style>"
        f"<script type=\"text/javascript\">window.PlotlyConfig = {{MathJaxConfig: 'local'}};</script>"
    )
    # the script element is added after escaping: a 'cdn' src must stay a plain URL
    return _escape_urls(head) + script + _escape_urls("</head><body>" + body + "</body></html>\n")


def viewer_html(views: list[SceneView], title: str = "heatfields", header: str = "", *,
                plotly_script: str | None = None) -> str:
    """The HTML text of a page showing ``views`` (see :func:`write_viewer`); ``plotly_script``
    replaces the inlined plotly.js (a ``<script src=...>`` element)."""
    config = {"displaylogo": False, "responsive": True, "toImageButtonOptions": {"format": "png"}}
    parts = []
    for i, v in enumerate(views):
        data, layout = v.traces()
        payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
        lay = json.dumps(layout, allow_nan=False).replace("</", "<\\/")
        div = (f'<div id="view{i}" class="plotly-graph-div" style="height:640px;width:100%;"></div>'
               '<script type="text/javascript">'
               f'Plotly.newPlot("view{i}", {payload}, {lay}, {json.dumps(config)});</script>')
        info = "".join(f"<li><b>{html.escape(str(k))}</b>: {html.escape(_show(val))}</li>" for k, val in v.info.items())
        parts.append(f'<section><h2>{html.escape(v.name)}</h2>{div}<ul class="info">{info}</ul></section>')
    page_data = json.dumps(to_jsonable({"title": title, "views": [v.data() for v in views]}))
    page_data = page_data.replace("</", "<\\/")
    body = (f"<h1>{html.escape(title)}</h1>{header}" + "".join(parts)
            + f'<script type="application/json" id="heatfields-data">{page_data}</script>')
    if plotly_script is None:
        plotly_script = _plotly_script(".", "inline", None)
    return _page(title, body, plotly_script)


def write_viewer(path, views: list[SceneView], title: str = "heatfields", header: str = "", *,
                 plotly: str | None = None, js_dir=None):
    """Write an interactive page with one 3-D view per :class:`SceneView` (atomically); returns
    the path. ``plotly``: "inline" | "file" | "cdn" (default: :func:`set_plotly_default`'s,
    initially "inline"); ``js_dir``: the folder of the shared ``plotly.min.js`` in "file" mode."""
    script = _plotly_script(path, plotly, js_dir)
    return write_text(path, viewer_html(views, title=title, header=header, plotly_script=script))


def write_figure_page(path, figure, title: str = "heatfields", *, plotly: str | None = None, js_dir=None):
    """Write a page showing one plotly figure (a ``Figure`` or its dict) with the same plotly.js
    choice as :func:`write_viewer`; returns the path."""
    fig = figure.to_plotly_json() if hasattr(figure, "to_plotly_json") else dict(figure)
    config = {"displaylogo": False, "responsive": True}
    from .._io import to_jsonable

    data = json.dumps(to_jsonable(fig.get("data", [])), separators=(",", ":")).replace("</", "<\\/")
    lay = json.dumps(to_jsonable(fig.get("layout", {}))).replace("</", "<\\/")
    body = (f"<h1>{html.escape(title)}</h1>"
            '<div id="fig0" class="plotly-graph-div" style="height:700px;width:100%;"></div>'
            f'<script type="text/javascript">Plotly.newPlot("fig0", {data}, {lay}, {json.dumps(config)});</script>')
    return write_text(path, _page(title, body, _plotly_script(path, plotly, js_dir)))
