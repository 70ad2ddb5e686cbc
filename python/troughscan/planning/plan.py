"""Scan planning: choose the stations before going to site (:func:`plan_stations`).

The paper's crew placed 12 stations by experience (§3.1). A plan instead predicts, for every
candidate position, what its scan would see of the scene the simulator casts against — which rear
face, rib and room elements, at what range and incidence, with how many points and what noise —
and selects the fewest stations (then the shortest time) that cover the rear face twice within
60° incidence, keep the merged cloud's noise below a bound, keep the specular bias of every
strip's Δx below a bound and its noise σ within a budget (by default the largest the paper's
stations give: the plan's Δx is then as precise in millimetres) and register with no weak direction:

1. the scene meshed at the element size, and its elements (:mod:`.elements`);
2. the candidates: a floor grid at the tripod and scaffold heights, or the user's (:mod:`.candidates`);
3. their visibility by ray casting, with points, noise and specular bias per element (:mod:`.visibility`,
   :mod:`.noise`, :mod:`.bias`);
4. the selection (:mod:`.selection`) with the registration check (:mod:`.pose_hessian`);
5. the plan: stations, coverage, σ statistics, time (:mod:`.time_model`), pair Hessians.

:func:`assess_stations` evaluates any station set (the paper's 12) with the same predictor.
Frames: collector/world (x optical axis, y up, z along; metres); poses ``T_world_scan``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..collector.model import Collector
from ..errors import InputError
from ..geometry.mesh import MeshIndex, TriangleMesh
from ..scanner.campaign import Campaign, PoseError, Station, level_pose
from ..scanner.instrument import Scanner
from .bias import station_bias, strip_delta_x
from .candidates import CLEARANCE, GRID_SPACING, PAPER_HEIGHTS, Candidates, floor_grid, from_positions
from .elements import SurfaceElements
from .selection import Assessment, PlanGoals, SelectionProblem, select_stations
from .time_model import TimeModel
from .visibility import Visibility, visibility

#: Default element size (m): the scene is meshed at this spacing (across, along) for the plan.
ELEMENT_SIZE = (0.1, 0.1)
#: Where the default strip-σ goal comes from (``PlanGoals.strip_sigma_from``).
REFERENCE_PHRASE = "the largest predicted strip Δx σ of the paper's 12 stations"


@dataclass(frozen=True)
class PlannedStation:
    """One station of a plan.

    Attributes
    ----------
    name : str
    T_world_scan : (4, 4) float64
        Upright, level pose (heading 0) at the scanner centre (m).
    height : float
        Scanner centre above the floor (m).
    mount : str
        ``"tripod"`` or ``"scaffold"``.
    seconds : float
        Set-up plus scan (s).
    rear_area_good : float
        Rear-face area it sees within the incidence goal (m²).
    """

    name: str
    T_world_scan: np.ndarray
    height: float
    mount: str
    seconds: float
    rear_area_good: float

    @property
    def origin(self) -> np.ndarray:
        return self.T_world_scan[:3, 3].copy()

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "origin_m": self.origin.tolist(),
            "height_m": self.height,
            "mount": self.mount,
            "seconds": self.seconds,
            "rear_area_within_incidence_m2": self.rear_area_good,
            "T_world_scan": self.T_world_scan.tolist(),
        }


@dataclass
class StationPlan:
    """A station set and what it is predicted to deliver.

    Attributes
    ----------
    stations : list of PlannedStation
        For a plan the registration reference is the second (``scan_02``, index 1: the default
        reference scan of ``register_scans`` and ``troughscan run``).
    assessment : Assessment
        Coverage, σ coverage and registration components.
    goals : PlanGoals
    scanner : Scanner
    collector : Collector
    time_model : TimeModel
    elements : SurfaceElements
    views : (E,) int64
        Stations seeing each element within the incidence goal.
    sigma_merged, sigma_mean : (E,) float64
        Merged-cloud spread and σ of the element mean (m); NaN where unseen.
    station_good : (S, R) bool
        Each station sees each rear element (``elements.rear`` order) within the incidence goal.
    bias_merged : (E,) float64
        Predicted specular bias of the merged cloud per element (m, along the normal into the
        material; :func:`~.bias.merged_bias`); NaN where unseen.
    strip_bias, strip_sigma : (T,) float64
        Predicted specular bias and noise σ of the goal strips' Δx (m; ``goals.strip_z``).
    pairs : list of dict
        Per pair of stations: overlap, scaled pose-Hessian eigenvalues, λ_min/λ_max, link.
    candidates : int
        Candidates considered (clear of obstacles and seeing the rear face).
    """

    stations: list
    assessment: Assessment
    goals: PlanGoals
    scanner: Scanner
    collector: Collector
    time_model: TimeModel
    elements: SurfaceElements
    views: np.ndarray
    sigma_merged: np.ndarray
    sigma_mean: np.ndarray
    station_good: np.ndarray
    bias_merged: np.ndarray
    strip_bias: np.ndarray
    strip_sigma: np.ndarray
    pairs: list = field(default_factory=list)
    candidates: int = 0

    def __len__(self) -> int:
        return len(self.stations)

    @property
    def seconds(self) -> float:
        """Total set-up and scan time (s)."""
        return float(sum(s.seconds for s in self.stations))

    def sigma_statistics(self) -> dict:
        """Area-weighted statistics of the merged σ over the covered rear face (mm)."""
        rear = self.elements.rear & (self.views >= self.goals.views)
        return {
            "merged_sigma_mm": _weighted_stats(self.sigma_merged[rear], self.elements.area[rear]),
            "mean_sigma_mm": _weighted_stats(self.sigma_mean[rear], self.elements.area[rear]),
            "merged_bias_mm": _weighted_stats(self.bias_merged[rear], self.elements.area[rear]),
        }

    def strips(self) -> list[dict]:
        """The goal strips' predicted Δx specular bias and noise σ (mm), and whether the σ is within
        ``goals.max_strip_sigma`` (None without that goal)."""
        goal = self.goals.max_strip_sigma
        return [
            {
                "z_m": z,
                "delta_x_bias_mm": None if not np.isfinite(b) else float(b * 1e3),
                "delta_x_sigma_mm": None if not np.isfinite(sg) else float(sg * 1e3),
                "sigma_within_goal": None if goal is None else bool(np.isfinite(sg) and sg <= goal),
            }
            for z, b, sg in zip(self.goals.strip_z, self.strip_bias, self.strip_sigma)
        ]

    def to_campaign(self, *, seed: int = 0, pose_error: PoseError | None = None) -> Campaign:
        """The plan as a :class:`Campaign`: the planned poses as the true ones, the approximate
        poses a crew would know drawn by ``pose_error`` (seeded like :meth:`Campaign.paper`)."""
        pose_error = pose_error or PoseError()
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CA7]))
        stations = [
            Station(s.name, s.T_world_scan.copy(), pose_error.perturb(s.T_world_scan, rng)) for s in self.stations
        ]
        return Campaign(stations, self.scanner)

    def to_dict(self) -> dict:
        a = self.assessment
        return {
            "stations": [s.to_dict() for s in self.stations],
            "station_count": len(self.stations),
            "seconds": self.seconds,
            "minutes": self.seconds / 60.0,
            "coverage": a.coverage,
            "sigma_coverage": a.sigma_coverage,
            "registration_components": a.components,
            "strip_bias_max_mm": a.strip_bias_max * 1e3,
            "strip_bias_max_of_sigma": a.strip_bias_ratio_max,
            "strip_sigma_max_mm": a.strip_sigma_max * 1e3,
            "max_strip_sigma_mm": None if self.goals.max_strip_sigma is None else self.goals.max_strip_sigma * 1e3,
            "strips": self.strips(),
            "goals_met": a.met(self.goals),
            "unmet": a.unmet(self.goals),
            "views_histogram": _views_histogram(self.views[self.elements.rear], self.elements.area[self.elements.rear]),
            **self.sigma_statistics(),
            "pairs": self.pairs,
            "candidates": self.candidates,
        }


def plan_stations(
    collector: Collector | None = None,
    *,
    candidates=None,
    scanner: Scanner | None = None,
    goals: PlanGoals | None = None,
    time_model: TimeModel | None = None,
    element_size=ELEMENT_SIZE,
    spacing: float = GRID_SPACING,
    heights=PAPER_HEIGHTS,
    clearance: float = CLEARANCE,
) -> StationPlan:
    """The fewest stations (then the least time) that reach ``goals`` for ``collector``.

    Parameters
    ----------
    collector : Collector, optional
        Default :meth:`Collector.paper_prototype`; its room is the obstacle map and the scene.
    candidates : (K, 3) array_like or Candidates, optional
        Scanner centres to choose from (m, world frame); default a floor grid of ``spacing`` at
        ``heights`` above the floor. Those inside or within ``clearance`` of the scene are dropped.
    scanner : Scanner, optional
        Default the Focus3D 120S at 1/8, quality 4, ±45°.
    goals : PlanGoals, optional
        Without ``max_strip_sigma`` (the default) it is set to the paper's 12 stations' largest
        predicted strip Δx σ for this collector and scanner (predicted as :func:`assess_stations`
        predicts them); the plan's ``goals`` hold the number.
    time_model : TimeModel, optional
    element_size : float or (float, float)
        Mesh spacing of the planner's scene (m; see :meth:`Collector.mesh`).

    Raises
    ------
    InputError
        ``candidates``: none is clear of the obstacles, or none sees the rear face; ``goals`` or
        ``max_stations``: the goals cannot be reached (the message names the goal and the best reached).
    """
    pred = _Predictor(collector, scanner, goals, time_model, element_size)
    if pred.goals.max_strip_sigma is None:
        pred.goals = pred.goals.with_strip_sigma(pred.reference_strip_sigma(), REFERENCE_PHRASE)
    if isinstance(candidates, Candidates):
        cands = candidates
    elif candidates is None:
        cands = floor_grid(pred.collector, pred.index, spacing=spacing, heights=heights, clearance=clearance)
    else:
        cands = from_positions(pred.collector, candidates, pred.index, clearance=clearance)
    if len(cands) == 0:
        raise InputError("candidates", f"no candidate position is clear of the scene by {clearance} m")
    problem, cands = pred.problem(cands, drop_blind=True)
    chosen = _reference_second(problem, select_stations(problem))
    names = [f"scan_{k + 1:02d}" for k in range(len(chosen))]
    poses = [level_pose(cands.origin[c], 0.0) for c in chosen]
    return pred.plan(problem, cands, chosen, names, poses)


def assess_stations(
    collector: Collector | None = None,
    stations=None,
    *,
    scanner: Scanner | None = None,
    goals: PlanGoals | None = None,
    time_model: TimeModel | None = None,
    element_size=ELEMENT_SIZE,
) -> StationPlan:
    """A given station set (a :class:`Campaign`, or a list of :class:`Station`; default the paper's
    12, :meth:`Campaign.paper`) predicted like a plan: coverage, σ, registration links, time."""
    pred = _Predictor(collector, scanner, goals, time_model, element_size)
    if stations is None:
        stations = Campaign.paper(pred.collector, pred.scanner).stations
    elif isinstance(stations, Campaign):
        stations = stations.stations
    stations = list(stations)
    if not stations:
        raise InputError("stations", "no station to assess")
    origin = np.array([s.origin for s in stations])
    cands = Candidates(origin, origin[:, 1] + pred.collector.vertex_height)
    problem, _ = pred.problem(cands, drop_blind=False)
    return pred.plan(
        problem, cands, list(range(len(stations))), [s.name for s in stations], [s.T_world_scan for s in stations]
    )


def _reference_second(problem: SelectionProblem, chosen: list[int]) -> list[int]:
    """``chosen`` with the registration reference second (index 1, ``scan_02``: the default reference
    scan of :func:`~troughscan.register_scans` and ``troughscan run``, the paper's scan 2): the
    station r minimising Σ_k 1/λ_min(r, k), the smallest eigenvalue of each pair's scaled pose
    Hessian (:mod:`.pose_hessian`) — the star scheme registers every scan k onto r, and the variance
    of k's pose in its weakest direction goes as 1/λ_min. At 1/32 the plan's second station as listed
    (a far tripod) as reference left the near stations' registered rear face up to 0.66 mm off along
    x, the chosen one 0.45 mm at most (tests/planning)."""
    chosen = list(chosen)
    if len(chosen) < 2:
        return chosen
    weak = [
        sum(1.0 / max(float(problem.pair(c, d).eigenvalues.min()), 1e-300) for d in chosen if d != c) for c in chosen
    ]
    ref = chosen.pop(int(np.argmin(weak)))
    return chosen[:1] + [ref] + chosen[1:]


class _Predictor:
    """The scene, its elements and the scanner a plan and an assessment share."""

    def __init__(self, collector, scanner, goals, time_model, element_size):
        self.collector = collector or Collector.paper_prototype()
        self.scanner = scanner or Scanner.focus3d_120s()
        self.goals = goals or PlanGoals()
        self.time_model = time_model or TimeModel()
        self.scene: TriangleMesh = self.collector.mesh(resolution=element_size)
        self.index: MeshIndex = self.scene.index()
        self.elements = SurfaceElements.from_scene(self.scene, self.scanner)

    def reference_strip_sigma(self) -> float:
        """The largest predicted Δx σ (m) over the goal strips of the paper's 12 stations
        (:meth:`Campaign.paper` for this collector and scanner), the default ``max_strip_sigma``.

        Raises
        ------
        InputError
            ``max_strip_sigma``: the paper's stations fit none of the goal strips (give a number).
        """
        origin = np.array([s.origin for s in Campaign.paper(self.collector, self.scanner).stations])
        problem, _ = self.problem(Candidates(origin, origin[:, 1] + self.collector.vertex_height), drop_blind=False)
        sigma = problem.strip_bias(range(len(origin)))[1]
        if not np.isfinite(sigma).any():
            raise InputError(
                "max_strip_sigma", "the paper's stations see none of the goal strips of this collector: give a budget"
            )
        return float(np.nanmax(sigma))

    def problem(self, cands: Candidates, drop_blind: bool) -> tuple[SelectionProblem, Candidates]:
        vis = visibility(cands, self.elements, self.index, self.scanner)
        good = self._good(vis, len(cands))
        if drop_blind:
            sees = good.any(axis=1)
            if not sees.any():
                raise InputError(
                    "candidates",
                    f"none of the {len(cands)} candidates sees the rear face within "
                    f"{self.goals.max_incidence_deg:g}° incidence",
                )
            keep = np.flatnonzero(sees)
            remap = np.full(len(cands), -1)
            remap[keep] = np.arange(keep.size)
            sel = sees[vis.candidate]
            vis = Visibility(**{k: getattr(vis, k)[sel] for k in vis.__dataclass_fields__})
            vis = Visibility(**{**vis.__dict__, "candidate": remap[vis.candidate]})
            cands, good = cands.subset(keep), good[keep]
        K, E = len(cands), len(self.elements)
        rear = np.flatnonzero(self.elements.rear)
        bias = station_bias(self.scanner, self.elements, vis, cands.origin, self.collector.focal_length)
        problem = SelectionProblem(
            good=good,
            rear_area=self.elements.area[rear],
            rear=rear,
            points=vis.dense(K, E, vis.points),
            sigma=vis.dense(K, E, vis.sigma),
            centre=self.elements.centre,
            normal=self.elements.normal,
            seconds=np.array([self.time_model.station_seconds(self.scanner, h) for h in cands.height]),
            goals=self.goals,
            bias=vis.dense(K, E, bias),
            elements=self.elements,
            focal_length=self.collector.focal_length,
        )
        return problem, cands

    def _good(self, vis: Visibility, K: int) -> np.ndarray:
        """(K, R) bool: rear elements seen within the incidence goal."""
        rear = self.elements.rear
        pos = np.full(len(self.elements), -1)
        pos[rear] = np.arange(int(rear.sum()))
        sel = rear[vis.element] & (vis.incidence <= np.radians(self.goals.max_incidence_deg))
        good = np.zeros((K, int(rear.sum())), dtype=bool)
        good[vis.candidate[sel], pos[vis.element[sel]]] = True
        return good

    def plan(self, problem: SelectionProblem, cands: Candidates, chosen, names, poses) -> StationPlan:
        chosen = list(chosen)
        views = np.zeros(len(self.elements), dtype=np.int64)
        views[problem.rear] = problem.counts(chosen)
        from .bias import merged_bias
        from .noise import merged_sigma

        sig, sig_mean = merged_sigma(problem.points[chosen], problem.sigma[chosen])
        g = self.goals
        P, B, Sg = problem.points[chosen], problem.bias[chosen], problem.sigma[chosen]
        strip_b, strip_s = strip_delta_x(P, B, Sg, self.elements, self.collector.focal_length, g.strip_z, g.strip_width)
        stations = [
            PlannedStation(
                name,
                np.asarray(T, dtype=np.float64),
                float(cands.height[c]),
                self.time_model.mount(cands.height[c]),
                float(problem.seconds[c]),
                float(problem.rear_area[problem.good[c]].sum()),
            )
            for c, name, T in zip(chosen, names, poses)
        ]
        pairs = []
        for a in range(len(chosen)):
            for b in range(a + 1, len(chosen)):
                pc = problem.pair(chosen[a], chosen[b])
                if pc.overlap <= 0:
                    continue
                pairs.append(
                    {
                        "stations": [names[a], names[b]],
                        "overlap": pc.overlap,
                        "eigenvalues": pc.eigenvalues.tolist(),
                        "constraint_ratio": pc.ratio,
                        "lever_arm_m": pc.lever_arm,
                        "link": pc.is_link(self.goals.min_overlap, self.goals.min_constraint_ratio),
                    }
                )
        return StationPlan(
            stations=stations,
            assessment=problem.assess(chosen),
            goals=self.goals,
            scanner=self.scanner,
            collector=self.collector,
            time_model=self.time_model,
            elements=self.elements,
            views=views,
            sigma_merged=sig,
            sigma_mean=sig_mean,
            station_good=problem.good[chosen],
            bias_merged=merged_bias(P, B),
            strip_bias=strip_b,
            strip_sigma=strip_s,
            pairs=pairs,
            candidates=len(cands),
        )


def _weighted_stats(values_m: np.ndarray, weights: np.ndarray) -> dict:
    ok = np.isfinite(values_m)
    v, w = values_m[ok] * 1e3, weights[ok]
    if not v.size:
        return {"mean": None, "median": None, "p95": None, "max": None}
    order = np.argsort(v)
    cw = np.cumsum(w[order]) / w.sum()
    q = lambda p: float(v[order][min(np.searchsorted(cw, p), v.size - 1)])  # noqa: E731
    return {"mean": float((v * w).sum() / w.sum()), "median": q(0.5), "p95": q(0.95), "max": float(v.max())}


def _views_histogram(views: np.ndarray, area: np.ndarray) -> dict:
    """Rear-face area fraction per number of stations within the incidence goal ("0", "1", …, "4+")."""
    total = area.sum()
    out = {str(k): float(area[views == k].sum() / total) for k in range(4)}
    out["4+"] = float(area[views >= 4].sum() / total)
    return out
