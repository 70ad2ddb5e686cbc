"""The compare tests build their clouds with the surface tests' synthetic-cloud helper (tests/surface/synth.py)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "surface"))
