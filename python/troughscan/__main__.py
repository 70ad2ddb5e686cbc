"""``python -m troughscan``: the command line (same as the ``troughscan`` command)."""

import sys

from .cli import main

sys.exit(main())
