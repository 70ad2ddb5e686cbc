"""Scan planning (issue 18): the fewest stations for the coverage and accuracy asked, before going to site.

:func:`plan_stations` → :class:`StationPlan` (stations with ``T_world_scan``, coverage, σ
statistics, time, pair pose-Hessian eigenvalues; :meth:`StationPlan.to_campaign`);
:func:`assess_stations` predicts any station set (the paper's 12) the same way. The steps, one per
module: candidates, elements, visibility, noise, bias (the specular bias of each strip's Δx),
pose_hessian, selection, time_model; outputs writes ``plan.json``, the top-view figure and the
campaign JSON. ``troughscan plan`` runs it.
"""

from .candidates import Candidates, floor_grid, from_positions
from .elements import SurfaceElements
from .plan import PlannedStation, StationPlan, assess_stations, plan_stations
from .selection import Assessment, PlanGoals
from .time_model import TimeModel

__all__ = [
    "Assessment",
    "Candidates",
    "PlanGoals",
    "PlannedStation",
    "StationPlan",
    "SurfaceElements",
    "TimeModel",
    "assess_stations",
    "floor_grid",
    "from_positions",
    "plan_stations",
]
