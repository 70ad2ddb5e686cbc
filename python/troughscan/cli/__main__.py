"""``python -m troughscan.cli``: the command line."""

import sys

from . import main

sys.exit(main())
