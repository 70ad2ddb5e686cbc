"""``troughscan compare``: what changed between two campaigns (two load cases, two dates) along the
design normals, with its LoD95 and significance, the twist θ(z), its rate and the torsional
stiffness GJ given the torque (issue 16)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from ..errors import FileFormatError, InputError
from ._options import Length, add_length, add_out, add_overwrite, add_quiet, add_units, float_list, run_folder

#: The aligned cloud of an ``inspect`` folder, and where a ``run`` folder keeps its stages.
ALIGNED = "aligned.ply"
RUN_INSPECTION = "inspection"
RUN_REGISTRATION = "registration"

RADIUS = Length("cylinder radius", 0.002, 2.0)
DEPTH = Length("cylinder depth", 0.001, 2.0)
SPACING = Length("core-point spacing", 0.002, 5.0)


def _number(text) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def _positive(text) -> float:
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def _z_range(text) -> tuple[float, float]:
    values = float_list(text)
    if len(values) != 2 or values[0] == values[1]:
        raise argparse.ArgumentTypeError(f"expected two different z values Z0,Z1 (m), got {text!r}")
    return values


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan compare A B --out DIR …`` to an argparse ``subparsers`` object."""
    from ..compare.core_points import DEFAULT_SPACING
    from ..compare.m3c2 import DEFAULT_DEPTH, DEFAULT_MIN_POINTS, DEFAULT_RADIUS

    p = subparsers.add_parser(
        "compare",
        help="change between two campaigns along the design normals (M3C2, LoD95), twist and GJ",
        description="Compare two clouds in the collector frame (each an aligned cloud, a `troughscan inspect` "
        "folder or a `troughscan run` folder): at core points on the design surface, the change B − A along the "
        "design normal from cylinders in each cloud, its level of detection at 95 % from both clouds' spread and "
        "counts and both campaigns' registration and alignment uncertainty (read from their folders), whether it "
        "is significant; the rotation of each strip about the axis, the twist rate and, with --torque, the "
        "torsional stiffness GJ. Writes DIR/compare.json, DIR/changes.ply (core points with change, LoD95 and "
        "significance as scalar fields), maps of change and of significant change, the twist plot and "
        "DIR/manifest.json.",
    )
    p.add_argument("a", metavar="A", help="first campaign: aligned cloud, inspect folder or run folder")
    p.add_argument("b", metavar="B", help="second campaign (change = B − A)")
    add_out(p, metavar="DIR", help="output folder (a new one, an empty one, or an earlier run's with --overwrite)")
    add_overwrite(p)
    p.add_argument(
        "--reference",
        metavar="MODEL",
        help="the design the normals come from: collector parameters (Collector.to_dict JSON) or a deviation "
        "grid .npz (its focal length and extent); default the paper's prototype",
    )
    p.add_argument("--torque", type=_number, metavar="N·m", help="torque between the ends (N·m): gives GJ")
    p.add_argument(
        "--model-gj", type=_positive, metavar="N·m²", help="the FE model's torsional stiffness GJ, beside the measured"
    )
    p.add_argument(
        "--twist-z", type=_z_range, metavar="Z0,Z1", help="strips of the twist-rate fit (m), e.g. the loaded span"
    )
    add_length(p, "--radius", RADIUS, DEFAULT_RADIUS, "cylinder radius")
    add_length(p, "--depth", DEPTH, DEFAULT_DEPTH, "cylinder half depth along the normal")
    add_length(p, "--spacing", SPACING, DEFAULT_SPACING, "core-point spacing")
    p.add_argument(
        "--statistic",
        choices=("mean", "median"),
        default="mean",
        help="location of a cylinder (median: robust to outliers) (default: mean)",
    )
    p.add_argument(
        "--min-points",
        type=int,
        default=DEFAULT_MIN_POINTS,
        metavar="N",
        help=f"fewest points of each cloud in a cylinder (default {DEFAULT_MIN_POINTS})",
    )
    add_units(p, "the cloud files")
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def campaign_inputs(arg) -> tuple[Path, Path | None, Path | None]:
    """``(cloud, inspection.json or None, registration.json or None)`` of a campaign argument: an
    aligned cloud file, an ``inspect`` folder (its ``aligned.ply``) or a ``run`` folder (its
    ``inspection/aligned.ply``). The inspection's and registration's JSON are taken from the folders
    that wrote them (the inspect manifest's input cloud names the registration)."""
    from ..io.run_folder import MANIFEST

    path = Path(arg)
    if path.is_dir():
        if (path / RUN_INSPECTION / ALIGNED).is_file():
            reg = path / RUN_REGISTRATION / "registration.json"
            ins = path / RUN_INSPECTION / "inspection.json"
            return path / RUN_INSPECTION / ALIGNED, ins if ins.is_file() else None, reg if reg.is_file() else None
        if not (path / ALIGNED).is_file():
            raise InputError(
                "cloud",
                f"{path} is a folder without {ALIGNED} or {RUN_INSPECTION}/{ALIGNED} (an inspect or run folder)",
            )
        path = path / ALIGNED
    ins = path.parent / "inspection.json"
    if path.name != ALIGNED or not ins.is_file():
        return path, None, None
    reg = None
    manifest = path.parent / MANIFEST
    if manifest.is_file():
        try:
            doc = json.loads(manifest.read_text(encoding="utf-8"))
            inputs = [Path(r["resolved"]) for r in doc.get("inputs", []) if isinstance(r, dict) and "resolved" in r]
        except (OSError, ValueError, TypeError, KeyError):
            inputs = []
        reg = next((q.parent / "registration.json" for q in inputs if (q.parent / "registration.json").is_file()), None)
    return path, ins, reg


