"""The station set: fewest stations that reach the goals, then the shortest scan time.

Goals (:class:`PlanGoals`): **coverage** — at least 98 % of the rear face's area seen by ≥ 2
stations within 60° incidence; **noise** — of that area, 98 % with a merged-cloud σ
(:func:`~.noise.merged_sigma`, every station that sees the element counted: a grazing station adds
noise) at most ``max_sigma``; **specular bias** — the predicted bias of every strip's Δx
(:func:`~.bias.strip_delta_x`: near-normal views of the metal shift the strip's points) at most
``max_strip_bias`` of the strip's predicted noise σ; **registration** — the stations connected by
links whose overlap pins the relative pose (:mod:`.pose_hessian`).

Selection: greedy set multi-cover (each step adds the candidate that covers the most rear area still
short of its 2 views; ties to the faster station), then repairs (the candidate that best joins the
unlinked stations, then the one that most reduces the area over the σ goal), then an exchange step
until nothing changes: drop a station the goals do not need; replace two stations by one; replace a
station by a faster one (a tripod for a scaffold). Coverage is checked for every candidate at once
(one matrix product); the σ and link checks only for the sets whose coverage holds. Greedy cover
is within ln(area/element) of the optimum in general; the exchange step removes the redundancy a
greedy order leaves, and on small cases the result equals exhaustive search (tests/planning).

Frames: world; metres, seconds.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from .._validate import positive
from ..errors import InputError
from ..focus.strips import PAPER_STRIP_Z
from ..registration.icp import WEAK_CONSTRAINT_RATIO
from .bias import strip_delta_x
from .pose_hessian import MIN_OVERLAP, PairConstraint, components, pair_constraint


@dataclass(frozen=True)
class PlanGoals:
    """What a plan must reach.

    Attributes
    ----------
    coverage : float
        Fraction of the rear face's area seen by ≥ ``views`` stations within ``max_incidence_deg``.
    views : int
    max_incidence_deg : float
    max_sigma : float
        Largest merged-cloud σ (m) on the covered area (on ``coverage`` of the rear face).
    min_overlap, min_constraint_ratio : float
        Registration link: overlap fraction and λ_min/λ_max of the scaled pose Hessian.
    max_strip_bias : float
        Largest predicted specular bias of a strip's Δx as a fraction of the strip's predicted
        noise σ (both from :func:`~.bias.strip_delta_x`). Default 0.3: a bias b on a strip whose
        Δx has standard uncertainty σ raises its error RMS to σ·√(1 + (b/σ)²), and b ≤ 0.3 σ keeps
        that rise within 5 %. The predicted σ is the points' share only (the measured one adds the
        alignment's), so the goal errs on the strict side; it scales with the resolution (at 1/8 the
        strips' σ is ≈ 0.1–0.2 mm, at 1/32 ≈ 0.4–0.8 mm).
    strip_z : tuple of float
        Strip centres (m along z; default the paper's eight) and ``strip_width`` (m) for that goal.
    max_stations : int or None
        Refuse plans with more stations.
    """

    coverage: float = 0.98
    views: int = 2
    max_incidence_deg: float = 60.0
    max_sigma: float = 0.004
    min_overlap: float = MIN_OVERLAP
    min_constraint_ratio: float = WEAK_CONSTRAINT_RATIO
    max_strip_bias: float = 0.3
    strip_z: tuple = PAPER_STRIP_Z
    strip_width: float = 0.05
    max_stations: int | None = None

    def __post_init__(self):
        if not 0.0 < float(self.coverage) <= 1.0:
            raise InputError("coverage", f"must lie in (0, 1], got {self.coverage!r}")
        if isinstance(self.views, bool) or int(self.views) != self.views or self.views < 1:
            raise InputError("views", f"must be an integer ≥ 1, got {self.views!r}")
        if not 0.0 < float(self.max_incidence_deg) < 90.0:
            raise InputError("max_incidence_deg", f"must lie in (0, 90) degrees, got {self.max_incidence_deg!r}")
        positive(self.max_sigma, "max_sigma")
        positive(self.min_overlap, "min_overlap", allow_zero=True)
        positive(self.min_constraint_ratio, "min_constraint_ratio", allow_zero=True)
        positive(self.max_strip_bias, "max_strip_bias")
        positive(self.strip_width, "strip_width")
        object.__setattr__(self, "strip_z", tuple(float(z) for z in self.strip_z))
        if self.max_stations is not None and (
            isinstance(self.max_stations, bool) or int(self.max_stations) != self.max_stations or self.max_stations < 1
        ):
            raise InputError("max_stations", f"must be an integer ≥ 1, got {self.max_stations!r}")

    def to_dict(self) -> dict:
        return {
            "coverage": self.coverage,
            "views": self.views,
            "max_incidence_deg": self.max_incidence_deg,
            "max_sigma_m": self.max_sigma,
            "min_overlap": self.min_overlap,
            "min_constraint_ratio": self.min_constraint_ratio,
            "max_strip_bias_of_sigma": self.max_strip_bias,
            "strip_z_m": list(self.strip_z),
            "strip_width_m": self.strip_width,
            "max_stations": self.max_stations,
        }


@dataclass
class Assessment:
    """How far a station set gets.

    Attributes
    ----------
    coverage : float
        Fraction of the rear area seen by ≥ views stations within the incidence goal.
    sigma_coverage : float
        Fraction of the rear area covered *and* with merged σ ≤ max_sigma.
    components : int
        Connected groups of stations under the registration links (1: registers).
    strip_bias, strip_sigma : (T,) float64
        Predicted specular bias and noise σ of each goal strip's Δx (m; NaN: the strip is not seen
        enough to fit).
    """

    coverage: float
    sigma_coverage: float
    components: int
    strip_bias: np.ndarray = field(default_factory=lambda: np.zeros(0))
    strip_sigma: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def strip_bias_max(self) -> float:
        """Largest |predicted Δx bias| over the fitted strips (m; 0 when none)."""
        b = np.abs(self.strip_bias[np.isfinite(self.strip_bias)])
        return float(b.max()) if b.size else 0.0

    @property
    def strip_bias_ratio_max(self) -> float:
        """Largest |predicted Δx bias| / predicted Δx σ over the fitted strips (0 when none)."""
        ok = np.isfinite(self.strip_bias) & np.isfinite(self.strip_sigma) & (self.strip_sigma > 0)
        r = np.abs(self.strip_bias[ok]) / self.strip_sigma[ok]
        return float(r.max()) if r.size else 0.0

    def strips_over(self, goals: PlanGoals) -> int:
        """Strips whose |predicted Δx bias| exceeds the goal."""
        ok = np.isfinite(self.strip_bias) & np.isfinite(self.strip_sigma)
        return int(np.count_nonzero(np.abs(self.strip_bias[ok]) > goals.max_strip_bias * self.strip_sigma[ok]))

    def unmet(self, goals: PlanGoals) -> list[str]:
        """The goals not reached, each with what was reached."""
        out = []
        if self.coverage < goals.coverage:
            out.append(
                f"coverage: {self.coverage:.2%} of the rear face seen by ≥ {goals.views} stations within "
                f"{goals.max_incidence_deg:g}° (goal {goals.coverage:.0%})"
            )
        if self.sigma_coverage < goals.coverage:
            out.append(
                f"noise: {self.sigma_coverage:.2%} of the rear face covered with merged σ ≤ "
                f"{goals.max_sigma * 1e3:g} mm (goal {goals.coverage:.0%})"
            )
        if self.strips_over(goals):
            out.append(
                f"specular bias: {self.strips_over(goals)} strips with a predicted Δx bias above "
                f"{goals.max_strip_bias:g} of their σ (largest {self.strip_bias_ratio_max:.2f})"
            )
        if self.components > 1:
            out.append(f"registration: the links leave {self.components} unconnected groups of stations")
        return out

    def met(self, goals: PlanGoals) -> bool:
        return not self.unmet(goals)


@dataclass
class SelectionProblem:
    """The candidates' predicted views as dense arrays, and the checks of a station set.

    Attributes
    ----------
    good : (K, R) bool
        Candidate k sees rear element r within the incidence goal.
    rear_area : (R,) float64
    rear : (R,) int64
        Element index of each rear element.
    points, sigma : (K, E) float64
        Expected points and normal σ (m) of candidate k on element e (0 points: unseen).
    centre, normal : (E, 3) float64
    seconds : (K,) float64
        Set-up plus scan time of each candidate.
    goals : PlanGoals
    bias : (K, E) float64 or None
        Predicted specular bias (m) of candidate k on element e (:func:`~.bias.station_bias`);
        None: no bias goal.
    elements : SurfaceElements or None
        The elements (for the strips of the bias goal).
    focal_length : float
        The collector's (m).
    """

    good: np.ndarray
    rear_area: np.ndarray
    rear: np.ndarray
    points: np.ndarray
    sigma: np.ndarray
    centre: np.ndarray
    normal: np.ndarray
    seconds: np.ndarray
    goals: PlanGoals
    bias: np.ndarray | None = None
    elements: object = None
    focal_length: float = 0.0
    _pairs: dict = field(default_factory=dict, repr=False)

    @property
    def n_candidates(self) -> int:
        return int(self.good.shape[0])

    def counts(self, S) -> np.ndarray:
        """Views within the incidence goal per rear element."""
        return self.good[list(S)].sum(axis=0) if len(S) else np.zeros(self.good.shape[1], dtype=np.int64)

    def coverage(self, S) -> float:
        return float(self.rear_area[self.counts(S) >= self.goals.views].sum() / self.rear_area.sum())

    def merged_sigma(self, S) -> np.ndarray:
        """Merged-cloud σ per element (E,), NaN where unseen."""
        from .noise import merged_sigma

        S = list(S)
        return merged_sigma(self.points[S], self.sigma[S])[0]

    def strip_bias(self, S) -> tuple[np.ndarray, np.ndarray]:
        """(T,) predicted specular bias and noise σ (m) of the goal strips' Δx for the stations ``S``."""
        S = list(S)
        if self.bias is None or not S:
            return np.zeros(0), np.zeros(0)
        g = self.goals
        return strip_delta_x(
            self.points[S], self.bias[S], self.sigma[S], self.elements, self.focal_length, g.strip_z, g.strip_width
        )

    def pair(self, i: int, j: int) -> PairConstraint:
        key = (min(i, j), max(i, j))
        if key not in self._pairs:
            self._pairs[key] = pair_constraint(self.points[key[0]], self.points[key[1]], self.centre, self.normal)
        return self._pairs[key]

    def is_link(self, i: int, j: int) -> bool:
        return self.pair(i, j).is_link(self.goals.min_overlap, self.goals.min_constraint_ratio)

    def components(self, S) -> int:
        """Groups of the stations ``S`` connected by registration links."""
        S = list(S)
        return components(
            len(S), [(a, b) for a, b in itertools.combinations(range(len(S)), 2) if self.is_link(S[a], S[b])]
        )

    def assess(self, S) -> Assessment:
        S = list(S)
        covered = self.counts(S) >= self.goals.views
        total = self.rear_area.sum()
        if S:
            sig = self.merged_sigma(S)[self.rear]
            ok = covered & (np.nan_to_num(sig, nan=np.inf) <= self.goals.max_sigma)
        else:
            ok = covered
        return Assessment(
            float(self.rear_area[covered].sum() / total),
            float(self.rear_area[ok].sum() / total),
            self.components(S),
            *self.strip_bias(S),
        )

    def coverage_with_each(self, base) -> np.ndarray:
        """(K,) coverage of ``base`` plus each candidate (one matrix product)."""
        cnt = self.counts(base)
        k = self.goals.views
        done = float(self.rear_area[cnt >= k].sum())
        need = cnt == k - 1
        gain = self.good[:, need].astype(np.float64) @ self.rear_area[need]
        return (done + gain) / self.rear_area.sum()


