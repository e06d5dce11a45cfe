"""Sub-commands of the ``heatfields`` CLI, one module each (see :mod:`heatfields.cli`).

Modules whose name starts with ``_`` are shared helpers, not commands; what the CLI itself
uses of them is re-exported here (the run-folder contract and the argument types).
"""

from ._args import nonneg_int
from ._runtime import Captured, RunFolder, check_output_file, manifest

__all__ = ["Captured", "RunFolder", "check_output_file", "manifest", "nonneg_int"]
