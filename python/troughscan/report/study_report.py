"""The demo's report: the paper's tables and figures for each load case, side by side with the
paper's values, plus what only a simulation can show — how well each step recovered the truth."""

from __future__ import annotations

from pathlib import Path

from . import paper
from .html import (
    HtmlReport,
    add_compare_section,
    add_focus_section,
    add_inspection_section,
    add_optics_section,
    add_registration_section,
    add_surface_section,
)
from .truth import SHAPE_COVERAGE_K

LOAD_CASE_TITLES = {"gravity": "Gravity only", "torsion": "Gravity + torsion"}


def write_study_report(study, out_dir) -> Path:
    """Write ``out_dir/report.html`` from a :class:`~troughscan.study.StudyResult` whose stage
    files (PNG, JSON) are already in ``out_dir/<load case>/``."""
    out = Path(out_dir)
    rep = HtmlReport("troughscan — the reference study on the simulated prototype")
    rep.paragraph(
        "Guidi et al., “Laser Scanner-Based 3D Digitization for the Reflective Shape Measurement of a "
        "Parabolic Trough Collector”, Energies 2020, 13, 5607 — repeated end to end on a simulated "
        "12 m prototype scanned by a simulated Faro Focus3D 120S from the paper's 12 stations. Paper "
        "values are printed beside ours; the last section of each load case compares every step with "
        "the planted truth."
    )
    for name, case in study.cases.items():
        s = case.summary
        prefix = f"{name}-"
        rep.heading(LOAD_CASE_TITLES.get(name, name), level=2, id=f"{prefix}case")
        add_registration_section(rep, s["registration"], out / name / "registration", prefix, compare_paper=True)
        table_name, table = paper.INSPECTION_TABLES[name]
        add_inspection_section(rep, s["inspection"], out / name / "inspection", table_name, prefix, paper_table=table)
        add_focus_section(rep, s["focus"], out / name / "focus", prefix, compare_paper=True)
        if "surface" in s:
            add_surface_section(
                rep, _stage_doc(out / name / "surface" / "surface.json", s["surface"]), out / name / "surface", prefix
            )
        if "optics" in s:
            add_optics_section(rep, s["optics"], out / name / "optics", prefix)
        _truth_section(rep, s["truth"], prefix)
    if getattr(study, "comparison", None) is not None:
        rep.heading("Torsion minus gravity", level=2, id="tmg-case")
        add_compare_section(rep, study.comparison.to_dict(), out / "compare", "tmg-", study.comparison.truth)
    _optics_summary(rep, study)
    _run_section(rep, study)
    return rep.write(out / "report.html")


def _truth_section(rep: HtmlReport, truth: dict, prefix: str) -> None:
    rep.heading("Known truth: planted vs recovered", level=3, id=f"{prefix}truth")
    rep.table(
        f"{prefix}truth-poses",
        "Registration: each scan's pose relative to the reference scan vs truth",
        ["scan", "rotation error (°)", "max displacement on the collector (mm)"],
        [[p["scan"], p["rotation_deg"], p["max_displacement_mm"]] for p in truth["registration"]],
    )
    b = truth["bestfit"]
    rep.table(
        f"{prefix}truth-bestfit",
        "Best-fit transform (cloud → reference) vs truth",
        ["quantity", "value"],
        [
            ["rotation error (°)", b["rotation_deg"]],
            ["max displacement on the collector (mm)", b["max_displacement_mm"]],
        ],
    )
    de = truth["deviation_error"]
    rep.table(
        f"{prefix}truth-deviation",
        "Measured minus true deviation of every analysed point (same alignment)",
        ["quantity", "value"],
        [
            ["mean (mm)", de["mean_mm"]],
            ["σ (mm)", de["sigma_mm"]],
            ["median |error| (mm)", de["median_abs_mm"]],
            ["points", de["points"]],
        ],
    )
    rep.paragraph(
        "The best-fit is rigid; the as-built shape is not. Part of the planted deviation (focal lengths, "
        "dents) is absorbed by the alignment, as it was in the paper. 'As aligned' columns apply the "
        "best-fit's alignment to the truth, isolating what the measurement itself adds.",
        cls="note",
    )
    rep.table(
        f"{prefix}truth-dents",
        "Planted dents: mean deviation within half the dent radius",
        [
            "centre (y, z) m",
            "radius (m)",
            "amplitude (mm)",
            "points",
            "true mean (mm)",
            "true mean as aligned (mm)",
            "measured mean (mm)",
        ],
        [
            [
                f"({d['center_yz_m'][0]:.2f}, {d['center_yz_m'][1]:.2f})",
                d["radius_m"],
                d["amplitude_mm"],
                d["points"],
                d["true_mean_deviation_mm"],
                d["true_mean_deviation_as_aligned_mm"],
                d["measured_mean_deviation_mm"],
            ]
            for d in truth["dents"]
        ],
    )
    rep.table(
        f"{prefix}truth-focus",
        "Focal length per strip: planted, same fit on noise-free points, measured",
        [
            "z (m)",
            "planted f (mm)",
            "noise-free fit f (mm)",
            "noise-free as aligned (mm)",
            "measured f (mm)",
            "σ (mm)",
            "error vs noise-free as aligned (mm)",
            "error vs planted (mm)",
        ],
        [
            [
                f["z_m"],
                f["planted_focal_length_mm"],
                f["noise_free_fit_focal_length_mm"],
                f["noise_free_fit_as_aligned_mm"],
                f["measured_focal_length_mm"],
                f["measured_sigma_mm"],
                f["error_vs_noise_free_as_aligned_mm"],
                f["error_vs_planted_mm"],
            ]
            for f in truth["focus"]
        ],
    )
    _shape_truth_tables(rep, truth, prefix)


