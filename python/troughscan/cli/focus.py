"""``troughscan focus``: strip parabola fits of a cloud in the collector frame (paper §4.1.2, Table 6)."""

from __future__ import annotations

import argparse

from ..defaults import FOCAL_LENGTH_M, REAR_OFFSET_M
from ..focus.strips import METHODS, PAPER_STRIP_Z, strip_focus
from ._options import add_out, add_quiet, add_seed, add_units, float_list


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan focus CLOUD.ply --out DIR …`` to an argparse ``subparsers`` object."""
    p = subparsers.add_parser(
        "focus",
        help="strip parabola fits: focus and focal length along the collector (Table 6)",
        description="Cut strips across a cloud in the collector frame (x optical axis, y up, z "
        "along; metres), fit a parabola to each and write DIR/focus.json, "
        "DIR/focus.csv and PNG figures.",
    )
    p.add_argument(
        "cloud", metavar="CLOUD.ply", help="point cloud in the collector frame; a 'part' property drops ribs by label"
    )
    add_out(p, metavar="DIR")
    p.add_argument(
        "--z",
        type=float_list,
        default=PAPER_STRIP_Z,
        metavar="Z1,Z2,...",
        help="strip centres (m), default the paper's 5.8,5.0,3.0,1.0,-1.0,-3.0,-5.0,-5.8;"
        " write --z=-5.8,... when the first is negative",
    )
    p.add_argument("--width", type=float, default=0.05, metavar="M", help="strip width (m)")
    p.add_argument(
        "--nominal-focal-length",
        type=float,
        default=FOCAL_LENGTH_M,
        metavar="M",
        help="design focal length (m), the reference of delta_x",
    )
    p.add_argument(
        "--rear-offset",
        type=float,
        default=REAR_OFFSET_M,
        metavar="M",
        help="scanned face behind the reflective face, metal + film (m)",
    )
    p.add_argument(
        "--alignment-displacement",
        type=float,
        default=0.0,
        metavar="M",
        help="mean displacement left by the alignment, subtracted from the focus (m)",
    )
    p.add_argument(
        "--method",
        choices=METHODS,
        default="orthogonal",
        help="orthogonal: fit the reflective surface modelling the rear offset "
        "(default); vertical: the paper's naive fit",
    )
    p.add_argument("--sigma-clip", type=float, default=3.0, metavar="K", help="outlier rejection threshold in σ")
    p.add_argument(
        "--bootstrap", type=int, default=0, metavar="B", help="bootstrap resamples per strip to check σ (0: off)"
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

    cloud, props = read_points(args.cloud, units=args.units)
    table = strip_focus(
        cloud,
        z=args.z,
        width=args.width,
        nominal_focal_length=args.nominal_focal_length,
        rear_offset=args.rear_offset,
        alignment_displacement=args.alignment_displacement,
        method=args.method,
        parts=props.get("part"),
        sigma_clip=args.sigma_clip,
        bootstrap=args.bootstrap,
        seed=args.seed,
    )
    paths = table.save(args.out)
    if not args.quiet:
        print(table.summary())
        print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0 if all(s.ok for s in table) else 1