def _uncertainty(ins_path, reg_path):
    from ..compare import CampaignUncertainty
    from ..io.inspection_files import read_best_fit_pose

    if ins_path is None:
        return CampaignUncertainty(source="none found (a bare cloud)")
    pose = read_best_fit_pose(ins_path)
    reg = None
    if reg_path is not None:
        try:
            reg = json.loads(Path(reg_path).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise FileFormatError(reg_path, f"cannot read it for the registration residuals ({exc})") from None
    source = str(ins_path) + ("" if reg_path is None else f" and {reg_path}")
    try:
        return CampaignUncertainty.from_inspection(pose, reg, source=source)
    except InputError as exc:
        raise FileFormatError(reg_path or ins_path, str(exc)) from None


def reference_design(path):
    """The design of ``--reference``: a Collector (JSON) or a DeviationGrid (.npz); None: the prototype."""
    from ..collector import Collector
    from ..surface.grid import DeviationGrid

    if path is None:
        return Collector.paper_prototype()
    path = Path(path)
    if path.suffix.lower() == ".npz":
        return DeviationGrid.load(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise FileFormatError(path, f"cannot read collector parameters ({exc})") from None
    try:
        return Collector.from_dict(doc.get("collector", doc) if isinstance(doc, dict) else doc)
    except InputError as exc:
        raise FileFormatError(path, str(exc)) from None


def _label(arg, cloud: Path) -> str:
    """A campaign's name for the figures: the folder given, else the cloud's file name."""
    return Path(arg).name if Path(arg).is_dir() else cloud.stem


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan compare``; returns 0."""
    from ..compare import compare, write_outputs
    from ..io.scans import read_points

    cloud_a, ins_a, reg_a = campaign_inputs(args.a)
    cloud_b, ins_b, reg_b = campaign_inputs(args.b)
    design = reference_design(args.reference)
    inputs = [cloud_a, cloud_b, ins_a, ins_b, reg_a, reg_b, args.reference]
    with run_folder(args, inputs=inputs) as folder:
        ua, ub = _uncertainty(ins_a, reg_a), _uncertainty(ins_b, reg_b)
        a, _ = read_points(cloud_a, units=args.units)
        b, _ = read_points(cloud_b, units=args.units)
        result = compare(
            a,
            b,
            design,
            uncertainty_a=ua,
            uncertainty_b=ub,
            spacing=args.spacing,
            radius=args.radius,
            depth=args.depth,
            statistic=args.statistic,
            min_points=args.min_points,
            torque=args.torque,
            model_gj=args.model_gj,
            twist_z=args.twist_z,
        )
        paths = write_outputs(
            folder.path, result, name=f"{cloud_b.parent.name or cloud_b.stem} − {cloud_a.parent.name or cloud_a.stem}"
        )
        doc = result.to_dict()
        tw = doc["twist"]
        folder.results.update(
            {
                "core_points_with_change": doc["core_points_with_change"],
                "significant_fraction": doc["significant_fraction"],
                "change_median_mm": doc["change"]["median_mm"],
                "lod95_median_mm": doc["lod95"]["median_mm"],
                "twist_rate_mrad_per_m": tw["rate_mrad_per_m"],
                "twist_rate_sigma_mrad_per_m": tw["rate_sigma_mrad_per_m"],
                "gj_N_m2_per_rad": tw["gj_N_m2_per_rad"],
                "gj_sigma_N_m2_per_rad": tw["gj_sigma_N_m2_per_rad"],
            }
        )
    if not args.quiet:
        sig = doc["significant_fraction"]
        print(
            f"compare: {doc['core_points_with_change']:,} core points, change median {doc['change']['median_mm']} mm, "
            f"LoD95 median {doc['lod95']['median_mm']} mm, "
            f"{100 * (sig or 0):.1f} % significant; twist rate {tw['rate_mrad_per_m']:.5f} ± "
            f"{tw['rate_sigma_mrad_per_m']:.5f} mrad/m"
            + (
                f", GJ {tw['gj_N_m2_per_rad']:.4g} ± {tw['gj_sigma_N_m2_per_rad']:.2g} N·m²/rad"
                if tw["gj_N_m2_per_rad"] is not None and math.isfinite(tw["gj_N_m2_per_rad"])
                else ""
            )
        )
        print("wrote " + ", ".join(str(folder.final / p.name) for p in paths.values()))
        bare = [name for name, ins in (("A", ins_a), ("B", ins_b)) if ins is None]
        if bare:
            print(
                f"note: {' and '.join(bare)} is a bare cloud (no inspect folder beside it): its LoD95 holds the "
                "cylinders' spread and counts only, not its registration and alignment uncertainty — pass the "
                "inspect or run folders for the full budget"
            )
    return 0