def select_stations(problem: SelectionProblem) -> list[int]:
    """The station set (candidate indices, sorted) reaching ``problem.goals`` with the fewest stations,
    then the least time (see the module notes).

    Raises
    ------
    InputError
        ``goals``: a goal the candidates cannot reach (naming it and the best reached);
        ``max_stations``: the goals need more stations than allowed.
    """
    goals = problem.goals
    S = _greedy_cover(problem)
    S = _repair(problem, S)
    S = _exchange(problem, S)
    if goals.max_stations is not None and len(S) > goals.max_stations:
        best = _greedy_cover(problem, limit=int(goals.max_stations))
        reached = "; ".join(problem.assess(best).unmet(goals)) or "the goals"
        raise InputError(
            "max_stations",
            f"the goals need {len(S)} stations, {goals.max_stations} allowed; with {len(best)} the best reached is "
            f"{reached}",
        )
    return sorted(S)


def _greedy_cover(problem: SelectionProblem, limit: int | None = None) -> list[int]:
    goals = problem.goals
    S: list[int] = []
    k = goals.views
    while problem.coverage(S) < goals.coverage and (limit is None or len(S) < limit):
        cnt = problem.counts(S)
        short = cnt < k
        gain = problem.good[:, short].astype(np.float64) @ problem.rear_area[short]
        gain[S] = 0.0
        if gain.max() <= 0.0:
            if limit is not None:
                break
            raise InputError(
                "goals",
                f"coverage: at most {problem.coverage(S):.2%} of the rear face is seen by ≥ {k} of the "
                f"{problem.n_candidates} candidates within {goals.max_incidence_deg:g}° incidence "
                f"(goal {goals.coverage:.0%}); add candidates (heights, a finer grid) or relax the goal",
            )
        best = np.flatnonzero(gain >= gain.max() * (1 - 1e-12))
        S.append(int(best[np.argmin(problem.seconds[best])]))
    return S


