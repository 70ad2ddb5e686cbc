"""``troughscan simulate``: the paper's 12-station scan campaign of the simulated prototype (or a plan's stations,
``--stations``), written to files."""

from __future__ import annotations

import argparse
import time

from ._options import add_out, add_overwrite, add_quiet, add_resolution, add_seed, count, run_folder


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan simulate --out DIR …`` to argparse ``subparsers``."""
    p = subparsers.add_parser("simulate", help="simulate the paper's 12-station scan campaign")
    add_out(p, metavar="DIR", help="output folder (a new one, an empty one, or an earlier run's with --overwrite)")
    add_overwrite(p)
    p.add_argument("--load", choices=("gravity", "torsion"), default="gravity", help="load case of the collector")
    add_resolution(p, default=8, help="scanner resolution 1/K (default 8)")
    p.add_argument("--quality", type=count(1), default=4, metavar="Q", help="scanner quality (default 4)")
    add_seed(p)
    p.add_argument("--truth", action="store_true", help="also write per-point ground truth properties")
    p.add_argument(
        "--format",
        choices=("ply", "e57"),
        default="ply",
        help="ply: one file per scan (default); e57: one scans.e57 holding every station",
    )
    p.add_argument(
        "--stations",
        metavar="CAMPAIGN.json",
        help="scan from these stations (a `troughscan plan` folder's campaign.json, with its collector) "
        "instead of the paper's 12",
    )
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan simulate``; returns 0."""
    from ..progress import progress_bar
    from ..scanner.instrument import Scanner
    from ..scanner.simulate import CampaignWriter, load_stations, simulate_campaign

    scanner = Scanner.focus3d_120s(resolution=args.resolution, quality=args.quality)
    campaign = collector = None
    if args.stations is not None:
        campaign, collector = load_stations(args.stations, scanner=scanner, seed=args.seed)
    with run_folder(args, inputs=[args.stations]) as folder:
        t0 = time.perf_counter()
        # Each scan's file is written (in the background) while the next scan is simulated: at most two
        # scans in memory.
        writer = CampaignWriter(folder.path, truth=args.truth, format=args.format, record=folder.record_output)
        with progress_bar(12 if campaign is None else len(campaign), "scanning", not args.quiet) as bar:
            sim = simulate_campaign(
                collector,
                load=args.load,
                scanner=scanner,
                seed=args.seed,
                progress=bar,
                store=writer,
                campaign=campaign,
                truth=args.truth,
            )
        t1 = time.perf_counter()
        writer.finish(sim)
        n = sum(writer.point_counts)
        folder.results.update({"scans": len(writer), "points": n})
    path = folder.final / "campaign.json"
    if not args.quiet:
        print(
            f"{len(writer)} scans, {n:,} points, simulated and written in {t1 - t0:.1f} s, "
            f"finished in {time.perf_counter() - t1:.1f} s → {path}"
        )
    return 0
