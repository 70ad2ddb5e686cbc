"""The verdict of a measured collector against the tolerances of its study configuration
(:class:`~troughscan.report.config.Tolerances`): pass or fail with the margin, per focus strip and
overall.

Checks (millimetres):

- **RMS deviation** from the reference (the best-fit's signed deviations, Table 5/7): overall from
  ``inspection.json``, and per strip over the analysed points of the inspection's aligned cloud
  within the strip (``|z − z_strip| ≤ width/2``, collector frame) when that cloud is given.
- **|Δx|** of the focus from the design focal length (Table 6): per strip, and overall the worst
  strip.

The margin is ``tolerance − measured``: positive (pass) says how much room is left, negative
(fail) by how much the tolerance is exceeded. A check whose value was not measured (a strip that
could not be fitted, a strip with no analysed point) fails: a verdict never passes what it did
not see.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import Tolerances

__all__ = ["Check", "Verdict", "strip_rms_deviation_mm", "verdict"]


@dataclass(frozen=True)
class Check:
    """One line of the verdict: ``quantity`` at ``where`` (``"overall"`` or ``"strip z = … m"``),
    its measured value and tolerance (mm; ``measured`` None when not measured)."""

    quantity: str
    where: str
    measured: float | None
    tolerance: float

    @property
    def margin(self) -> float | None:
        """``tolerance − measured`` (mm); None when not measured."""
        return None if self.measured is None else self.tolerance - self.measured

    @property
    def passed(self) -> bool:
        """Measured and within the tolerance (``measured ≤ tolerance``)."""
        return self.measured is not None and self.measured <= self.tolerance

    def to_dict(self) -> dict:
        return {
            "quantity": self.quantity,
            "where": self.where,
            "measured_mm": self.measured,
            "tolerance_mm": self.tolerance,
            "margin_mm": self.margin,
            "passed": self.passed,
        }


@dataclass(frozen=True)
class Verdict:
    """Every :class:`Check` and the tolerances they used; :attr:`passed` when all pass."""

    checks: tuple
    tolerances: Tolerances

    @property
    def passed(self) -> bool:
        return bool(self.checks) and all(c.passed for c in self.checks)

    @property
    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.passed]

    def results(self) -> dict:
        """Headline numbers for a manifest's ``results``: ``verdict`` ("pass"/"fail"; "none" when
        there was nothing to check), ``checks``,
        ``failed``, ``smallest_margin_mm`` (None when nothing was measured) and the tolerances."""
        margins = [c.margin for c in self.checks if c.margin is not None]
        return {
            "verdict": "none" if not self.checks else ("pass" if self.passed else "fail"),
            "checks": len(self.checks),
            "failed": len(self.failed),
            "smallest_margin_mm": min(margins) if margins else None,
            "tolerances": self.tolerances.to_dict(),
        }

    def summary(self) -> str:
        """One sentence: PASS or FAIL, the count of checks and the smallest margin."""
        if not self.checks:
            return "No verdict: nothing to check (no inspection or focus results)."
        margins = [c.margin for c in self.checks if c.margin is not None]
        worst = min(margins) if margins else None
        head = "PASS" if self.passed else "FAIL"
        text = f"{head}: {len(self.checks) - len(self.failed)} of {len(self.checks)} checks within tolerance"
        if worst is not None:
            text += f"; smallest margin {worst:+.3f} mm"
        missing = sum(c.measured is None for c in self.checks)
        if missing:
            text += f"; {missing} not measured"
        return text + "."


def _value(v) -> float | None:
    if v is None:
        return None
    v = float(v)
    return None if math.isnan(v) else v


def strip_rms_deviation_mm(points_reference, deviation_m, z_m, width_m: float) -> list[float | None]:
    """RMS (mm) of the finite deviations (m) of the points (collector frame, m) within each strip
    ``|z − z_m| ≤ width_m/2``; None for a strip with no such point."""
    P = np.asarray(points_reference, dtype=np.float64)
    d = np.asarray(deviation_m, dtype=np.float64)
    ok = np.isfinite(d)
    z, d = P[ok, 2], d[ok]
    out = []
    for zs in z_m:
        sel = np.abs(z - float(zs)) <= 0.5 * float(width_m)
        out.append(float(1e3 * np.sqrt(np.mean(d[sel] ** 2))) if sel.any() else None)
    return out


def verdict(
    inspection: dict | None = None,
    focus: dict | None = None,
    tolerances: Tolerances | None = None,
    *,
    strip_rms_mm=None,
) -> Verdict:
    """The checks of an ``inspection.json`` and a ``focus.json`` document (either may be None)
    against ``tolerances`` (default :class:`Tolerances`).

    ``strip_rms_mm``: the RMS deviation of each focus strip in the order of ``focus["strips"]``
    (:func:`strip_rms_deviation_mm`), or None to skip the per-strip RMS checks.
    """
    tol = Tolerances() if tolerances is None else tolerances
    checks = []
    if inspection is not None:
        checks.append(Check("RMS deviation", "overall", _value(inspection.get("rms_mm")), tol.rms_deviation_mm))
    if focus is not None:
        strips = focus.get("strips", [])
        dx = [_value(s.get("delta_x_mm")) for s in strips]
        for k, s in enumerate(strips):
            where = f"strip z = {float(s['z_m']):g} m"
            checks.append(Check("|Δx|", where, None if dx[k] is None else abs(dx[k]), tol.abs_delta_x_mm))
            if strip_rms_mm is not None:
                checks.append(Check("RMS deviation", where, _value(strip_rms_mm[k]), tol.rms_deviation_mm))
        if strips:
            worst = None if any(v is None for v in dx) else max(abs(v) for v in dx)
            checks.append(Check("|Δx|", "overall (worst strip)", worst, tol.abs_delta_x_mm))
    return Verdict(tuple(checks), tol)