def _repair(problem: SelectionProblem, S: list[int]) -> list[int]:
    """Add stations until the registration and σ goals hold too: first the candidate that joins the
    most unlinked groups, then the one that most raises the area within the σ goal (among those
    linked to the set)."""
    goals = problem.goals
    a = problem.assess(S)
    while not a.met(goals):
        order = np.argsort(-_sigma_coverage_with_each(problem, S), kind="stable")
        best, best_key = None, None
        for c in order:
            c = int(c)
            if c in S:
                continue
            if a.components == 1 and not any(problem.is_link(c, s) for s in S):
                continue
            t = problem.assess(S + [c])
            key = (t.components, -t.sigma_coverage, t.strips_over(goals), -t.coverage, problem.seconds[c])
            if best_key is None or key < best_key:
                best, best_key = c, key
            if a.components == 1 and not a.strips_over(goals):
                break  # the candidates are in order of σ coverage: the first linked one is the best
        now = (a.components, -a.sigma_coverage, a.strips_over(goals), -a.coverage)
        if best is None or best_key[:4] >= now:
            raise InputError("goals", "unreachable with these candidates: " + "; ".join(a.unmet(goals)))
        S = S + [best]
        a = problem.assess(S)
    return S


def _sigma_coverage_with_each(problem: SelectionProblem, S: list[int]) -> np.ndarray:
    """(K,) fraction of the rear area covered with merged σ ≤ max_sigma for ``S`` plus each candidate."""
    goals = problem.goals
    r = problem.rear
    n, s2 = problem.points[:, r], problem.sigma[:, r] ** 2
    n_S, v_S = n[S].sum(axis=0), (n[S] * s2[S]).sum(axis=0)
    cnt = problem.counts(S)
    covered = (cnt[None, :] + problem.good) >= goals.views
    with np.errstate(invalid="ignore", divide="ignore"):
        sig2 = (v_S[None, :] + n * s2) / (n_S[None, :] + n)
    ok = covered & (sig2 <= goals.max_sigma**2)
    return (ok.astype(np.float64) @ problem.rear_area) / problem.rear_area.sum()


