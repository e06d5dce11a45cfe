"""A self-contained report page: sections of text, 3-D views and 2-D plots, one plotly.js.

:func:`write_viewer` (:mod:`heatfields.viz.html`) writes one list of 3-D
:class:`~heatfields.viz.html.SceneView` s. A report such as ``heatfields demo`` needs more:
several *sections*, each with a short explanation (HTML), 3-D views and 2-D plots (curves,
heat maps, a maze). :class:`PlotView` is a 2-D (or any) plotly figure given as plain JSON
dicts, :class:`PageSection` groups views under a heading and :func:`write_page` writes them
all into one page with a single inlined copy of plotly.js, neutralised exactly as the viewer's
(no external URL; a test checks it with :func:`~heatfields.viz.html.external_urls`). The
data shown are also stored as JSON in ``<script type="application/json" id="heatfields-data">``.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass, field

from .._io import to_jsonable, write_text
from .html import SceneView, _escape_urls, _neutralise_bundle, _r, _show

__all__ = ["PlotView", "PageSection", "page_html", "write_page", "line_trace", "rounded"]

_CONFIG = {"displaylogo": False, "responsive": True, "toImageButtonOptions": {"format": "png"}}
_STATUS_STYLE = {"ok": "color:#1a7f37", "failed": "color:#cf222e;font-weight:bold"}


def rounded(a, nd: int = 5):
    """``a`` as nested lists of Python floats rounded to ``nd`` decimals (non-finite -> None, a gap)."""
    return _r(a, nd)


def line_trace(x, y, name: str, *, color: str | None = None, width: float = 2.0, dash: str | None = None,
               mode: str = "lines", **extra) -> dict:
    """A plotly ``scatter`` trace dict of the curve ``y(x)`` (both ``(T,)``)."""
    line: dict = {"width": width}
    if color is not None:
        line["color"] = color
    if dash is not None:
        line["dash"] = dash
    return dict(type="scatter", x=_r(x), y=_r(y), mode=mode, name=name, line=line, **extra)


@dataclass
class PlotView:
    """One plotly figure given as plain JSON-able dicts (no plotly validation: fast).

    Attributes:
        name: title of the view.
        data: plotly traces (e.g. :func:`line_trace`, ``{"type": "heatmap", ...}``).
        layout: plotly layout (axis titles, shapes, ...); the title defaults to ``name``.
        info: small JSON-able dict shown under the plot and stored in the data block.
        height: pixels.
    """

    name: str
    data: list
    layout: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    height: int = 420

    def traces(self) -> tuple[list, dict]:
        lay = {"title": {"text": self.name}, "height": self.height, "margin": dict(l=60, r=20, t=50, b=50),
               "legend": {"itemsizing": "constant"}, **self.layout}
        return list(self.data), lay

    def summary(self) -> dict:
        return {"name": self.name, "kind": "plot", "traces": [str(t.get("name", "")) for t in self.data],
                "info": self.info}


@dataclass
class PageSection:
    """A heading, an explanation and views (:class:`PlotView` or :class:`~heatfields.viz.html.SceneView`).

    Attributes:
        key: short identifier (the anchor ``#key``).
        title: heading.
        text: explanation as trusted HTML (written by the library, not user input).
        views: the figures, in order.
        status: "ok", "failed" or "" (shown beside the heading).
        info: JSON-able dict stored in the data block.
    """

    key: str
    title: str
    text: str = ""
    views: list = field(default_factory=list)
    status: str = ""
    info: dict = field(default_factory=dict)


def _view_summary(v) -> dict:
    if isinstance(v, SceneView):
        return {**v.data(), "kind": "scene"}
    return v.summary()


def _view_html(div_id: str, v) -> str:
    data, layout = v.traces()
    height = int(layout.get("height", 640))
    payload = json.dumps(to_jsonable(data), separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    lay = json.dumps(to_jsonable(layout), allow_nan=False).replace("</", "<\\/")
    info = "".join(f"<li><b>{html.escape(str(k))}</b>: {html.escape(_show(val))}</li>" for k, val in v.info.items())
    return (f'<div id="{div_id}" class="plotly-graph-div" style="height:{height}px;width:100%;"></div>'
            '<script type="text/javascript">'
            f'Plotly.newPlot("{div_id}", {payload}, {lay}, {json.dumps(_CONFIG)});</script>'
            f'<ul class="info">{info}</ul>')


def page_html(sections: list[PageSection], title: str = "heatfields", header: str = "") -> str:
    """The HTML text of a page showing ``sections`` (see :func:`write_page`)."""
    from plotly.offline import get_plotlyjs

    toc, parts = [], []
    k = 0
    for s in sections:
        st = (f' <span class="status" style="{_STATUS_STYLE.get(s.status, "")}">[{html.escape(s.status)}]</span>'
              if s.status else "")
        toc.append(f'<li><a href="#{html.escape(s.key)}">{html.escape(s.title)}</a>{st}</li>')
        views = []
        for v in s.views:
            views.append(f"<h3>{html.escape(v.name)}</h3>" + _view_html(f"view{k}", v))
            k += 1
        parts.append(f'<section id="{html.escape(s.key)}"><h2>{html.escape(s.title)}{st}</h2>'
                     f'<div class="text">{s.text}</div>{"".join(views)}</section>')
    page_data = json.dumps(to_jsonable({
        "title": title,
        "sections": [{"key": s.key, "title": s.title, "status": s.status, "info": s.info,
                      "views": [_view_summary(v) for v in s.views]} for s in sections],
    }), allow_nan=False).replace("</", "<\\/")
    js = _neutralise_bundle(get_plotlyjs())
    page = (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<title>{html.escape(title)}</title>"
        "<style>body{font-family:sans-serif;margin:1.5em;max-width:1150px}section{margin-bottom:2.5em;"
        "border-top:1px solid #ccc}.info{font-size:0.9em;color:#333}.text{max-width:60em;line-height:1.4}"
        "table.checks{border-collapse:collapse;font-size:0.9em}table.checks td,table.checks th"
        "{border:1px solid #ddd;padding:2px 6px}</style>"
        "<script type=\"text/javascript\">window.PlotlyConfig = {MathJaxConfig: 'local'};</script>"
        f"<script type=\"text/javascript\">{js}</script></head><body>"
        f"<h1>{html.escape(title)}</h1>{header}<ul class=\"toc\">{''.join(toc)}</ul>"
        + "".join(parts)
        + f'<script type="application/json" id="heatfields-data">{page_data}</script>'
        "</body></html>\n"
    )
    return _escape_urls(page)


def write_page(path, sections: list[PageSection], title: str = "heatfields", header: str = ""):
    """Write one self-contained page (one inlined plotly.js, no external URL) with the
    ``sections`` (atomically); returns the path."""
    return write_text(path, page_html(sections, title=title, header=header))