def _stage_doc(path: Path, fallback: dict) -> dict:
    """The stage's JSON as written (what the user report reads), else the summary kept in results.json."""
    import json

    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return fallback


def _optics_summary(rep: HtmlReport, study) -> None:
    """Both load cases side by side: γ measured (with its σ), planted, design, and the loss."""
    rows = []
    for name, case in study.cases.items():
        t = case.summary.get("truth", {}).get("optics")
        if not t:
            continue
        rows.append(
            [
                LOAD_CASE_TITLES.get(name, name),
                100 * t["intercept_factor_measured"],
                None if t["intercept_factor_measured_sigma"] is None else 100 * t["intercept_factor_measured_sigma"],
                100 * t["intercept_factor_planted"],
                100 * t["intercept_factor_design"],
                100 * t["loss_measured"],
                100 * t["loss_planted"],
                t["error_in_uncertainty"],
                t["within_uncertainty"],
            ]
        )
    if not rows:
        return
    rep.heading("Optics of both load cases", level=2, id="optics-summary")
    rep.table(
        "optics-summary",
        "Intercept factor γ: the measured surface (σ over posterior samples), the exact planted surface and the "
        "design, traced with the same sun, receiver and rays",
        [
            "load case",
            "γ measured (%)",
            "σ measured (%)",
            "γ planted (%)",
            "γ design (%)",
            "loss measured (%)",
            "loss planted (%)",
            "error / uncertainty",
            f"within {SHAPE_COVERAGE_K:g}× uncertainty",
        ],
        rows,
    )


def _shape_truth_tables(rep: HtmlReport, truth: dict, prefix: str) -> None:
    """The fitted surface and its γ against the planted surface (when the study ran those stages)."""
    st = truth.get("surface")
    if st:
        k = st["coverage_factor_k"]
        rows = []
        for name, label, unit in (
            ("deviation", "deviation d", "mm"),
            ("sdx", "transverse slope SDx", "mrad"),
            ("sdy", "axial slope SDy", "mrad"),
        ):
            rows.append(
                [
                    label,
                    st[f"{name}_rms_error_{unit}"],
                    st[f"{name}_max_abs_error_{unit}"],
                    st[f"{name}_median_sigma_{unit}"],
                    st[f"{name}_within_1sigma"],
                    st[f"{name}_within_{k:g}sigma"],
                    unit,
                ]
            )
        rep.table(
            f"{prefix}truth-surface",
            f"Surface model vs the planted surface at the {st['nodes']:,} grid nodes (the planted one in the "
            "best-fit's frame)",
            ["quantity", "RMS error", "max |error|", "median σ", "within 1σ", f"within {k:g}σ", "unit"],
            rows,
            note="A calibrated posterior has ≈ 68 % of its nodes within 1σ and ≈ 95 % within 2σ.",
        )
        rep.table(
            f"{prefix}truth-sd",
            "RMS slope deviation over the grid: the fitted mean and the planted surface (mrad)",
            ["quantity", "fitted mean", "planted"],
            [
                ["SDx RMS (mrad)", st["sdx_rms_fitted_mean_mrad"], st["sdx_rms_planted_mrad"]],
                ["SDy RMS (mrad)", st["sdy_rms_fitted_mean_mrad"], st["sdy_rms_planted_mrad"]],
            ],
        )
    ot = truth.get("optics")
    if ot:
        pct = lambda v: None if v is None else 100 * v  # noqa: E731
        rep.table(
            f"{prefix}truth-optics",
            "Intercept factor: measured surface vs the exact planted surface, same sun, receiver and rays",
            ["quantity", "value"],
            [
                ["γ measured (%)", pct(ot["intercept_factor_measured"])],
                ["σ measured, posterior samples (%)", pct(ot["intercept_factor_measured_sigma"])],
                ["Monte-Carlo standard error (%)", pct(ot["intercept_factor_measured_se"])],
                ["γ planted, true frame (%)", pct(ot["intercept_factor_planted"])],
                ["γ planted, as aligned (%)", pct(ot.get("intercept_factor_planted_as_aligned"))],
                ["γ design (%)", pct(ot["intercept_factor_design"])],
                ["error γ measured − γ planted (%)", pct(ot["error"])],
                ["error / uncertainty", ot["error_in_uncertainty"]],
                [f"within {ot['coverage_factor_k']:g}× the uncertainty", ot["within_uncertainty"]],
            ],
        )


def _run_section(rep: HtmlReport, study) -> None:
    rep.heading("Run", level=2, id="run")
    run = study.run
    rows = [[k, v] for k, v in run.items() if k != "seconds"]
    rep.table(
        "run-parameters",
        "Parameters, versions and seeds of this run (re-run with config.toml)",
        ["parameter", "value"],
        rows,
    )
    rows = []
    for case, secs in run.get("seconds", {}).items():
        for stage, s in secs.items():
            rows.append([f"{case}: {stage}", s])
    rep.table("run-timings", "Wall time of each stage (s)", ["stage", "seconds"], rows)
