"""``troughscan run SCANS --reference MODEL --out DIR``: a site campaign from its scans to the report in
one command — register → align → crop → inspect → focus → surface → optics → report
(:mod:`troughscan.pipeline`).

DIR is one unit (complete with its manifest, or not there) with a folder per stage, each a run
folder of its own that the stage's command reads and can re-run alone: ``registration/``
(``registration.json``, Table 3 inside the collector box; ``merged.ply``, the cropped merged cloud
in the world frame; the residual histograms), ``alignment/`` (``alignment.json``: method,
candidates, fitness, crop counts; ``T_reference_cloud.json``, the ``--init`` of ``inspect``),
``inspection/`` (as ``troughscan inspect`` writes it), ``focus/`` (as ``troughscan focus``
writes it), ``surface/`` (as ``troughscan surface`` writes it: the shape model of the aligned cloud,
its deviation, σ and slope-deviation maps), ``optics/`` (as ``troughscan optics`` writes it: the
intercept factor of that surface with its σ, the design's, the loss), and ``report.html`` with its
tables in ``report_tables/``.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from ..defaults import FOCAL_LENGTH_M, INSPECTION_GATE_M, REAR_OFFSET_M
from ..focus.parabola import alignment_displacement_m
from ._options import (
    FOCAL_LENGTH,
    GATE,
    REAR_OFFSET,
    STRIP_CENTRE,
    STRIP_WIDTH,
    LengthList,
    add_crop,
    add_length,
    add_out,
    add_overwrite,
    add_quiet,
    add_reference_mesh,
    add_seed,
    add_units,
    count,
    run_folder,
)
from .optics import RECEIVER_DIAMETER, ray_count

#: The stage folders of a run, in order.
STAGES = ("registration", "alignment", "inspection", "focus", "surface", "optics")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan run SCANS --reference MODEL --out DIR …`` to argparse ``subparsers``."""
    p = subparsers.add_parser(
        "run",
        help="a site campaign from its scans to the report, in one command",
        description="Register the scans, align the merged cloud to the reference model (found by shape; "
        "or --pairs / --init), crop it to the collector, best-fit it, fit the focus strips, model the "
        "surface, ray-trace its intercept factor and write the report. DIR holds registration/, alignment/, "
        "inspection/, focus/, surface/, optics/ (each a stage folder its own command can re-run), report.html "
        "and report_tables/.",
    )
    p.add_argument("scans", metavar="SCANS", help="an E57 holding every station, or a campaign JSON")
    add_out(p, metavar="DIR", help="output folder (a new one, an empty one, or an earlier run's with --overwrite)")
    add_overwrite(p)
    add_reference_mesh(p)
    p.add_argument(
        "--registered",
        action="store_true",
        help="the scans' poses are final (registered elsewhere): skip the ICP; Table 3 is still measured",
    )
    p.add_argument(
        "--reference-scan", type=count(0), default=1, metavar="K", help="0-based scan whose pose is the world frame"
    )
    add_crop(p)
    p.add_argument("--pairs", metavar="PAIRS.csv", help="picked point pairs: rows x,y,z (cloud), x,y,z (model)")
    p.add_argument("--init", metavar="T.json", help="start pose T_reference_cloud of the merged cloud (4x4 JSON)")
    add_length(p, "--gate", GATE, INSPECTION_GATE_M, "best-fit gate: points farther from the reference are left out")
    p.add_argument(
        "--z",
        type=LengthList(STRIP_CENTRE),
        default=None,
        metavar="Z1,Z2,...",
        help="strip centres (default: midway between the model's ribs and 0.2 m inside its ends — the paper's "
        "eight on the prototype); write --z=-5.8,... when the first is negative",
    )
    add_length(p, "--width", STRIP_WIDTH, 0.05, "strip width along the collector (the paper's 5 cm)")
    add_length(p, "--rear-offset", REAR_OFFSET, REAR_OFFSET_M, "scanned face behind the reflective face")
    add_length(
        p,
        "--focal-length",
        FOCAL_LENGTH,
        None,
        f"design focal length, the reference of Δx; when not given, {FOCAL_LENGTH_M} m if the model's own "
        "surface agrees within 1 %%, else the run stops and asks for it",
    )
    add_length(p, "--receiver-diameter", RECEIVER_DIAMETER, 0.07, "outer diameter of the receiver tube (optics)")
    p.add_argument(
        "--rays", type=ray_count, default=1_000_000, metavar="N", help="rays per trace of the optics stage, e.g. 1e7"
    )
    p.add_argument(
        "--samples",
        type=count(0),
        default=None,
        metavar="K",
        help="posterior samples of the surface traced for γ's measurement σ (default 16)",
    )
    p.add_argument("--compare-paper", action="store_true", help="the paper's values beside ours in the report")
    add_seed(p)
    add_units(p, "the scan files")
    add_quiet(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``troughscan run``; returns 0 when the registration and the best-fit converged and every
    strip was fitted, 1 otherwise (the folder is written, with the failures in it)."""
    from ..scanner.store import ScanStore

    # The scans are read one file at a time into a store on disk and read back memory-mapped by each
    # stage: never the whole campaign in memory (troughscan.memory). Its files go when the run ends.
    with ScanStore() as store:
        return _run(args, store)


def _run(args: argparse.Namespace, store) -> int:
    """:func:`run` with the scans going through ``store``."""
    from .. import optics as optics_stage
    from .. import surface as surface_stage
    from ..io.campaign_files import load_campaign
    from ..io.inspection_files import read_reference_mesh, read_transform_json
    from ..memory import check_run_memory
    from ..pipeline import run_campaign
    from ..report.user_report import write_user_report
    from . import focus, inspect, register

    scans_path = Path(args.scans)
    displacement = args.displacement if args.displacement and Path(args.displacement).is_file() else None
    model_inputs = [p for p in (args.reference, displacement) if p is not None]
    with run_folder(args, inputs=[scans_path, *model_inputs, args.pairs, args.init]) as unit:
        _, scans, files = load_campaign(scans_path, args.units, store=store)
        check_run_memory(max(store.point_counts), len(store))
        inputs = [scans_path] + [unit.add_input(scans_path.parent / f.split("#")[0]) for f in files]
        mesh = read_reference_mesh(
            args.reference, displacement=args.displacement, scale=args.scale, units=args.mesh_units
        )
        init = read_transform_json(args.init) if args.init else None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = run_campaign(
                scans,
                mesh,
                registered=args.registered,
                reference_scan=args.reference_scan,
                crop=args.crop,
                crop_margin=args.crop_margin,
                init=init,
                pairs=args.pairs,
                gate=args.gate,
                z=args.z,
                width=args.width,
                rear_offset=args.rear_offset,
                focal_length=args.focal_length,
                seed=args.seed,
                progress=not args.quiet,
                optics_options={
                    "receiver_diameter": args.receiver_diameter,
                    "rays": args.rays,
                    "samples": args.samples,
                },
            )
        name = scans_path.stem
        reg = result.registration
        with unit.stage("registration", command="register", inputs=inputs) as stage:
            register.write_outputs(stage, reg, scans, files, result.cloud, result.scan_id, inputs)
            stage.results["crop"] = result.crop
        merged = stage.path / "merged.ply"
        with unit.stage("alignment", command="align", inputs=[*inputs, *model_inputs]) as stage:
            _write_alignment(stage, result)
        with unit.stage("inspection", command="inspect", inputs=[merged, *model_inputs]) as stage:
            note = f"the registration's, {unit.final / 'registration' / 'registration.json'}"
            inspect.write_outputs(
                stage,
                result.cloud,
                {"scan": result.scan_id},
                result.inspection,
                reg.uncertainty_mm,
                note,
                inputs=[merged, *model_inputs],
                name=name,
            )
        aligned = stage.path / "aligned.ply"
        with unit.stage("focus", command="focus", inputs=[aligned]) as stage:
            shift = alignment_displacement_m(result.inspection.statistics.mean_mm)
            focus.write_outputs(
                stage,
                result.focus,
                shift,
                "the inspection's mean deviation",
                unit.final / "inspection" / "inspection.json",
                name=name,
            )
            stage.results["nominal_focal_length_m"] = result.nominal_focal_length
            stage.results["model_focal_length_m"] = result.model_focal_length
        with unit.stage("surface", command="surface", inputs=[aligned]) as stage:
            surface_stage.write_outputs(stage, result.surface, name=name)
        model_file = stage.path / "surface_model.npz"
        with unit.stage("optics", command="optics", inputs=[model_file]) as stage:
            optics_stage.write_outputs(stage, result.optics, name=name)
        report = write_user_report(
            unit.path / "report.html",
            registration_dir=unit.path / "registration",
            inspection_dir=unit.path / "inspection",
            focus_dir=unit.path / "focus",
            surface_dir=unit.path / "surface",
            optics_dir=unit.path / "optics",
            compare_paper=args.compare_paper,
            title=f"troughscan: {name}",
            argv=getattr(args, "_argv", None),
        )
        unit.results.update(
            {
                "uncertainty_mm": reg.uncertainty_mm,
                "mean_deviation_mm": float(result.inspection.statistics.mean_mm),
                "rms_deviation_mm": float(result.inspection.statistics.rms_mm),
                "delta_x_mm": [s.delta_x_mm for s in result.focus if s.ok],
                "intercept_factor": result.optics.gamma,
                "intercept_factor_sigma": result.optics.gamma_sigma,
                "intercept_factor_design": result.optics.gamma_design,
                **report.verdict.results(),
                "crop": result.crop,
                "notes": result.notes,
            }
        )
    ok = all(reg.converged) and result.inspection.converged and all(s.ok for s in result.focus)
    if not args.quiet:
        for w in caught:
            print(f"warning: {w.message}")
        for n in result.notes:
            print(n)
        s = result.inspection.statistics
        print(
            f"{len(scans)} scans; uncertainty {reg.uncertainty_mm:.2f} mm; crop kept {result.crop['kept']:,} "
            f"points, cut {result.crop['cut']:,}; deviation mean {s.mean_mm:+.3f} mm, RMS {s.rms_mm:.3f} mm; "
            f"{'converged' if ok else 'NOT all converged'}"
        )
        print(result.focus.summary())
        o = result.optics
        sigma = "" if o.gamma_sigma is None else f" ± {o.gamma_sigma:.4f} (measurement)"
        print(
            f"intercept factor γ = {o.gamma:.4f}{sigma}; design {o.gamma_design:.4f}, loss Δγ = {o.loss:+.4f} "
            f"({o.tally.on_mirror:,} rays, {1e3 * o.receiver.diameter:g} mm tube)"
        )
        print(f"→ {unit.final} (report.html, {', '.join(STAGES)})")
    return 0 if ok else 1


def _write_alignment(stage, result) -> None:
    """``alignment.json`` (method, fitness, coverage, candidates, crop, weak direction) and
    ``T_reference_cloud.json`` (the world → collector transform, as ``inspect --init`` reads it)."""
    from ..io._atomic import write_text_atomic

    summary = result.alignment.summary()
    summary["crop"] = result.crop
    summary["frame"] = "T_reference_cloud: world (the registration's merged.ply) → collector (the reference model)"
    write_text_atomic(stage.path / "alignment.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    T = np.asarray(result.inspection.T_reference_cloud, dtype=np.float64).tolist()
    write_text_atomic(stage.path / "T_reference_cloud.json", json.dumps(T, indent=2) + "\n")
    stage.results.update(
        {
            "method": summary["method"],
            "fitness": summary["fitness"],
            "coverage": summary["coverage"],
            "weak_direction": summary["weak_direction"],
        }
    )
