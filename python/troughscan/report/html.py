"""The HTML report: one self-contained page (figures embedded as base64 PNG, no external
resources), and the sections of the paper's tables (Table 3, Table 5/7, Table 6) that both
reports share, with the paper's values beside ours when asked (``compare_paper``).

:class:`HtmlReport` is a small builder that also keeps every table it renders (:attr:`HtmlReport.tables`,
for the CSV files); :func:`report_from_outputs` assembles the user's report from the outputs of
``troughscan register``, ``inspect`` and ``focus`` (:mod:`troughscan.report.user_report`).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

from ..errors import InputError
from ..io._atomic import write_text_atomic
from .tables import Table

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;
color:#222}
h1{border-bottom:2px solid #c60;padding-bottom:.2em}h2{margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:1em 0;font-size:.92em}
th,td{border:1px solid #bbb;padding:.25em .6em;text-align:right}
th{background:#f3efe9}td:first-child,th:first-child{text-align:left}
caption{caption-side:top;text-align:left;font-weight:600;padding:.3em 0}
figure{margin:1em 0;display:inline-block;vertical-align:top;max-width:100%}
figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.88em;color:#444;max-width:900px}.note{color:#555;font-size:.9em}.bad{color:#b00}.good{color:#070}
code{background:#f5f5f5;padding:0 .2em}
"""


