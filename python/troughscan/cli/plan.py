"""``troughscan plan``: choose the scan stations before going to site (:func:`troughscan.plan_stations`).

Writes ``plan.json`` (the plan beside the paper's 12 stations, predicted the same way),
``plan.png`` (top views and coverage maps) and ``campaign.json`` (for ``troughscan simulate
--stations`` and, with the scans beside it, ``troughscan run``).
"""

from __future__ import annotations

import argparse
import math
import time

from ._options import add_out, add_overwrite, add_quiet, add_resolution, count, run_folder


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan plan --out DIR …`` to argparse ``subparsers``."""
    p = subparsers.add_parser("plan", help="choose the fewest scan stations for the coverage and noise asked")
    add_out(p, metavar="DIR", help="output folder (a new one, an empty one, or an earlier run's with --overwrite)")
    add_overwrite(p)
    p.add_argument(
        "--collector",
        metavar="FILE.toml",
        help="the collector and its room: the [collector] table of a study configuration (default: the paper's)",
    )
    add_resolution(p, default=8, help="scanner resolution 1/K (default 8)")
    p.add_argument("--quality", type=count(1), default=4, metavar="Q", help="scanner quality (default 4)")
    p.add_argument(
        "--max-stations", type=count(0), default=None, metavar="N", help="refuse a plan needing more stations"
    )
    p.add_argument(
        "--spacing", type=float, default=1.0, metavar="M", help="candidate floor grid spacing in metres (default 1)"
    )
    p.add_argument(
        "--coverage", type=float, default=0.98, metavar="F", help="fraction of the rear face seen twice (default 0.98)"
    )
    p.add_argument(
        "--max-sigma-mm", type=float, default=4.0, metavar="MM", help="largest merged-cloud σ in mm (default 4)"
    )
    p.add_argument(
        "--max-strip-bias",
        type=float,
        default=0.3,
        metavar="F",
        help="largest predicted specular bias of a strip's Δx, as a fraction of its predicted σ (default 0.3)",
    )
    p.add_argument(
        "--max-strip-sigma",
        type=float,
        default=None,
        metavar="MM",
        help="largest predicted noise σ of a strip's Δx in mm (default: the largest the paper's 12 stations "
        "give at the same resolution and quality)",
    )
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan plan``; returns 0."""
    from ..errors import InputError
    from ..planning import PlanGoals, assess_stations, plan_stations
    from ..planning.outputs import write_plan
    from ..scanner.instrument import Scanner

    sigma = args.max_strip_sigma
    if sigma is not None and not (math.isfinite(sigma) and sigma > 0):
        raise InputError("max_strip_sigma", f"must be > 0 mm and finite, got {sigma:g}")
    collector = _collector(args.collector) if args.collector else None
    scanner = Scanner.focus3d_120s(resolution=args.resolution, quality=args.quality)
    goals = PlanGoals(
        coverage=args.coverage,
        max_sigma=args.max_sigma_mm * 1e-3,
        max_strip_bias=args.max_strip_bias,
        max_strip_sigma=None if sigma is None else sigma * 1e-3,
        max_stations=args.max_stations,
    )
    with run_folder(args, inputs=[args.collector]) as folder:
        t0 = time.perf_counter()
        plan = plan_stations(collector, scanner=scanner, goals=goals, spacing=args.spacing)
        paper = assess_stations(plan.collector, scanner=scanner, goals=plan.goals)
        write_plan(plan, folder.path, paper)
        folder.results.update(
            {
                "stations": len(plan),
                "minutes": plan.seconds / 60.0,
                "coverage": plan.assessment.coverage,
                "paper_stations": len(paper),
                "paper_coverage": paper.assessment.coverage,
                "max_strip_sigma_mm": plan.goals.max_strip_sigma * 1e3,
                "strip_sigma_max_mm": plan.assessment.strip_sigma_max * 1e3,
                "paper_strip_sigma_max_mm": paper.assessment.strip_sigma_max * 1e3,
            }
        )
    if not args.quiet:
        a, b = plan.assessment, paper.assessment
        goals_mm = plan.goals.max_strip_sigma * 1e3
        print(
            f"{len(plan)} stations, {plan.seconds / 60:.0f} min: rear face seen twice within "
            f"{goals.max_incidence_deg:g}° {a.coverage:.1%}, σ ≤ {args.max_sigma_mm:g} mm {a.sigma_coverage:.1%}, "
            f"strip Δx σ ≤ {a.strip_sigma_max * 1e3:.2f} mm (goal {goals_mm:.2f}), specular bias ≤ "
            f"{a.strip_bias_ratio_max:.2f} σ (the paper's {len(paper)} stations, {paper.seconds / 60:.0f} min: "
            f"{b.coverage:.1%}, {b.sigma_coverage:.1%}, {b.strip_sigma_max * 1e3:.2f} mm, "
            f"{b.strip_bias_ratio_max:.2f} σ) in {time.perf_counter() - t0:.0f} s → {folder.final / 'plan.json'}"
        )
    return 0


def _collector(path):
    """The collector of the ``[collector]`` table of the study configuration at ``path``."""
    from ..collector.model import Collector
    from ..errors import FileFormatError, InputError
    from ..report.config import StudyConfig

    config = StudyConfig.load(path)
    try:
        return Collector.from_dict(dict(config.collector))
    except InputError as exc:
        raise FileFormatError(path, f"[collector] {exc}") from None
