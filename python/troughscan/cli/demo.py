"""``troughscan demo``: the paper's whole study on the simulated prototype, with an HTML report."""

from __future__ import annotations

import argparse
import sys
import time

from ._options import add_config, add_out, add_overwrite, add_quiet, add_resolution, add_seed, run_folder


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan demo --out DIR [--quick] …`` to argparse ``subparsers``."""
    p = subparsers.add_parser("demo", help="the paper's whole study on the simulated prototype, with an HTML report")
    add_out(p, metavar="DIR", help="output folder (a new one, an empty one, or an earlier run's with --overwrite)")
    add_overwrite(p)
    add_resolution(p, default=None, help="scanner resolution 1/K (default 8; 32 with --quick)")
    add_seed(p, default=None, help="random seed, an integer ≥ 0 (default: the configuration's, 0)")
    p.add_argument("--quick", action="store_true", help="coarse scans for a fast smoke run")
    add_config(p, help="study configuration (TOML); see troughscan.report.config")
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def _say(msg: str) -> None:
    """A progress line on stderr, stamped with the wall-clock time."""
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan demo``; returns 0."""
    from ..io.figure_pool import FigurePool
    from ..report.config import StudyConfig
    from ..report.study import run_study

    cfg = StudyConfig.load(args.config) if args.config else StudyConfig()
    if args.seed is not None:
        cfg.seed = args.seed
    if args.quick:
        cfg.quick = True
    if args.resolution is not None:
        cfg.scanner = {**cfg.scanner, "resolution": args.resolution}
    say = (lambda msg: None) if args.quiet else _say
    # the figure workers start (and import matplotlib) while the study computes, render each case's
    # figures once it is done, and are gone when the folder is (complete, or discarded on an error)
    with run_folder(args, inputs=[args.config]) as folder, FigurePool() as pool:
        t0 = time.perf_counter()
        study = run_study(cfg, progress=say, bars=not args.quiet, pool=pool)
        say("writing results and report")
        path = folder.final / study.write(folder.path, pool=pool).relative_to(folder.path)
        folder.results.update(
            {
                name: {
                    "uncertainty_mm": case.registration.uncertainty_mm,
                    "mean_deviation_mm": case.inspection.statistics.mean_mm,
                    "intercept_factor": case.optics.gamma,
                    "intercept_factor_sigma": case.optics.gamma_sigma,
                    "intercept_factor_design": case.optics.gamma_design,
                    "intercept_factor_planted": case.summary["truth"]["optics"]["intercept_factor_planted"],
                }
                for name, case in study.cases.items()
            }
        )
    if not args.quiet:
        print(f"study done in {time.perf_counter() - t0:.1f} s → {path}")
    return 0