def _exchange(problem: SelectionProblem, S: list[int]) -> list[int]:
    """Drop, two-for-one and faster-for-slower exchanges until none applies."""
    goals = problem.goals
    changed = True
    while changed:
        changed = False
        for s in sorted(S, key=lambda s: -problem.seconds[s]):
            T = [x for x in S if x != s]
            if problem.coverage(T) >= goals.coverage and problem.assess(T).met(goals):
                S, changed = T, True
                break
        if changed:
            continue
        for a, b in itertools.combinations(S, 2):
            T = [x for x in S if x not in (a, b)]
            found = _first_completion(problem, T, S, limit=np.inf)
            if found is not None:
                S, changed = T + [found], True
                break
        if changed:
            continue
        for s in sorted(S, key=lambda s: -problem.seconds[s]):
            T = [x for x in S if x != s]
            found = _first_completion(problem, T, S, limit=problem.seconds[s])
            if found is not None:
                S, changed = T + [found], True
                break
    return S


def _first_completion(problem: SelectionProblem, T: list[int], S: list[int], limit: float) -> int | None:
    """The fastest candidate c (not in S, faster than ``limit`` s) with T + [c] meeting every goal."""
    cov = problem.coverage_with_each(T)
    ok = (cov >= problem.goals.coverage) & (problem.seconds < limit)
    ok[S] = False
    if ok.any():
        ok &= _sigma_coverage_with_each(problem, T) >= problem.goals.coverage
    for c in np.flatnonzero(ok)[np.argsort(problem.seconds[ok], kind="stable")]:
        if problem.assess(T + [int(c)]).met(problem.goals):
            return int(c)
    return None
