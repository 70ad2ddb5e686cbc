"""The demo's report: the paper's tables and figures for each load case, side by side with the
paper's values, plus what only a simulation can show — how well each step recovered the truth."""

from __future__ import annotations

from pathlib import Path

from . import paper
from .html import HtmlReport, add_focus_section, add_inspection_section, add_registration_section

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
        _truth_section(rep, s["truth"], prefix)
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
