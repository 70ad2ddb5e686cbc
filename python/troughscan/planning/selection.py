"""The station set: fewest stations that reach the goals, then the shortest scan time.

Goals (:class:`PlanGoals`): **coverage** — at least 98 % of the rear face's area seen by ≥ 2
stations within 60° incidence; **noise** — of that area, 98 % with a merged-cloud σ
(:func:`~.noise.merged_sigma`, every station that sees the element counted: a grazing station adds
noise) at most ``max_sigma``; **specular bias** — the predicted bias of every strip's Δx
(:func:`~.bias.strip_delta_x`: near-normal views of the metal shift the strip's points) at most
``max_strip_bias`` of the strip's predicted noise σ; **strip σ** — every strip's predicted Δx noise σ
at most ``max_strip_sigma`` (by default the paper's 12 stations' largest: a plan measures Δx in
millimetres no worse than the paper's stations); **registration** — the stations connected by
links whose overlap pins the relative pose (:mod:`.pose_hessian`).

Selection: greedy set multi-cover (each step adds the candidate that covers the most rear area still
short of its 2 views; ties to the faster station), then repairs (the candidate that best joins the
unlinked stations, then the one that most reduces the area over the σ goal, then the strips over
the bias goal, then the strips over the strip-σ goal and their excess), then an exchange step
until nothing changes: drop a station the goals do not need; replace two stations by one; replace a
station by a faster one (a tripod for a scaffold). Coverage is checked for every candidate at once
(one matrix product), the σ coverage and the strips' bias and σ too (their sums add over
stations); the link checks only for the sets whose other goals hold. Greedy cover
is within ln(area/element) of the optimum in general; the exchange step removes the redundancy a
greedy order leaves, and on small cases the result equals exhaustive search (tests/planning).

Frames: world; metres, seconds.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np

from .._validate import positive
from ..errors import InputError
from ..focus.strips import PAPER_STRIP_Z
from ..registration.icp import WEAK_CONSTRAINT_RATIO
from .bias import strip_solve, strip_sums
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
    max_strip_sigma : float or None
        Largest predicted noise σ of a strip's Δx (m; :func:`~.bias.strip_delta_x`, the points'
        share of the strip fit's σ), every goal strip. None (default): :func:`~.plan.plan_stations`
        sets it to the largest that the paper's 12 stations give for the same collector and scanner
        (:meth:`with_strip_sigma`; ``strip_sigma_from`` says so), so the plan measures no strip's Δx
        less precisely than the paper's stations measure their worst. A fixed number would not do:
        the strip σ scales with the angular step and 1/√quality (at 1/8, quality 4 the paper's
        stations give 0.07–0.13 mm, at 1/32 0.3–0.5 mm). Set a number for a budget of one's own
        (e.g. the Δx resolution a focus correction needs).
    strip_sigma_from : str
        Where ``max_strip_sigma`` came from ("" for a number given).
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
    max_strip_sigma: float | None = None
    strip_sigma_from: str = ""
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
        if self.max_strip_sigma is not None:
            positive(self.max_strip_sigma, "max_strip_sigma")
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
            "max_strip_sigma_m": self.max_strip_sigma,
            "max_strip_sigma_from": self.strip_sigma_from or (None if self.max_strip_sigma is None else "given"),
            "strip_z_m": list(self.strip_z),
            "strip_width_m": self.strip_width,
            "max_stations": self.max_stations,
        }

    def with_strip_sigma(self, sigma: float, source: str) -> PlanGoals:
        """These goals with ``max_strip_sigma`` = ``sigma`` (m), taken from ``source`` (a phrase)."""
        return replace(self, max_strip_sigma=float(sigma), strip_sigma_from=str(source))


def _bias_over(strip_bias: np.ndarray, strip_sigma: np.ndarray, goals: PlanGoals) -> np.ndarray:
    """Strips (counted along the last axis) whose |predicted Δx bias| exceeds ``max_strip_bias`` of their σ."""
    ok = np.isfinite(strip_bias) & np.isfinite(strip_sigma)
    over = np.abs(np.where(ok, strip_bias, 0.0)) > goals.max_strip_bias * np.where(ok, strip_sigma, 0.0)
    return np.count_nonzero(ok & over, axis=-1)


def _sigma_over(strip_sigma: np.ndarray, goals: PlanGoals) -> tuple[np.ndarray, np.ndarray]:
    """Along the last axis: strips over ``max_strip_sigma`` (a strip too little seen to be fitted
    counts: its Δx is not measured), and the summed relative excess Σ max(0, σ/goal − 1) of the
    fitted ones (how far from the goal; it falls with every improvement of a strip over it)."""
    if goals.max_strip_sigma is None:
        z = np.zeros(strip_sigma.shape[:-1])
        return z.astype(np.int64), z
    fitted = np.isfinite(strip_sigma)
    rel = np.where(fitted, strip_sigma, 0.0) / goals.max_strip_sigma
    over = ~fitted | (rel > 1.0)
    return np.count_nonzero(over, axis=-1), np.clip(rel - 1.0, 0.0, None).sum(axis=-1)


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

    @property
    def strip_sigma_max(self) -> float:
        """Largest predicted Δx σ over the fitted strips (m; NaN when none is fitted)."""
        s = self.strip_sigma[np.isfinite(self.strip_sigma)]
        return float(s.max()) if s.size else float("nan")

    def strips_over(self, goals: PlanGoals) -> int:
        """Strips whose |predicted Δx bias| exceeds the goal."""
        return int(_bias_over(self.strip_bias, self.strip_sigma, goals))

    def strips_over_sigma(self, goals: PlanGoals) -> int:
        """Strips whose predicted Δx σ exceeds ``max_strip_sigma`` or that cannot be fitted (0 without that goal)."""
        return int(_sigma_over(self.strip_sigma, goals)[0])

    def key(self, goals: PlanGoals) -> tuple:
        """How far from the goals, for ordering station sets (smaller is nearer; all zero: met):
        unlinked groups beyond one, the σ-coverage shortfall, strips over the bias goal, strips over
        the σ goal and their relative excess, the coverage shortfall."""
        over, excess = _sigma_over(self.strip_sigma, goals)
        return (
            max(0, self.components - 1),
            max(0.0, goals.coverage - self.sigma_coverage),
            self.strips_over(goals),
            int(over),
            float(excess),
            max(0.0, goals.coverage - self.coverage),
        )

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
        if self.strips_over_sigma(goals):
            fitted = np.isfinite(self.strip_sigma)
            unfitted = int(np.count_nonzero(~fitted))
            over = self.strips_over_sigma(goals) - unfitted
            parts = [f"{over} strips with a predicted Δx σ above {goals.max_strip_sigma * 1e3:.3g} mm"] if over else []
            if unfitted:
                parts.append(f"{unfitted} strips seen too little to fit")
            out.append(
                "strip σ: "
                + ", ".join(parts)
                + f" (largest fitted {self.strip_sigma_max * 1e3:.3g} mm"
                + (f"; the goal is {goals.strip_sigma_from})" if goals.strip_sigma_from else ")")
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
    _strips: tuple | None = field(default=None, repr=False)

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

    def _strip_sums(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every candidate's :func:`~.bias.strip_sums` for the goal strips (computed once)."""
        if self._strips is None:
            g = self.goals
            self._strips = strip_sums(
                self.points, self.bias, self.sigma, self.elements, self.focal_length, g.strip_z, g.strip_width
            )
        return self._strips

    def strip_bias(self, S) -> tuple[np.ndarray, np.ndarray]:
        """(T,) predicted specular bias and noise σ (m) of the goal strips' Δx for the stations ``S``
        (:func:`~.bias.strip_delta_x`, from the stations' summed strip sums)."""
        S = list(S)
        if self.bias is None or not S:
            return np.zeros(0), np.zeros(0)
        A, B, r = (x[S].sum(axis=0) for x in self._strip_sums())
        return strip_solve(A, B, r, self.focal_length)

    def strips_with_each(self, base) -> tuple[np.ndarray, np.ndarray]:
        """(K, T) predicted Δx bias and σ (m) of the goal strips for ``base`` plus each candidate."""
        if self.bias is None:
            z = np.zeros((self.n_candidates, 0))
            return z, z
        A, B, r = self._strip_sums()
        base = list(base)
        A0, B0, r0 = (x[base].sum(axis=0) for x in (A, B, r))
        return strip_solve(A0 + A, B0 + B, r0 + r, self.focal_length)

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
    """Add stations until the registration, σ, strip-bias and strip-σ goals hold too, each step the
    candidate that brings the set nearest the goals (:meth:`Assessment.key`, in that order of
    priority; ties to the faster station): while the links leave several groups, the one that joins
    the most; then, among those linked to the set, the one that most reduces the σ-coverage
    shortfall, then the strips over the bias goal, then those over the σ goal and their excess."""
    goals = problem.goals
    a = problem.assess(S)
    while not a.met(goals):
        now = a.key(goals)
        if a.components > 1:
            best, best_key = None, None
            for c in range(problem.n_candidates):
                if c in S:
                    continue
                key = problem.assess(S + [c]).key(goals) + (problem.seconds[c],)
                if best_key is None or key < best_key:
                    best, best_key = c, key
        else:
            # One group: S + [c] stays one group exactly when c links to a station of S, so every
            # candidate's key (bar the links) comes from the vectorised sums, in order, and the
            # first linked candidate is the best.
            keys = _keys_with_each(problem, S)
            best, best_key = None, None
            for c in sorted(range(problem.n_candidates), key=lambda c: keys[c]):
                if c not in S and any(problem.is_link(c, s) for s in S):
                    best, best_key = c, keys[c]
                    break
        if best is None or best_key[:-1] >= now:
            raise InputError("goals", "unreachable with these candidates: " + "; ".join(a.unmet(goals)))
        S = S + [best]
        a = problem.assess(S)
    return S


def _keys_with_each(problem: SelectionProblem, S: list[int]) -> list[tuple]:
    """Per candidate c: :meth:`Assessment.key` of ``S + [c]`` as one group of stations, then c's time."""
    goals = problem.goals
    cov = problem.coverage_with_each(S)
    sig_cov = _sigma_coverage_with_each(problem, S)
    sb, ss = problem.strips_with_each(S)
    bias_over = _bias_over(sb, ss, goals)
    sigma_over, excess = _sigma_over(ss, goals)
    return [
        (
            0,
            max(0.0, goals.coverage - float(sig_cov[c])),
            int(bias_over[c]),
            int(sigma_over[c]),
            float(excess[c]),
            max(0.0, goals.coverage - float(cov[c])),
            float(problem.seconds[c]),
        )
        for c in range(len(cov))
    ]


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
    if ok.any() and problem.bias is not None:
        sb, ss = problem.strips_with_each(T)
        ok &= _bias_over(sb, ss, problem.goals) == 0
        ok &= _sigma_over(ss, problem.goals)[0] == 0
    for c in np.flatnonzero(ok)[np.argsort(problem.seconds[ok], kind="stable")]:
        if problem.assess(T + [int(c)]).met(problem.goals):
            return int(c)
    return None
