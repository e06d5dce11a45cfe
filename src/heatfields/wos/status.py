"""Walk status codes, as stored in the ``status`` arrays of walks (``return_walks=True``)."""

from __future__ import annotations

from enum import IntEnum

__all__ = ["WalkStatus"]


class WalkStatus(IntEnum):
    """State of one walk: ``ALIVE`` (still moving), ``TERMINATED`` (reached a boundary's
    epsilon-shell: it carries that boundary's data), ``ESCAPED`` (left for infinity in an
    unbounded scene) or ``CAPPED`` (stopped at the step cap). Compare status arrays directly,
    e.g. ``walks["status"] == WalkStatus.TERMINATED``."""

    ALIVE = 0
    TERMINATED = 1
    ESCAPED = 2
    CAPPED = 3
