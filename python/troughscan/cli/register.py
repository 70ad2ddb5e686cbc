"""``troughscan register CAMPAIGN --out DIR``: register a campaign's scans into one frame
(paper §3.2.1) and write the merged cloud, ``registration.json`` and Fig. 5a."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..registration.register import SCHEMES
from ._options import add_out, add_quiet, add_seed, add_units

#: What ``troughscan register --help`` says the command reads and writes.
DESCRIPTION = (
    'Read CAMPAIGN.json ({"scans": [{"file", "T_world_scan_approx"}]}, files relative to it), '
    "register every scan into the reference scan's frame and write DIR/merged.ply (world frame, 'scan' "
    "property, 0-based), DIR/registration.json and DIR/residual_histograms.png."
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan register CAMPAIGN.json --out DIR [--reference K]`` to argparse ``subparsers``."""
    p = subparsers.add_parser(
        "register",
        description=DESCRIPTION,
        help="register the scans of a campaign into one frame (ICP; Table 3, Fig. 5)",
    )
    p.add_argument(
        "campaign",
        metavar="CAMPAIGN.json",
        help="campaign JSON, or a multi-scan file (E57) whose header poses are the approximate poses",
    )
    add_out(p, metavar="DIR")
    p.add_argument(
        "--reference",
        type=int,
        default=1,
        metavar="K",
        help="0-based index of the reference scan (default 1: the paper's scan 2)",
    )
    p.add_argument("--scheme", choices=SCHEMES, default="multiview")
    p.add_argument("--lowpass", action="store_true", help="mild low-pass filter on the scan grid before alignment")
    p.add_argument(
        "--all-points",
        action="store_true",
        help="statistics and merged cloud over everything (default: the collector box when the "
        "campaign describes the collector)",
    )
    p.add_argument("--merge-stride", type=int, default=1, metavar="S", help="keep every S-th point in merged.ply")
    add_seed(p)
    add_units(p, "the scan files")
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan register``; returns 0 when every scan converged, 1 otherwise (files are
    written anyway, with ``converged: false``)."""
    from ..io.campaign_files import load_campaign
    from ..io.ply import write_points_ply
    from ..io.registration_files import write_registration_json
    from ..progress import progress_bar
    from ..registration.figures import plot_residual_histograms
    from ..registration.merge import collector_region, merge_scans
    from ..registration.register import register_scans

    path = Path(args.campaign)
    doc, scans, files = load_campaign(path, args.units)
    region = None
    if not args.all_points and isinstance(doc.get("collector"), dict):
        region = collector_region(doc["collector"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with progress_bar(3 * len(scans) + 1, "registering", not args.quiet) as bar:
        reg = register_scans(
            scans,
            reference=args.reference,
            scheme=args.scheme,
            lowpass=args.lowpass,
            residual_region=region,
            seed=args.seed,
            progress=bar,
        )
    t1 = time.perf_counter()
    pts, ids = merge_scans(scans, reg.T_world_scan, region=region, stride=max(1, args.merge_stride))
    inputs = [path] + [path.parent / f.split("#")[0] for f in files]
    write_points_ply(
        out / "merged.ply",
        pts,
        {"scan": ids},
        inputs=inputs,
        comments=[
            "troughscan registered campaign",
            "frame: world (reference scan's pose), metres",
            f"reference_scan {reg.reference} (0-based)",
        ],
    )
    write_registration_json(reg, out / "registration.json", files)
    plot_residual_histograms(reg, out / "residual_histograms.png", names=[Path(f).stem for f in files])
    if not args.quiet:
        print(
            f"{len(scans)} scans registered ({reg.scheme}) in {t1 - t0:.1f} s; residual σ "
            f"{min(r.sigma_mm for r in reg.residuals):.2f}–{max(r.sigma_mm for r in reg.residuals):.2f} mm, "
            f"uncertainty {reg.uncertainty_mm:.2f} mm → {out}"
        )
    return 0 if all(reg.converged) else 1
