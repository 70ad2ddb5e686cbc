"""``troughscan simulate-field --collectors N --out D``: a simulated solar field with its truth
(:mod:`troughscan.field.simulate`), for ``troughscan field D``."""

from __future__ import annotations

import argparse

from ._options import add_out, add_overwrite, add_quiet, add_resolution, add_seed, count
from .optics import ray_count


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan simulate-field --collectors N --out D …`` to argparse ``subparsers``."""
    p = subparsers.add_parser(
        "simulate-field",
        help="simulate a solar field of N collectors with planted shape errors, for `troughscan field`",
        description="N collectors, each under gravity with its own focal-length change, twist and dents, scanned "
        "by the paper's campaign. D holds a campaign folder per collector (as `troughscan simulate` writes it), "
        "reference.ply (the design under gravity), FIELD.toml and truth.json (the planted errors and the planted "
        "surfaces' γ).",
    )
    p.add_argument("--collectors", type=count(1), required=True, metavar="N", help="how many collectors")
    add_out(p, metavar="D", help="output folder (a new one, an empty one, or an earlier run's with --overwrite)")
    add_overwrite(p)
    add_resolution(p, default=32, help="scanner resolution 1/K (default 32: coarse, quick)")
    p.add_argument("--quality", type=count(1), default=4, metavar="Q", help="scanner quality (default 4)")
    p.add_argument(
        "--length", type=float, default=12.0, metavar="M", help="collector length in m, even, 4–12 (default 12)"
    )
    p.add_argument("--rays", type=ray_count, default=None, metavar="N", help="the field's `run --rays` (default run's)")
    p.add_argument("--samples", type=count(0), default=None, metavar="K", help="the field's `run --samples`")
    add_seed(p)
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan simulate-field``; returns 0."""
    from ..field.simulate import field_collector, simulate_field
    from ..progress import progress_bar

    field_collector(args.length)  # refused before the progress bar
    options = {}
    if args.rays is not None:
        options["rays"] = args.rays
    if args.samples is not None:
        options["samples"] = args.samples
    with progress_bar(args.collectors, "collectors", not args.quiet, unit="collector") as bar:
        path = simulate_field(
            args.collectors,
            args.out,
            resolution=args.resolution,
            quality=args.quality,
            seed=args.seed,
            length_m=args.length,
            options=options,
            overwrite=args.overwrite,
            progress=bar,
            argv=getattr(args, "_argv", None),
        )
    if not args.quiet:
        print(f"{args.collectors} collectors → {path}")
    return 0
