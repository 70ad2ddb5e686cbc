"""``field.html``: the field on one self-contained page (:class:`~troughscan.report.html.HtmlReport`).

- the map: collector positions in the plant frame (x east, y north, m), coloured by the optical
  loss Δγ, the RMS slope deviation SDx (mrad) and the mean Δx over the strips (mm), failed
  collectors as crosses;
- the ranking: a table sorted by optical loss, each id linking to the collector's own
  ``report.html``;
- the distributions of those quantities (and of the RMS deviation) across the field;
- the failures, each with its one-line error.
"""

from __future__ import annotations

import html
import os
from pathlib import Path

from ..io.figures import figure_png, new_figure, set_title
from ..report.html import HtmlReport, fmt
from .results import FieldResult

__all__ = ["MAP_QUANTITIES", "write_field_report"]

#: The quantities the map and the distributions show: key, label (with unit), colour map.
MAP_QUANTITIES = (
    ("optical_loss", "optical loss Δγ = γ_design − γ", "magma_r"),
    ("sdx_rms_mrad", "RMS slope deviation SDx (mrad)", "viridis"),
    ("mean_delta_x_mm", "mean Δx over the strips (mm)", "coolwarm"),
)

_TABLE_COLUMNS = (
    ("rank", "rank"),
    ("id", "collector"),
    ("status", "status"),
    ("optical_loss", "Δγ"),
    ("intercept_factor", "γ"),
    ("intercept_factor_sigma", "σ(γ)"),
    ("sdx_rms_mrad", "SDx RMS (mrad)"),
    ("sdy_rms_mrad", "SDy RMS (mrad)"),
    ("mean_delta_x_mm", "mean Δx (mm)"),
    ("rms_deviation_mm", "RMS deviation (mm)"),
    ("uncertainty_mm", "uncertainty (mm)"),
    ("verdict", "verdict"),
)


def _map_png(result: FieldResult) -> bytes | None:
    """Three panels of the field map, or None when no collector has a position."""
    placed = [s for s in result.collectors if s.get("position_m")]
    if not placed:
        return None
    fig = new_figure(5.0 * len(MAP_QUANTITIES), 4.4)
    for k, (key, label, cmap) in enumerate(MAP_QUANTITIES):
        ax = fig.add_subplot(1, len(MAP_QUANTITIES), k + 1)
        good = [s for s in placed if s.get(key) is not None]
        bad = [s for s in placed if s.get(key) is None]
        if good:
            values = [s[key] for s in good]
            # A diverging map is centred on zero (Δx: too short and too long focal lengths alike).
            top = max(abs(v) for v in values) or 1.0
            span = {"vmin": -top, "vmax": top} if cmap == "coolwarm" else {}
            sc = ax.scatter(
                [s["position_m"][0] for s in good],
                [s["position_m"][1] for s in good],
                c=values,
                cmap=cmap,
                **span,
                s=90,
                edgecolors="k",
                linewidths=0.5,
            )
            fig.colorbar(sc, ax=ax, shrink=0.85)
        if bad:
            ax.scatter([s["position_m"][0] for s in bad], [s["position_m"][1] for s in bad], marker="x", c="r", s=60)
        for s in placed:
            ax.annotate(s["id"], s["position_m"], fontsize=6, xytext=(3, 3), textcoords="offset points")
        set_title(ax, label, fontsize=9)
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.margins(0.15)
    fig.tight_layout()
    return figure_png(fig)


def _distributions_png(result: FieldResult) -> bytes | None:
    """Histograms across the field of the map's quantities and the RMS deviation."""
    quantities = [*MAP_QUANTITIES, ("rms_deviation_mm", "RMS deviation from the reference (mm)", None)]
    values = [[s[key] for s in result.measured if s.get(key) is not None] for key, _, _ in quantities]
    if not any(values):
        return None
    fig = new_figure(4.0 * len(quantities), 3.2)
    for k, ((_, label, _), v) in enumerate(zip(quantities, values)):
        ax = fig.add_subplot(1, len(quantities), k + 1)
        if v:
            ax.hist(v, bins=max(5, min(40, len(v))), color="#c60", edgecolor="k", linewidth=0.4)
        ax.set_xlabel(label, fontsize=8)
        ax.set_ylabel("collectors")
    fig.tight_layout()
    return figure_png(fig)


def _ranking_table(result: FieldResult, page: Path) -> str:
    """The ranking as HTML, each id a link to its collector's report (relative to the page)."""
    head = "".join(f"<th>{html.escape(t)}</th>" for _, t in _TABLE_COLUMNS)
    rows = []
    for s in result.collectors:
        cells = []
        for key, _ in _TABLE_COLUMNS:
            v = s.get(key)
            if key == "id" and s.get("report") and Path(s["report"]).is_file():
                href = os.path.relpath(s["report"], page.parent)
                cells.append(f'<td><a href="{html.escape(href)}">{html.escape(str(v))}</a></td>')
            elif key == "optical_loss" and v is not None:
                cells.append(f"<td>{v:.5f}</td>")
            elif key in ("intercept_factor", "intercept_factor_sigma") and v is not None:
                cells.append(f"<td>{v:.5f}</td>")
            else:
                cells.append(f"<td>{fmt(v)}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return (
        '<table id="ranking"><caption>Collectors ranked by optical loss (largest first) '
        '<span class="note">Δγ = γ_design − γ; σ(γ): measurement σ over posterior surfaces; '
        "each id links to its report</span></caption>"
        f"<thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )


def write_field_report(result: FieldResult, path) -> Path:
    """Write ``field.html`` for ``result`` at ``path`` (atomically); returns the path."""
    path = Path(path)
    rep = HtmlReport(f"troughscan field: {result.name}")
    c = result.counts()
    rep.paragraph(
        f"{c['total']} collectors: {c['ok']} measured, {c['not converged']} not converged, {c['failed']} failed "
        f"({c['skipped']} already done, not re-run); {result.workers} worker(s), {result.seconds:.0f} s."
    )
    rep.heading("The field", id="map")
    png = _map_png(result)
    if png is None:
        rep.paragraph("No collector has a position: no map.", cls="note")
    else:
        rep.figure(
            "field-map", png, "Collector positions (plant frame: x east, y north, m); crosses: no value (failed)."
        )
    rep.heading("Ranking", id="ranking-section")
    rep.raw(_ranking_table(result, path))
    rep.heading("Across the field", id="distributions")
    png = _distributions_png(result)
    if png is not None:
        rep.figure("field-distributions", png, "Distributions across the measured collectors.")
    rep.heading("Failures", id="failures")
    if result.failures:
        rep.table(
            "failures",
            "Collectors that failed",
            ["collector", "error"],
            [[s["id"], s["error"]] for s in result.failures],
        )
    else:
        rep.paragraph("None.")
    return rep.write(path)
