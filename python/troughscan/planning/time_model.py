"""The scan time of a station: set-up plus the scan itself, per resolution and quality.

The Focus3D 120S measures at most 976 000 points/s (datasheet: 122k–976k points/s). Its mirror
sweeps the full vertical half-turn (−62.5°…+90°) for every column whatever the vertical crop, so a
scan at resolution 1/k lasts (full-field grid points) / rate: 11.1 M points at 1/8 (paper Table 2).
Quality q observes each point q times longer: "quadruplicates the scan time" at quality 4 (paper
§3.1; FARO: quality 1x–4x are "different expressions for the observation time"). So

    scan time = full-field points · q / 976 000 pts/s + SCAN_OVERHEAD_S.

Set-up per station (moving, levelling, the scaffold for a high station) is the crew's and not in any
datasheet: :data:`SETUP_S` is assumed, chosen so that the paper's 12 stations (6 on a tripod, 6 on a
scaffold, 1/8, quality 4) take about the hour the paper reports for its campaign (§3.1: "the whole
procedure took about 1 h"): 6·(180 + 76) + 6·(300 + 76) s ≈ 63 min.
"""

from __future__ import annotations

from dataclasses import dataclass

from .._validate import positive
from ..scanner.instrument import Scanner

#: Largest measurement rate of the Focus3D 120S (points/s, datasheet), reached at quality 1.
MEASUREMENT_RATE = 976_000.0
#: Start of a scan: mirror spin-up, compensator and the scan's own bookkeeping (s, assumed).
SCAN_OVERHEAD_S = 30.0
#: Highest scanner centre above the floor a tripod reaches (m); above it a scaffold is needed.
TRIPOD_MAX_HEIGHT = 2.0
#: Set-up time of a station (s, assumed; see the module notes): tripod, scaffold.
SETUP_S = {"tripod": 180.0, "scaffold": 300.0}


@dataclass(frozen=True)
class TimeModel:
    """Time a crew spends at a station (s).

    Attributes
    ----------
    rate : float
        Measurement rate at quality 1 (points/s).
    overhead : float
        Fixed time per scan (s).
    tripod_setup, scaffold_setup : float
        Set-up time of a station on a tripod and on a scaffold (s).
    tripod_max_height : float
        Highest scanner centre above the floor on a tripod (m).
    """

    rate: float = MEASUREMENT_RATE
    overhead: float = SCAN_OVERHEAD_S
    tripod_setup: float = SETUP_S["tripod"]
    scaffold_setup: float = SETUP_S["scaffold"]
    tripod_max_height: float = TRIPOD_MAX_HEIGHT

    def __post_init__(self):
        positive(self.rate, "rate")
        for name in ("overhead", "tripod_setup", "scaffold_setup"):
            positive(getattr(self, name), name, allow_zero=True)
        positive(self.tripod_max_height, "tripod_max_height")

    def scan_seconds(self, scanner: Scanner) -> float:
        """Duration of one scan with ``scanner`` (s): the full-field grid at its resolution, observed
        ``quality`` times, plus the overhead."""
        rows, cols = scanner.full_grid_shape
        return rows * cols * int(scanner.quality) / self.rate + self.overhead

    def mount(self, height) -> str:
        """``"tripod"`` or ``"scaffold"`` for a scanner centre ``height`` m above the floor."""
        return "tripod" if float(height) <= self.tripod_max_height else "scaffold"

    def station_seconds(self, scanner: Scanner, height) -> float:
        """Set-up plus scan at one station ``height`` m above the floor (s)."""
        setup = self.tripod_setup if self.mount(height) == "tripod" else self.scaffold_setup
        return setup + self.scan_seconds(scanner)

    def to_dict(self) -> dict:
        return {
            "rate_points_per_s": self.rate,
            "overhead_s": self.overhead,
            "tripod_setup_s": self.tripod_setup,
            "scaffold_setup_s": self.scaffold_setup,
            "tripod_max_height_m": self.tripod_max_height,
        }
