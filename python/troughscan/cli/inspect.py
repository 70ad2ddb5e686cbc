"""``troughscan inspect``: best-fit a merged cloud to the reference mesh of its load case and map its
deviations (paper §4.1.1, §4.2; Tables 5/7, Figs. 10/11)."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np

from ..defaults import BESTFIT_MAX_ITERATIONS, INSPECTION_GATE_M, MEASUREMENT_SIGMA_MM
from ..errors import FileFormatError, InputError
from ..inspection.bestfit import inspect
from ..io.inspection_files import read_reference_mesh, read_transform_json, write_inspection_json
from ._flow import alignment_displacement_m, registration_uncertainty
from ._options import (
    GATE,
    UNCERTAINTY_MM,
    add_crop,
    add_length,
    add_out,
    add_overwrite,
    add_quiet,
    add_reference_mesh,
    add_units,
    count,
    run_folder,
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan inspect CLOUD.ply --reference MESH --out DIR …`` to an argparse ``subparsers`` object."""
    p = subparsers.add_parser(
        "inspect",
        help="best-fit a cloud to the reference mesh and map its deviations (Tables 5/7)",
        description="Best-fit a merged cloud to the reference mesh of its load case (RMS point-to-"
        "surface distance, points within the gate), then write DIR/inspection.json, "
        "DIR/aligned.ply (the cloud in the reference frame with a float64 'deviation' "
        "property in m, NaN beyond the gate), PNG deviation maps and DIR/manifest.json (results: "
        "mean_deviation_mm, which `troughscan focus` of DIR/aligned.ply takes as its alignment "
        "displacement). A cloud from a `troughscan register` folder brings its measurement "
        "uncertainty for the 3σ map.",
    )
    p.add_argument("cloud", metavar="CLOUD", help="merged point cloud: PLY, E57, LAS/LAZ, XYZ/PTS/TXT")
    add_reference_mesh(p)
    add_out(p, metavar="DIR", help="output folder (a new one, an empty one, or an earlier run's with --overwrite)")
    add_overwrite(p)
    add_length(p, "--gate", GATE, INSPECTION_GATE_M, "best-fit gate: points farther from the reference are left out")
    add_crop(p)
    p.add_argument(
        "--init",
        metavar="T.json",
        help="initial T_reference_cloud (4x4 JSON, or an earlier inspection.json) (default: identity)",
    )
    p.add_argument(
        "--max-iterations",
        type=count(1),
        default=BESTFIT_MAX_ITERATIONS,
        metavar="N",
        help="iteration limit of the best-fit",
    )
    p.add_argument(
        "--trim-sigma",
        type=float,
        default=3.0,
        metavar="K",
        help="fit only points within K robust σ (default 3; 0: all points within the gate, "
        "the paper's plain least squares)",
    )
    p.add_argument(
        "--parts",
        choices=("scanned", "all"),
        default="scanned",
        help="scanned: rear face and ribs when the mesh carries part labels (default)",
    )
    p.add_argument(
        "--uncertainty-mm",
        type=UNCERTAINTY_MM,
        default=None,
        metavar="LENGTH",
        help="1σ measurement uncertainty for the 3σ map, bare numbers in mm (default: the registration's "
        "uncertainty_mm when CLOUD is a `troughscan register` folder's merged.ply, else "
        f"{MEASUREMENT_SIGMA_MM:g} mm, §3.2.1)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG maps")
    add_units(p)
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan inspect``; returns 0 (converged) or 1 (stopped unconverged; files written)."""
    from ..io.scans import read_points
    from ..progress import progress_bar

    uncertainty_mm, source, note = _uncertainty(args)
    displacement = args.displacement if args.displacement and Path(args.displacement).is_file() else None
    inputs = [args.cloud, args.reference, displacement, args.init, source]
    with run_folder(args, inputs) as folder:
        init = read_transform_json(args.init) if args.init else None
        cloud, props = read_points(args.cloud, units=args.units)
        if cloud.shape[0] == 0:
            raise FileFormatError(args.cloud, "the cloud holds no points")
        mesh = read_reference_mesh(
            args.reference, displacement=args.displacement, scale=args.scale, units=args.mesh_units
        )
        cloud, props, crop = _cropped(args, cloud, props, mesh, init)
        with (
            warnings.catch_warnings(record=True) as caught,
            progress_bar(4, "best-fit", not args.quiet, unit="step") as bar,
        ):
            warnings.simplefilter("always")
            result = inspect(
                cloud,
                mesh,
                gate=args.gate,
                init=init,
                max_iterations=args.max_iterations,
                parts=args.parts,
                trim_sigma=args.trim_sigma,
                progress=bar,
            )
        figures = write_outputs(
            folder,
            cloud,
            props,
            result,
            uncertainty_mm,
            note,
            inputs=(args.cloud, args.reference),
            figures=not args.no_figures,
            name=Path(args.cloud).stem,
        )
        folder.results["crop"] = crop
    if not args.quiet:
        for w in caught:
            print(f"warning: {w.message}")
        print(f"3σ map: measurement uncertainty {uncertainty_mm:.2f} mm (1σ), {note}")
        _print_summary(result, folder.final, figures)
    return 0 if result.converged else 1


def write_outputs(folder, cloud, props, result, uncertainty_mm, uncertainty_note, *, inputs, figures=True, name=None):
    """Write an inspection's stage folder: ``inspection.json``, ``aligned.ply`` (the cloud in the
    reference frame with its ``props`` and the float64 ``deviation`` in m, NaN beyond the gate, and
    ``deviation_mm`` in mm as the scalar field a viewer shows), ``aligned.las`` (the same as LAS, for
    CloudCompare and the vendors' tools), the deviation maps (``figures``; 3σ map with
    ``uncertainty_mm``) and its headline numbers into ``folder.results``; returns the figure paths.

    ``folder`` is a :class:`~troughscan.io.run_folder.RunFolder` or a stage of one; ``inputs`` the
    files read (never written over); ``name`` leads the figures' titles."""
    from ..io.las import write_las
    from ..io.ply import write_points_ply
    from ..scanner.scan import Scan

    out = folder.path
    write_inspection_json(out / "inspection.json", result)
    aligned = result.aligned(cloud)
    deviation_mm = (1e3 * result.deviation).astype(np.float64)
    extra = {k: v for k, v in props.items() if k not in ("deviation", "deviation_mm", "analyzed")}
    extra.update(
        {
            "deviation": result.deviation.astype(np.float64),
            "deviation_mm": deviation_mm,
            "analyzed": result.analyzed.astype(np.uint8),
        }
    )
    write_points_ply(
        out / "aligned.ply",
        aligned,
        extra,
        inputs=inputs,
        comments=[
            "troughscan inspect: reference frame, metres; deviation in m, deviation_mm in mm (NaN beyond the gate)"
        ],
    )
    write_las(out / "aligned.las", Scan(points=aligned, name="aligned", extra=dict(extra)), inputs=inputs)
    paths = []
    if figures:
        from ..inspection.maps import save_deviation_maps

        paths = save_deviation_maps(out, aligned, result, uncertainty_mm=uncertainty_mm, name=name)
    s = result.statistics
    folder.results.update(
        {
            "mean_deviation_mm": s.mean_mm,
            "alignment_displacement_m": alignment_displacement_m(s.mean_mm),
            "sigma_mm": s.sigma_mm,
            "rms_mm": s.rms_mm,
            "points_analyzed": s.points_analyzed,
            "converged": bool(result.converged),
            "uncertainty_mm": uncertainty_mm,
            "uncertainty_source": uncertainty_note,
        }
    )
    return paths


