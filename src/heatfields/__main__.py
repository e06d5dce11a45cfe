"""``python -m heatfields ...`` is the same as the ``heatfields`` command."""

import sys

from .cli import main

sys.exit(main())
