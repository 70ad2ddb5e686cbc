"""``troughscan export``: a surface as a complete optical system for NREL SolTrace (``.stinput`` with
``.csi`` strip profiles) or Tonatiuh++ (``.tnhpp`` with an OBJ mirror and a ``.tnhpps`` script), so
that users trace the measured collector in the tools they know (:mod:`troughscan.io.soltrace`,
:mod:`troughscan.io.tonatiuh`). The optical options are ``troughscan optics``'s own
(:func:`~troughscan.cli.optics.add_optics_options`): the export traces what ``optics`` traces."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ._options import STRIP_WIDTH, Length, add_length, add_quiet, count
from .optics import add_optics_options, load_surface, optical_setup

#: Where the receiver's axis may sit (collector frame), and the spacing asked of a surface model.
RECEIVER_OFFSET = Length("receiver position", 0.0, 10.0, signed=True)
GRID_SPACING = Length("grid spacing", 0.005, 1.0)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan export SURFACE --soltrace F.stinput | --tonatiuh F.tnhpp …``."""
    p = subparsers.add_parser(
        "export",
        help="export a surface with sun, receiver and optics to SolTrace (.stinput) or Tonatiuh++ (.tnhpp)",
        description="Write SURFACE (a DeviationGrid .npz, or a surface model: its .npz or the `troughscan "
        "surface` folder holding it; its mean surface) as a complete system: sun, mirror, receiver tube on "
        "the design focal line (or --receiver-x/-y), optics set explicitly. SolTrace: F.stinput and one "
        "F_stripNNN.csi cubic-spline profile per strip beside it (run SolTrace's strace in that folder). "
        "Tonatiuh++: F.tnhpp, F.obj (triangles with per-vertex normals) and F.tnhpps (a trace script).",
    )
    p.add_argument("surface", metavar="SURFACE", help="DeviationGrid .npz, surface model .npz or folder")
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--soltrace", metavar="F.stinput", help="write a SolTrace system file (and its .csi files)")
    target.add_argument("--tonatiuh", metavar="F.tnhpp", help="write a Tonatiuh++ scene (and its .obj and .tnhpps)")
    add_optics_options(p)
    p.add_argument(
        "--receiver-x",
        type=RECEIVER_OFFSET,
        default=None,
        metavar="LENGTH",
        help="receiver axis x (optical axis) in the collector frame (default: the design focal length)",
    )
    p.add_argument(
        "--receiver-y",
        type=RECEIVER_OFFSET,
        default=0.0,
        metavar="LENGTH",
        help="receiver axis y (across the aperture) in the collector frame (default: 0)",
    )
    add_length(p, "--strip-width", STRIP_WIDTH, 0.25, "SolTrace: largest strip length along the collector")
    p.add_argument(
        "--knots-per-cell",
        type=count(1),
        default=4,
        metavar="K",
        help="SolTrace: spline knots per grid cell across the aperture (default: 4)",
    )
    add_length(p, "--spacing", GRID_SPACING, 0.05, "grid spacing asked of a surface model")
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan export``; returns 0."""
    from ..io.soltrace import write_soltrace
    from ..io.tonatiuh import write_tonatiuh
    from ..surface.grid import DeviationGrid

    surface = load_surface(args.surface)
    grid = surface if isinstance(surface, DeviationGrid) else surface.grid(spacing=args.spacing)
    setup = optical_setup(args)
    x_r = args.receiver_x if args.receiver_x is not None else grid.focal_length
    setup = dataclasses.replace(setup, receiver=dataclasses.replace(setup.receiver, point=(x_r, args.receiver_y, 0.0)))
    inputs = [Path(args.surface)] + ([Path(args.surface) / "surface_model.npz"] if Path(args.surface).is_dir() else [])
    if args.soltrace:
        out = write_soltrace(
            args.soltrace, grid, setup, strip_width=args.strip_width, knots_per_cell=args.knots_per_cell, inputs=inputs
        )
        written = [out.stinput, *out.surface_files]
        what = f"SolTrace system, {len(out.surface_files)} strips of {out.strip_length:.3f} m, {out.knots} knots each"
    else:
        out = write_tonatiuh(args.tonatiuh, grid, setup, inputs=inputs)
        written = [out.scene, out.mesh, out.script]
        what = f"Tonatiuh++ scene, mirror of {out.vertices} vertices and {out.triangles} triangles"
    if not args.quiet:
        tube = f"receiver {1e3 * setup.receiver.diameter:g} mm"
        print(f"{what}: {grid.label or 'surface'}, sun {setup.sun.describe()}, {tube}")
        shown = written if len(written) <= 4 else [*written[:2], f"… ({len(written) - 3} more)", written[-1]]
        print("wrote " + ", ".join(str(w) for w in shown))
    return 0
