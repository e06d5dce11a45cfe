"""Visualisation: a self-contained interactive 3-D HTML viewer (plotly.js inlined, no network)
and matplotlib PNG figures."""

from .figures import pyplot
from .html import SceneView, external_urls, viewer_html, write_viewer

__all__ = ["SceneView", "write_viewer", "viewer_html", "external_urls", "pyplot"]
