"""``troughscan report``: the HTML report assembled from the outputs of register, inspect and focus."""

from __future__ import annotations

import argparse

from ._options import add_out, add_quiet


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan report --out F.html [--registration D] [--inspection D] [--focus D]``."""
    p = subparsers.add_parser("report", help="assemble the HTML report from register/inspect/focus outputs")
    add_out(p, help="report file (HTML)")
    p.add_argument("--registration", help="output directory of `troughscan register`")
    p.add_argument("--inspection", help="output directory of `troughscan inspect`")
    p.add_argument("--focus", help="output directory of `troughscan focus`")
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan report``; returns 0."""
    from ..report.html import report_from_outputs

    path = report_from_outputs(
        args.out, registration_dir=args.registration, inspection_dir=args.inspection, focus_dir=args.focus
    )
    if not args.quiet:
        print(f"report → {path}")
    return 0
