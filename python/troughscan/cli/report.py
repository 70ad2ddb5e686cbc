"""``troughscan report``: the user's report (HTML, CSV of every table, verdict against the
tolerances, provenance) assembled from the outputs of register, inspect and focus."""

from __future__ import annotations

import argparse

from ._options import add_config, add_out, add_quiet


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan report --out F.html [--registration D] [--inspection D] [--focus D] [--surface D]
    [--optics D] [--compare-paper] [--config F.toml]``."""
    p = subparsers.add_parser(
        "report",
        help="assemble the HTML report from register/inspect/focus/surface/optics outputs",
        description="Write F.html (self-contained: verdict against the tolerances, Tables 3/5/6 with their "
        "figures, provenance of every stage folder from its manifest.json) and F_tables/ beside it (one CSV per "
        "table and a manifest.json). At least one of --registration, --inspection, --focus, --surface, --optics.",
    )
    add_out(p, help="report file (HTML); its tables go to <name>_tables/ beside it", metavar="F.html")
    p.add_argument("--registration", metavar="DIR", help="output folder of `troughscan register` (default: none)")
    p.add_argument("--inspection", metavar="DIR", help="output folder of `troughscan inspect` (default: none)")
    p.add_argument("--focus", metavar="DIR", help="output folder of `troughscan focus` (default: none)")
    p.add_argument("--surface", metavar="DIR", help="output folder of `troughscan surface` (default: none)")
    p.add_argument("--optics", metavar="DIR", help="output folder of `troughscan optics` (default: none)")
    p.add_argument(
        "--compare-paper",
        action="store_true",
        help="print the paper's values (Guidi et al. 2020, Tables 3, 5, 6) beside ours (default: off)",
    )
    add_config(
        p,
        help="study configuration: the verdict's tolerances from its [tolerances] table "
        "(default: rms_deviation_mm = 5, abs_delta_x_mm = 10)",
    )
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan report``; returns 0 once the report is written (whatever the verdict: it is in
    the page, on the terminal and in ``F_tables/manifest.json``)."""
    from ..report.config import StudyConfig, Tolerances
    from ..report.user_report import write_user_report

    tolerances = Tolerances.from_config(StudyConfig.load(args.config) if args.config else None)
    rep = write_user_report(
        args.out,
        registration_dir=args.registration,
        inspection_dir=args.inspection,
        focus_dir=args.focus,
        surface_dir=args.surface,
        optics_dir=args.optics,
        compare_paper=args.compare_paper,
        tolerances=tolerances,
    )
    if not args.quiet:
        print(rep.verdict.summary())
        print(f"report → {rep.html}, tables → {rep.tables_dir}")
    return 0
