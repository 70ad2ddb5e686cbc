"""``troughscan focus``: strip parabola fits of a cloud in the collector frame (paper §4.1.2, Table 6)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..defaults import FOCAL_LENGTH_M, REAR_OFFSET_M
from ..focus.strips import METHODS, PAPER_STRIP_Z, strip_focus
from ._flow import inspection_displacement, inspection_pose
from ._options import (
    ALIGNMENT_DISPLACEMENT,
    FOCAL_LENGTH,
    REAR_OFFSET,
    STRIP_CENTRE,
    STRIP_WIDTH,
    LengthList,
    add_length,
    add_out,
    add_overwrite,
    add_quiet,
    add_seed,
    add_units,
    count,
    run_folder,
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan focus CLOUD.ply --out DIR …`` to an argparse ``subparsers`` object."""
    p = subparsers.add_parser(
        "focus",
        help="strip parabola fits: focus and focal length along the collector (Table 6)",
        description="Cut strips across a cloud in the collector frame (x optical axis, y up, z "
        "along; metres), fit a parabola to each and write DIR/focus.json, "
        "DIR/focus.csv, PNG figures and DIR/manifest.json. A cloud from a `troughscan inspect` folder "
        "(aligned.ply) brings its alignment displacement (the mean deviation) and the best-fit's pose, "
        "which gives each strip's Δx its alignment σ (the uncertainty budget).",
    )
    p.add_argument(
        "cloud", metavar="CLOUD.ply", help="point cloud in the collector frame; a 'part' property drops ribs by label"
    )
    add_out(p, metavar="DIR", help="output folder (a new one, an empty one, or an earlier run's with --overwrite)")
    add_overwrite(p)
    p.add_argument(
        "--z",
        type=LengthList(STRIP_CENTRE),
        default=PAPER_STRIP_Z,
        metavar="Z1,Z2,...",
        help="strip centres along the collector, lengths with unit or bare metres; default the paper's "
        "5.8,5.0,3.0,1.0,-1.0,-3.0,-5.0,-5.8; write --z=-5.8,... when the first is negative",
    )
    add_length(p, "--width", STRIP_WIDTH, 0.05, "strip width along the collector (the paper's 5 cm)")
    add_length(
        p, "--nominal-focal-length", FOCAL_LENGTH, FOCAL_LENGTH_M, "design focal length, the reference of delta_x"
    )
    add_length(p, "--rear-offset", REAR_OFFSET, REAR_OFFSET_M, "scanned face behind the reflective face, metal + film")
    p.add_argument(
        "--alignment-displacement",
        type=ALIGNMENT_DISPLACEMENT,
        default=None,
        metavar="LENGTH",
        help="mean displacement left by the alignment, subtracted from the focus; a length with unit "
        "(0.2mm) or bare metres (default: the mean deviation of the inspection when CLOUD is a "
        "`troughscan inspect` folder's aligned.ply, else 0)",
    )
    p.add_argument(
        "--method",
        choices=METHODS,
        default="orthogonal",
        help="orthogonal: fit the reflective surface modelling the rear offset "
        "(default); vertical: the paper's naive fit",
    )
    p.add_argument(
        "--sigma-clip", type=float, default=3.0, metavar="K", help="outlier rejection threshold in σ (default 3)"
    )
    p.add_argument(
        "--bootstrap", type=count(0), default=0, metavar="B", help="bootstrap resamples per strip to check σ (0: off)"
    )
    add_seed(p, help="bootstrap seed")
    add_units(p)
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan focus``; returns 0 when every strip was fitted, 1 when some failed (their
    rows carry the error; every file is written anyway)."""
    from ..io.scans import read_points
    from ..progress import progress_bar

    displacement, source, note = _alignment_displacement(args)
    pose, pose_source = inspection_pose(args.cloud)
    with run_folder(args, inputs=[args.cloud, source, pose_source]) as folder:
        cloud, props = read_points(args.cloud, units=args.units)
        with progress_bar(len(args.z) + (pose is not None), "strip fits", not args.quiet, unit="step") as bar:
            table = strip_focus(
                cloud,
                z=args.z,
                width=args.width,
                nominal_focal_length=args.nominal_focal_length,
                rear_offset=args.rear_offset,
                alignment_displacement=displacement,
                alignment=pose,
                method=args.method,
                parts=props.get("part"),
                sigma_clip=args.sigma_clip,
                bootstrap=args.bootstrap,
                seed=args.seed,
                progress=bar,
            )
        paths = write_outputs(folder, table, displacement, note, pose_source, name=Path(args.cloud).stem)
    if not args.quiet:
        print(f"alignment displacement {1e3 * displacement:+.3f} mm, {note}")
        if pose_source is not None:
            print(f"Δx budget: the best-fit pose and covariance from {pose_source}")
        print(table.summary())
        print("wrote " + ", ".join(str(folder.final / p.name) for p in paths.values()))
    return 0 if all(s.ok for s in table) else 1


def write_outputs(folder, table, displacement: float, displacement_note: str, pose_source=None, *, name=None) -> dict:
    """Write a focus stage folder: Table 6 (``focus.json``, ``focus.csv``) and its figures
    (Figs. 14/15; ``name`` leads their titles), and its headline numbers into ``folder.results``;
    returns the paths written by kind.

    ``displacement`` is the alignment displacement subtracted from the focus (m) and
    ``displacement_note`` where it came from; ``pose_source`` the file of the best-fit pose whose
    covariance went into the Δx budget, if any."""
    paths = table.save(folder.path, name=name)
    fitted = [s for s in table if s.ok]
    folder.results.update(
        {
            "alignment_displacement_m": displacement,
            "alignment_displacement_source": displacement_note,
            "alignment_budget_from": None if pose_source is None else str(pose_source),
            "strips": len(table.strips),
            "strips_fitted": len(fitted),
            "delta_x_mm": [s.delta_x_mm for s in fitted],
            "delta_x_sigma_total_mm": [s.delta_x_sigma_total_mm for s in fitted],
        }
    )
    return paths


def _alignment_displacement(args: argparse.Namespace):
    """The alignment displacement (m) subtracted from the focus, the file it came from, and a note
    saying which: ``--alignment-displacement``, the inspection beside the cloud, or none (0)."""
    if args.alignment_displacement is not None:
        return args.alignment_displacement, None, "given by --alignment-displacement"
    found = inspection_displacement(args.cloud)
    if found is not None:
        return found.value, found.source, f"the inspection's mean deviation, from {found.source}"
    return 0.0, None, "none (no inspection beside the cloud)"