def _cropped(args: argparse.Namespace, cloud, props: dict, mesh, init):
    """The cloud and its properties cut to the collector box (``--crop``) at the start pose
    (``--init`` or the identity), and what was kept and cut."""
    from ..geometry.transforms import invert
    from ..pipeline import collector_box

    T0 = np.eye(4) if init is None else np.asarray(init, dtype=np.float64)
    box, floor_y = collector_box(args.crop, mesh, args.crop_margin, cloud, T0)
    crop = {"mode": args.crop, "kept": int(cloud.shape[0]), "cut": 0, "floor_y_m": floor_y, "box": None}
    if box is None:
        return cloud, props, crop
    box = box.posed(invert(T0))
    keep = box.mask(cloud)
    if not keep.any():
        raise InputError(
            "crop",
            f"no point of {args.cloud} lies in the collector box at the start pose: the cloud is not in the "
            "collector frame; align it first (`troughscan run`, or --init T.json) or pass --crop none",
        )
    crop.update(kept=int(keep.sum()), cut=int((~keep).sum()), box=box.to_dict())
    return cloud[keep], {k: v[keep] for k, v in props.items()}, crop


def _uncertainty(args: argparse.Namespace) -> tuple[float, Path | None, str]:
    """The 1σ measurement uncertainty (mm) for the 3σ map, the file it came from, and a note saying
    which: ``--uncertainty-mm``, the registration beside the cloud, or the paper's bound."""
    if args.uncertainty_mm is not None:
        return args.uncertainty_mm, None, "given by --uncertainty-mm"
    found = registration_uncertainty(args.cloud)
    if found is not None:
        return found.value, found.source, f"the registration's, from {found.source}"
    return MEASUREMENT_SIGMA_MM, None, "the default (paper §3.2.1: < 3.2 mm); no registration beside the cloud"


def _print_summary(result, out: Path, figures) -> None:
    """The paper's Table 5/7 row of ``result``, its convergence and weakest direction, and the files written."""
    s = result.statistics
    print(
        f"{s.points_analyzed:,} points analysed, mean {s.mean_mm:.3f} mm, σ {s.sigma_mm:.3f} mm, "
        f"RMS {s.rms_mm:.3f} mm, max {s.max_mm:.2f} mm, min {s.min_mm:.2f} mm; "
        f"{result.iterations} iterations, {'converged' if result.converged else 'NOT converged'}"
    )
    print(
        f"weakest direction: {result.describe_weakest_direction()}"
        + (f"; {len(result.fixed_directions)} direction(s) held fixed" if len(result.fixed_directions) else "")
    )
    print(f"→ {out / 'inspection.json'}, {out / 'aligned.ply'}" + "".join(f", {f.name}" for f in figures))
