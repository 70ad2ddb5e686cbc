"""``troughscan register CAMPAIGN --out DIR``: register a campaign's scans into one frame
(paper §3.2.1) and write the merged cloud, ``registration.json`` and Fig. 5a."""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

from ..registration.register import SCHEMES
from ._options import add_out, add_overwrite, add_quiet, add_seed, add_units, count, run_folder

#: What ``troughscan register --help`` says the command reads and writes.
DESCRIPTION = (
    'Read CAMPAIGN.json ({"scans": [{"file", "T_world_scan_approx"}]}, files relative to it), '
    "register every scan into the reference scan's frame and write DIR/merged.ply (world frame, 'scan' "
    "property, 0-based), DIR/registration.json, DIR/residual_histograms.png and DIR/manifest.json "
    "(results: uncertainty_mm, which `troughscan inspect` of DIR/merged.ply takes for its 3σ map)."
)


class _DeprecatedReference(argparse.Action):
    """``register --reference K``: the old spelling of ``--reference-scan K``, accepted for one
    release with a DeprecationWarning (it shared its name with ``inspect --reference MESH``)."""

    def __call__(self, parser, namespace, values, option_string=None):
        warnings.warn(
            "`troughscan register --reference K` is now `--reference-scan K` (a scan index; "
            "`inspect --reference` is a mesh); the old spelling goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        setattr(namespace, self.dest, values)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan register CAMPAIGN.json --out DIR [--reference-scan K]`` to argparse ``subparsers``."""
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
    add_out(p, metavar="DIR", help="output folder (a new one, an empty one, or an earlier run's with --overwrite)")
    add_overwrite(p)
    p.add_argument(
        "--reference-scan",
        type=count(0),
        default=1,
        metavar="K",
        help="0-based index of the reference scan, whose frame is the world (default 1: the paper's scan 2)",
    )
    p.add_argument(
        "--reference", dest="reference_scan", type=count(0), action=_DeprecatedReference, help=argparse.SUPPRESS
    )
    p.add_argument(
        "--scheme",
        choices=SCHEMES,
        default="multiview",
        help="star: each scan to the reference (the paper's); multiview: then all together",
    )
    p.add_argument("--lowpass", action="store_true", help="mild low-pass filter on the scan grid before alignment")
    p.add_argument(
        "--all-points",
        action="store_true",
        help="statistics and merged cloud over everything (default: the collector box when the "
        "campaign describes the collector)",
    )
    p.add_argument("--merge-stride", type=count(1), default=1, metavar="S", help="keep every S-th point in merged.ply")
    add_seed(p)
    add_units(p, "the scan files")
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan register``; returns 0 when every scan converged, 1 otherwise (files are
    written anyway, with ``converged: false``)."""
    from ..scanner.store import ScanStore

    # As in `troughscan run`: the scans go one file at a time into a store on disk and are read back
    # memory-mapped, never the whole campaign in memory (troughscan.memory); the store goes at the end.
    with ScanStore() as store:
        return _run(args, store)


def _run(args: argparse.Namespace, store) -> int:
    """:func:`run` with the scans going through ``store``."""
    from ..io.campaign_files import load_campaign
    from ..memory import check_run_memory
    from ..progress import progress_bar
    from ..registration.merge import collector_region, merge_scans
    from ..registration.register import register_scans

    path = Path(args.campaign)
    with run_folder(args, inputs=[path]) as folder:
        doc, scans, files = load_campaign(path, args.units, store=store)
        check_run_memory(max(store.point_counts), len(store))
        inputs = [path] + [folder.add_input(path.parent / f.split("#")[0]) for f in files]
        region = None
        if not args.all_points and isinstance(doc.get("collector"), dict):
            region = collector_region(doc["collector"])
        t0 = time.perf_counter()
        with progress_bar(3 * len(scans) + 1, "registering", not args.quiet) as bar:
            reg = register_scans(
                scans,
                reference=args.reference_scan,
                scheme=args.scheme,
                lowpass=args.lowpass,
                residual_region=region,
                seed=args.seed,
                progress=bar,
            )
        t1 = time.perf_counter()
        pts, ids = merge_scans(scans, reg.T_world_scan, region=region, stride=args.merge_stride)
        sigmas = write_outputs(folder, reg, scans, files, pts, ids, inputs)
        scope = "the collector box" if region is not None else "all overlap, the room included"
        folder.results["residual_scope"] = scope
    if not args.quiet:
        print(
            f"{len(scans)} scans registered ({reg.scheme}) in {t1 - t0:.1f} s; residual σ "
            f"{min(sigmas):.2f}–{max(sigmas):.2f} mm, uncertainty {reg.uncertainty_mm:.2f} mm → {folder.final}"
        )
        if region is None and not args.all_points:
            print(
                "note: Table 3 and merged.ply cover all overlap, the room included (the campaign does not "
                "describe the collector); `troughscan run` measures them inside the collector box"
            )
    return 0 if all(reg.converged) else 1


def write_outputs(folder, reg, scans, files, points, scan_id, inputs) -> list[float]:
    """Write a registration's stage folder: ``merged.ply`` (``points`` in the world frame with their
    0-based ``scan_id``), ``registration.json`` and the residual histograms (Fig. 5a), and its
    headline numbers into ``folder.results``; returns the per-scan residual σ (mm).

    ``folder`` is a :class:`~troughscan.io.run_folder.RunFolder` or a stage of one; ``files`` the
    scan files as the campaign lists them; ``inputs`` the files read (never written over)."""
    from ..io.ply import write_points_ply
    from ..io.registration_files import write_registration_json
    from ..registration.figures import plot_residual_histograms

    write_points_ply(
        folder.path / "merged.ply",
        points,
        {"scan": scan_id},
        inputs=inputs,
        comments=[
            "troughscan registered campaign",
            "frame: world (reference scan's pose), metres",
            f"reference_scan {reg.reference} (0-based)",
        ],
    )
    write_registration_json(reg, folder.path / "registration.json", files)
    names = [s.name or Path(f).stem for s, f in zip(scans, files)]
    plot_residual_histograms(reg, folder.path / "residual_histograms.png", names=names)
    sigmas = [r.sigma_mm for r in reg.residuals]
    folder.results.update(
        {
            "uncertainty_mm": reg.uncertainty_mm,
            "residual_sigma_mm": [min(sigmas), max(sigmas)],
            "reference_scan": int(reg.reference),
            "scans": len(scans),
            "converged": bool(all(reg.converged)),
        }
    )
    return sigmas
