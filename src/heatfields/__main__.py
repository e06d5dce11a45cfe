"""``python -m heatfields ...`` is the same as the ``heatfields`` command."""

from .cli import run

run()