def fmt(v) -> str:
    """A table cell's text: ``—`` for None and NaN, yes/no, integers with thousands separators, floats
    to 3 decimals (scientific below 1e-3 and from 1e6), anything else HTML-escaped."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        if math.isnan(v):
            return "—"
        a = abs(v)
        if a != 0 and (a < 1e-3 or a >= 1e6):
            return f"{v:.3e}"
        return f"{v:.3f}"
    return html.escape(str(v))


class HtmlReport:
    """Builds one self-contained HTML page.

    Every ``add_*`` call appends to the body in order; :meth:`write` writes the page atomically.
    Tables are ``<table>`` elements with a ``<caption>`` and an ``id``; figures are ``<figure>``
    elements with an ``id`` and an embedded ``data:image/png;base64`` image, so the page opens
    offline and can be parsed by tests.
    """

    def __init__(self, title: str):
        self.title = title
        self._body: list[str] = []
        #: Every table added, in order, its numbers unformatted (for the CSV files).
        self.tables: list[Table] = []

    def heading(self, text: str, level: int = 2, id: str | None = None) -> None:
        ident = f' id="{html.escape(id)}"' if id else ""
        self._body.append(f"<h{level}{ident}>{html.escape(text)}</h{level}>")

    def paragraph(self, text: str, cls: str | None = None) -> None:
        c = f' class="{cls}"' if cls else ""
        self._body.append(f"<p{c}>{html.escape(text)}</p>")

    def table(self, id: str, caption: str, columns: Sequence[str], rows: Iterable[Sequence], note: str = "") -> None:
        """A ``<table id=…>`` with its caption; ``note`` (HTML-escaped) is appended to the caption
        in smaller type. Values are formatted by kind (integers with thousands separators, floats
        to 3 decimals); :attr:`tables` keeps them as given."""
        rows = [list(r) for r in rows]
        self.tables.append(Table(id, caption, list(columns), rows))
        extra = f' <span class="note">{html.escape(note)}</span>' if note else ""
        head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
        body = "".join("<tr>" + "".join(f"<td>{fmt(v)}</td>" for v in r) + "</tr>" for r in rows)
        self._body.append(
            f'<table id="{html.escape(id)}"><caption>{html.escape(caption)}{extra}</caption>'
            f"<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
        )

    def raw(self, markup: str) -> None:
        """Append ``markup`` as it is (HTML built by the caller, escaped there)."""
        self._body.append(markup)

    def figure(self, id: str, png, caption: str) -> None:
        """Embed a PNG given as a path or as bytes."""
        data = Path(png).read_bytes() if not isinstance(png, (bytes, bytearray)) else bytes(png)
        if data[:8] != b"\x89PNG\r\n\x1a\n":
            raise InputError("png", f"figure {id!r}: not a PNG image")
        b64 = base64.b64encode(data).decode("ascii")
        self._body.append(
            f'<figure id="{html.escape(id)}"><img alt="{html.escape(caption)}" '
            f'src="data:image/png;base64,{b64}"><figcaption>{html.escape(caption)}</figcaption></figure>'
        )

    def html(self) -> str:
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        return (
            '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
            f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head><body>"
            f'<h1>{html.escape(self.title)}</h1><p class="note">Generated by troughscan on {stamp}.</p>'
            + "\n".join(self._body)
            + "</body></html>"
        )

    def write(self, path) -> Path:
        path = Path(path)
        write_text_atomic(path, self.html())
        return path


def add_registration_section(
    rep: HtmlReport, doc: dict, fig_dir: Path | None, prefix: str = "", *, compare_paper: bool = False
) -> None:
    """Table 3 and the residual histograms (Fig. 5a) of a ``registration.json`` document; with
    ``compare_paper`` the paper's mean and σ beside ours. Scans are numbered from 1 and named by
    their file (``file#k``: the k-th scan, 0-based, of a multi-scan file)."""
    from . import paper

    rep.heading("Registration (paper §3.2.1, Table 3, Fig. 5)", id=f"{prefix}registration")
    ref = doc.get("reference_scan")
    rows = []
    for k, s in enumerate(doc.get("scans", []), start=1):
        row = [k, s.get("file") or "", s.get("residual_mean_mm"), s.get("residual_sigma_mm")]
        row += [s.get("overlap_points"), s.get("converged")]
        if compare_paper:
            row += list(paper.TABLE_3.get(k, (None, None)))
        rows.append(row)
    columns = ["scan", "file", "mean (mm)", "σ (mm)", "overlap points", "converged"]
    if compare_paper:
        columns += ["paper mean (mm)", "paper σ (mm)"]
    ref_text = "—" if ref is None else f"{int(ref) + 1} (0-based index {int(ref)})"
    rep.table(
        f"{prefix}table3",
        f"Table 3 — residual alignment error of each scan against all others in their "
        f"overlaps; scans numbered from 1 as in the paper; reference scan {ref_text}",
        columns,
        rows,
    )
    _embed_pngs(rep, fig_dir, prefix + "fig5", "Residual histograms (Fig. 5a)")


#: The quantities of Table 5/7 (``inspection.json`` key, label).
INSPECTION_QUANTITIES = (
    ("points_analyzed", "analysed 3D points"),
    ("mean_mm", "mean deviation (mm)"),
    ("sigma_mm", "σ (mm)"),
    ("rms_mm", "RMS deviation (mm)"),
    ("max_mm", "max error (mm)"),
    ("min_mm", "min error (mm)"),
    ("iterations", "iterations"),
)


def add_inspection_section(
    rep: HtmlReport,
    doc: dict,
    fig_dir: Path | None,
    name: str = "Table 5",
    prefix: str = "",
    *,
    paper_table: dict | None = None,
) -> None:
    """Table 5/7 (``name``) of an ``inspection.json`` document and the deviation maps (Figs.
    10/11, 16/17); ``paper_table`` (one of :data:`troughscan.report.paper.INSPECTION_TABLES`)
    adds the paper's column.

    The ``troughscan`` column holds every analysed point (within the best-fit's gate, the flat
    keys of ``inspection.json``); when the document also has the points within the reporting
    range (``statistics.within_reporting_range``: the paper's inspection software reported within
    ±20 mm), they get a column of their own, each column headed by its range and count.
    """
    rep.heading(f"Inspection: best-fit to the reference ({name})", id=f"{prefix}inspection")
    stats = doc.get("statistics") if isinstance(doc.get("statistics"), dict) else {}
    ranged = stats.get("within_reporting_range") if isinstance(stats.get("within_reporting_range"), dict) else None
    columns = ["quantity", "troughscan"]
    if ranged is not None:
        columns += [f"within ±{stats.get('reporting_range_mm', float('nan')):g} mm"]
    columns += ["paper"] if paper_table is not None else []
    rows = []
    for k, label in INSPECTION_QUANTITIES:
        row = [label, doc.get(k)]
        if ranged is not None:
            row.append(ranged.get(k, doc.get(k) if k == "iterations" else None))
        rows.append(row + ([paper_table.get(k)] if paper_table is not None else []))
    caption = f"{name} — best-fit of the cloud to the reference model"
    note = ""
    if ranged is not None:
        note = (
            f"troughscan: every analysed point (within the ±{stats.get('gate_mm', float('nan')):g} mm gate); "
            f"within ±{stats.get('reporting_range_mm', float('nan')):g} mm: those the paper's inspection software "
            "reported (its max/min read ±20.00 mm)."
        )
    rep.table(f"{prefix}{name.lower().replace(' ', '')}", caption, columns, rows, note=note)
    _embed_pngs(rep, fig_dir, prefix + "deviation", "Deviation maps")


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def add_focus_section(
    rep: HtmlReport, doc: dict, fig_dir: Path | None, prefix: str = "", *, compare_paper: bool = False
) -> None:
    """Table 6 of a ``focus.json`` document, strip fits (Fig. 14) and Δx along z (Fig. 15); with
    ``compare_paper`` the paper's focus x and Δx beside ours.

    Δx comes with its statistical 1σ (the strip fit's) and, when the document has the alignment
    budget (``delta_x_sigma_alignment_mm``, ``delta_x_sigma_total_mm``), its alignment part and
    total.
    """
    from . import paper

    rep.heading("Focus: strip parabola fits (paper §4.1.2, Table 6, Figs. 14–15)", id=f"{prefix}focus")
    strips = doc.get("strips", [])
    budget = any(_finite(s.get("delta_x_sigma_total_mm")) for s in strips)
    rows = []
    for s in strips:
        row = [s.get(k) for k in ("z_m", "points_used", "focus_x_mm", "focus_y_mm", "focal_length_mm")]
        row += [s.get(k) for k in ("focal_length_sigma_mm", "focus_to_trough_mm", "delta_x_mm", "delta_x_sigma_mm")]
        if budget:
            row += [s.get("delta_x_sigma_alignment_mm"), s.get("delta_x_sigma_total_mm")]
        if compare_paper:
            p = paper.TABLE_6.get(round(float(s.get("z_m", float("nan"))), 1), (None,) * 4)
            row += [p[0], p[3]]
        rows.append(row + [s.get("error") or ""])
    columns = ["z (m)", "points", "focus x (mm)", "focus y (mm)", "f (mm)", "σ f (mm)", "focus to trough (mm)"]
    columns += ["Δx (mm)", "σ Δx statistical (mm)"]
    columns += ["σ Δx alignment (mm)", "σ Δx total (mm)"] if budget else []
    columns += (["paper x (mm)", "paper Δx (mm)"] if compare_paper else []) + ["error"]
    rep.table(f"{prefix}table6", "Table 6 — parabola fits of the strips", columns, rows)
    _embed_pngs(rep, fig_dir, prefix + "fig14_15", "Strip fits and focus displacement")


def add_surface_section(rep: HtmlReport, doc: dict, fig_dir: Path | None, prefix: str = "") -> None:
    """The surface model of a ``surface.json`` document (``troughscan surface``, issue 13): the RMS
    slope deviations SDx (transverse) and SDy (axial) over the module with their σ, the fraction above
    the slope tolerance, the kernel's fitted terms, the per-bay table, the focal length of each strip
    from the surface itself; and the figures (deviation map, its σ, SDx and SDy maps in mrad, per-bay
    bars)."""
    rep.heading("Surface: the measured shape without a parabola (Gaussian-process model)", id=f"{prefix}surface")
    stats = doc.get("statistics") or {}
    module = stats.get("module") or {}
    model = doc.get("model") or {}
    tol = stats.get("tolerance_mrad")
    rows = []
    for name, label in (("sdx", "SDx, transverse"), ("sdy", "SDy, axial")):
        rows.append(
            [
                label,
                module.get(f"{name}_rms_mrad"),
                module.get(f"{name}_rms_sigma_mrad"),
                module.get(f"{name}_rms_of_mean_mrad"),
                _percent(module.get(f"{name}_fraction_above_tolerance")),
                _percent(module.get(f"{name}_fraction_above_tolerance_sigma")),
            ]
        )
    tol_text = "—" if tol is None else f"{tol:g}"
    rep.table(
        f"{prefix}surface",
        "Slope deviation over the module (RMS, mrad): the posterior mean over samples with its σ, the RMS of "
        "the mean field, and the share of the aperture above the tolerance",
        ["slope deviation", "RMS (mrad)", "σ (mrad)", "RMS of the mean field (mrad)"]
        + [f"above {tol_text} mrad (%)", "σ (%)"],
        rows,
        note=doc.get("coverage_note", ""),
    )
    fit = model.get("fit") or {}
    krows = [
        [t.get("name") or f"term {k + 1}", 1e3 * t["sigma_m"], t.get("lengthscale_y_m"), t.get("lengthscale_z_m")]
        for k, t in enumerate((model.get("kernel") or {}).get("terms", []))
        if isinstance(t.get("sigma_m"), (int, float))
    ]
    if krows:
        noise = model.get("noise_sigma_m")
        rep.table(
            f"{prefix}surface-kernel",
            "The Gaussian process: Matérn-5/2 terms fitted by marginal likelihood",
            ["term", "σ (mm)", "lengthscale y (m)", "lengthscale z (m)"],
            krows,
            note=f"point noise σ {1e3 * noise:.2f} mm; {fit.get('cells_used', '?')} cells used of "
            f"{fit.get('cells', '?')}; {fit.get('points_kept', '?')} points kept."
            if isinstance(noise, (int, float))
            else "",
        )
    bays = stats.get("bays") or []
    if bays:
        rep.table(
            f"{prefix}surface-bays",
            "Slope deviation per bay between ribs (RMS with σ, mrad)",
            [
                "bay",
                "z from (m)",
                "z to (m)",
                "SDx (mrad)",
                "σ SDx",
                "SDy (mrad)",
                "σ SDy",
                f"SDx above {tol_text} (%)",
            ],
            [
                [
                    b.get("bay"),
                    b.get("z_from_m"),
                    b.get("z_to_m"),
                    b.get("sdx_rms_mrad"),
                    b.get("sdx_rms_sigma_mrad"),
                    b.get("sdy_rms_mrad"),
                    b.get("sdy_rms_sigma_mrad"),
                    _percent(b.get("sdx_fraction_above_tolerance")),
                ]
                for b in bays
            ],
        )
    strips = (doc.get("focal_length") or {}).get("strips") or []
    if strips:
        rep.table(
            f"{prefix}surface-focal-length",
            "Focal length per strip from the surface itself (no parabola assumed: best concurrence of the "
            "reflected axis-parallel rays)",
            ["z (m)", "f (mm)", "σ f (mm)", "focus y (mm)", "σ focus y (mm)", "RMS miss (mm)"],
            [
                [
                    r.get("z_m"),
                    r.get("focal_length_mm"),
                    r.get("focal_length_sigma_mm"),
                    r.get("focus_y_mm"),
                    r.get("focus_y_sigma_mm"),
                    r.get("rms_miss_mm"),
                ]
                for r in strips
            ],
        )
    _embed_pngs(rep, fig_dir, prefix + "surface", "Surface")


def add_compare_section(rep: HtmlReport, doc: dict, fig_dir: Path | None, prefix: str = "", truth=None) -> None:
    """The comparison of two campaigns of a ``compare.json`` document (``troughscan compare``, issue
    16): the change along the design normals with its LoD95 and the significant share, the twist
    rate with its σ and GJ; with ``truth`` (the demo's planted twist) the recovered rate against the
    planted one and the stiffness ratio built/model; and the figures (change map, significant
    change, twist θ(z))."""
    rep.heading(
        "Comparison: what changed between the two campaigns (M3C2 along the design normals)", id=f"{prefix}compare"
    )
    change, lod, tw = doc.get("change") or {}, doc.get("lod95") or {}, doc.get("twist") or {}
    params = doc.get("parameters") or {}
    rows = [
        ["core points with a change", doc.get("core_points_with_change")],
        ["change, median (mm)", change.get("median_mm")],
        ["change, IQR (mm)", change.get("iqr_mm")],
        ["change, min / max (mm)", f"{fmt(change.get('min_mm'))} / {fmt(change.get('max_mm'))}"],
        ["LoD95, median (mm)", lod.get("median_mm")],
        ["significant core points (%)", _percent(doc.get("significant_fraction"))],
        ["twist rate (mrad/m)", tw.get("rate_mrad_per_m")],
        ["twist rate σ (mrad/m)", tw.get("rate_sigma_mrad_per_m")],
        ["strips fitted", tw.get("strips")],
    ]
    if _finite(tw.get("gj_N_m2_per_rad")):
        rows += [
            ["torque (N·m)", tw.get("torque_N_m")],
            ["GJ measured (N·m²/rad)", tw.get("gj_N_m2_per_rad")],
            ["GJ σ (N·m²/rad)", tw.get("gj_sigma_N_m2_per_rad")],
        ]
        if tw.get("model_gj_N_m2_per_rad") is not None:
            rows += [
                ["GJ of the FE model (N·m²/rad)", tw.get("model_gj_N_m2_per_rad")],
                ["measured − model (%)", tw.get("gj_difference_percent")],
            ]
    rep.table(
        f"{prefix}compare",
        "Change B − A along the design normal at the core points, its level of detection and the twist",
        ["quantity", "value"],
        rows,
        note=f"cylinders of radius {fmt(1e3 * params.get('radius_m', float('nan')))} mm and half depth "
        f"{fmt(1e3 * params.get('depth_m', float('nan')))} mm about the design normals, "
        f"core points {fmt(1e3 * params.get('spacing_m', float('nan')))} mm apart; location: "
        f"{params.get('statistic', '?')}. {params.get('lod', '')}",
    )
    if truth:
        rep.table(
            f"{prefix}compare-truth",
            "Known truth: the twist recovered from the change field against the one planted",
            ["quantity", "planted", "recovered", "σ"],
            [
                [
                    "twist rate (mrad/m)",
                    truth.get("planted_rate_mrad_per_m"),
                    truth.get("recovered_rate_mrad_per_m"),
                    truth.get("recovered_rate_sigma_mrad_per_m"),
                ],
                [
                    "stiffness built / FE model",
                    truth.get("stiffness_ratio_planted"),
                    truth.get("stiffness_ratio_recovered"),
                    truth.get("stiffness_ratio_sigma"),
                ],
            ],
            note=f"recovered − planted = {fmt(truth.get('recovered_minus_planted_sigma'))} σ; the FE model's "
            f"rate {fmt(truth.get('model_rate_mrad_per_m'))} mrad/m. {truth.get('note', '')}",
        )
    _embed_pngs(rep, fig_dir, prefix + "compare", "Comparison")


def _percent(v):
    """A fraction as a percentage (None and NaN stay what they are)."""
    return 100.0 * v if _finite(v) else v


def add_optics_section(rep: HtmlReport, doc: dict, fig_dir: Path | None, prefix: str = "") -> None:
    """The optics of an ``optics.json`` document (``troughscan optics``, issue 14): the intercept factor
    γ of the measured surface with its Monte-Carlo standard error and its measurement σ over the
    surface's posterior samples, the design surface's γ with the same rays and the loss Δγ, the
    acceptance half-angles, γ per strip along z; and the figures (flux on the receiver, FDx map,
    γ per strip, acceptance curve)."""
    rep.heading("Optics: intercept factor of the measured surface (ray trace)", id=f"{prefix}optics")
    sun = doc.get("sun") or {}
    receiver = doc.get("receiver") or {}
    acceptance = doc.get("acceptance") or {}
    rows = [
        ["γ measured surface (%)", _percent(doc.get("intercept_factor"))],
        ["Monte-Carlo standard error (%)", _percent(doc.get("intercept_factor_se"))],
        ["measurement σ over posterior samples (%)", _percent(doc.get("intercept_factor_sigma"))],
        ["posterior samples traced", len(doc.get("intercept_factor_samples") or [])],
        ["γ design surface, same rays (%)", _percent(doc.get("intercept_factor_design"))],
        ["loss Δγ = γ design − γ measured (%)", _percent(doc.get("intercept_factor_loss"))],
        ["focus deviation FDx RMS (mm)", doc.get("fdx_rms_mm")],
        ["focus deviation |FDx| max (mm)", doc.get("fdx_max_abs_mm")],
    ]
    for level, a in sorted(acceptance.items()):
        rows.append([f"acceptance half-angle at {level} of peak (mrad)", (a or {}).get("half_width_mrad")])
    rows += [["rays on the mirror", doc.get("rays")], ["rays per second", doc.get("rays_per_second")]]
    sun_text = ", ".join(f"{k} {v:g}" if isinstance(v, (int, float)) else f"{v}" for k, v in sun.items())
    note = (
        f"Sun: {sun_text or '?'}; receiver tube {receiver.get('diameter_mm', float('nan')):g} mm on its axis; residual "
        f"slope error {doc.get('slope_error_mrad', 0.0):g} mrad per axis; tracking error "
        f"{doc.get('tracking_error_mrad', 0.0):g} mrad; incidence {doc.get('incidence_deg', 0.0):g}°."
    )
    rep.table(
        f"{prefix}optics",
        "Intercept factor γ (fraction of reflected sun rays on the receiver)",
        ["quantity", "value"],
        rows,
        note=note,
    )
    strips = doc.get("strips") or []
    if strips:
        rep.table(
            f"{prefix}optics-strips",
            "γ per strip along the collector",
            ["z (m)", "rays", "γ (%)"],
            [[s.get("z_m"), s.get("rays"), _percent(s.get("intercept_factor"))] for s in strips],
        )
    _embed_pngs(rep, fig_dir, prefix + "optics", "Optics")


def _embed_pngs(rep: HtmlReport, fig_dir: Path | None, id_prefix: str, caption: str) -> None:
    if fig_dir is None or not Path(fig_dir).is_dir():
        return
    for png in sorted(Path(fig_dir).glob("*.png")):
        rep.figure(f"{id_prefix}-{png.stem}", png, f"{caption}: {png.stem}")


def report_from_outputs(
    out_path,
    *,
    registration_dir=None,
    inspection_dir=None,
    focus_dir=None,
    title: str = "troughscan report",
    compare_paper: bool = False,
    tolerances=None,
) -> Path:
    """The user's report from the output folders of ``register``, ``inspect`` and ``focus``;
    returns the HTML path. See :func:`troughscan.report.user_report.write_user_report` (this is it,
    returning only the page's path)."""
    from .user_report import write_user_report

    return write_user_report(
        out_path,
        registration_dir=registration_dir,
        inspection_dir=inspection_dir,
        focus_dir=focus_dir,
        title=title,
        compare_paper=compare_paper,
        tolerances=tolerances,
    ).html
