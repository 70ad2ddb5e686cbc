"""``troughscan surface``: the measured surface — a Gaussian-process shape model of an aligned
cloud with slope-deviation maps in mrad (issue 13)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..errors import FileFormatError, InputError
from ._options import (
    STRIP_CENTRE,
    LengthList,
    add_out,
    add_overwrite,
    add_quiet,
    add_seed,
    add_units,
    count,
    run_folder,
)

#: The file of an inspection stage folder the command reads when CLOUD is that folder.
ALIGNED = "aligned.ply"


def _positive_float(text) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan surface CLOUD --out DIR …`` to an argparse ``subparsers`` object."""
    p = subparsers.add_parser(
        "surface",
        help="shape model of the reflector: deviation and slope-deviation (mrad) maps with σ",
        description="Fit the normal deviation d(y, z) of the reflective surface from the design parabola to "
        "a cloud in the collector frame (a `troughscan inspect` folder or its aligned.ply) as a Gaussian "
        "process (binned statistics, reduced-rank Matérn-5/2 basis, hyperparameters by marginal likelihood) "
        "and write DIR/surface.json (kernel, SDx/SDy RMS with σ, per-bay table, focal length per strip), "
        "DIR/surface.npz (grid of mean, σ and slopes), DIR/surface_model.npz (the model, for the optics), "
        "PNG maps and DIR/manifest.json.",
    )
    p.add_argument(
        "cloud", metavar="CLOUD", help=f"point cloud in the collector frame, or an inspect folder ({ALIGNED})"
    )
    add_out(p, metavar="DIR", help="output folder (a new one, an empty one, or an earlier run's with --overwrite)")
    add_overwrite(p)
    p.add_argument(
        "--collector", metavar="FILE.json", help="collector parameters (Collector.to_dict JSON); default the prototype"
    )
    p.add_argument(
        "--cell", type=_positive_float, default=0.03, metavar="M", help="binning cell size in metres (default 0.03)"
    )
    p.add_argument(
        "--min-lengthscale",
        type=_positive_float,
        default=0.3,
        metavar="M",
        help="smallest lengthscale the basis represents, metres (default 0.3; smaller: a larger, slower basis)",
    )
    p.add_argument(
        "--tolerance",
        type=_positive_float,
        default=3.0,
        metavar="MRAD",
        help="slope tolerance for the fraction above it (mrad)",
    )
    p.add_argument(
        "--samples", type=count(2), default=64, metavar="N", help="posterior samples for the σ of statistics"
    )
    p.add_argument(
        "--z",
        type=LengthList(STRIP_CENTRE),
        default=None,
        metavar="Z1,Z2,...",
        help="strips whose focal length is read from the surface (default the paper's eight)",
    )
    add_seed(p, help="seed of the posterior samples")
    add_units(p)
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def _cloud_path(cloud) -> Path:
    path = Path(cloud)
    if path.is_dir():
        inner = path / ALIGNED
        if not inner.is_file():
            raise InputError("cloud", f"{path} is a folder without {ALIGNED} (expected a `troughscan inspect` folder)")
        return inner
    return path


def _collector(path):
    from ..collector import Collector

    if path is None:
        return Collector()
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise FileFormatError(path, f"cannot read collector parameters ({exc})") from None
    return Collector.from_dict(doc.get("collector", doc) if isinstance(doc, dict) else doc)


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan surface``; returns 0."""
    from ..io.scans import read_points
    from ..progress import progress_bar
    from ..surface import fit_surface, write_outputs
    from ..surface.fit import MAX_REJECTION_ROUNDS

    cloud_path = _cloud_path(args.cloud)
    collector = _collector(args.collector)
    with run_folder(args, inputs=[cloud_path, args.collector]) as folder:
        cloud, _ = read_points(cloud_path, units=args.units)
        with progress_bar(2 + MAX_REJECTION_ROUNDS, "surface fit", not args.quiet, unit="step") as bar:
            model = fit_surface(cloud, collector, cell=args.cell, min_lengthscale=args.min_lengthscale, progress=bar)
        paths = write_outputs(
            folder,
            model,
            name=cloud_path.stem,
            tolerance_mrad=args.tolerance,
            samples=args.samples,
            seed=args.seed,
            strip_z=args.z,
        )
    if not args.quiet:
        r = folder.results
        print(
            f"surface: SDx RMS {r['sdx_rms_mrad']:.3f} ± {r['sdx_rms_sigma_mrad']:.3f} mrad, "
            f"SDy RMS {r['sdy_rms_mrad']:.3f} ± {r['sdy_rms_sigma_mrad']:.3f} mrad, "
            f"{100 * r['sdx_fraction_above_tolerance']:.1f} % of the aperture above "
            f"{r['tolerance_mrad']:g} mrad (SDx); "
            f"noise σ {r['noise_sigma_mm']:.2f} mm, fit {r['fit_seconds']:.1f} s"
        )
        print("wrote " + ", ".join(str(folder.final / p.name) for p in paths.values()))
    return 0
