"""Sub-commands of the ``heatfields`` CLI, one module each (see :mod:`heatfields.cli`)."""
