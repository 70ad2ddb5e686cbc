"""The files of a plan: ``plan.json``, the figure ``plan.png`` and the campaign ``campaign.json``.

``plan.json``: the goals, the scanner, the time model and, for the plan and for the paper's 12
stations predicted the same way, the stations (pose, height, mount, time), coverage, merged-σ
statistics (mm), each goal strip's predicted Δx σ and specular bias (mm) against the goals, the
area per number of views, and per pair of stations the overlap and the scaled pose-Hessian
eigenvalues. ``plan.png``: per station set a top view (room, obstacles, the
collector, candidates, stations and the span of rear face each sees within the incidence goal)
and the coverage map of the unrolled rear face (views per element). ``campaign.json``: the planned
stations (``troughscan simulate --stations``) and the scans a crew's scanner writes at them
(``scan_NN.ply`` beside it, approximate pose = planned pose) for ``troughscan run``.

Frame: collector/world (x optical axis, y up, z along); metres in files, mm in statistics' keys.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..io._atomic import write_text_atomic
from ..io.figures import new_figure, save_png, set_title
from .plan import StationPlan

FRAME = "collector: x optical axis (vertex to focus), y up, z along; metres"


def plan_document(plan: StationPlan, paper: StationPlan | None = None) -> dict:
    """The content of ``plan.json``."""
    doc = {
        "goals": plan.goals.to_dict(),
        "scanner": plan.scanner.to_dict(),
        "time_model": plan.time_model.to_dict(),
        "collector": plan.collector.to_dict(),
        "plan": plan.to_dict(),
        "frame": FRAME,
    }
    if paper is not None:
        doc["paper"] = paper.to_dict()
        doc["comparison"] = {
            name: {
                "stations": len(p),
                "minutes": p.seconds / 60.0,
                "coverage": p.assessment.coverage,
                "sigma_coverage": p.assessment.sigma_coverage,
                "registration_components": p.assessment.components,
                "goals_met": p.assessment.met(p.goals),
                "merged_sigma_p95_mm": p.sigma_statistics()["merged_sigma_mm"]["p95"],
                "strip_sigma_max_mm": p.assessment.strip_sigma_max * 1e3,
                "strip_sigma_rms_mm": float(np.sqrt(np.nanmean(p.strip_sigma**2)) * 1e3),
                "strip_bias_max_mm": p.assessment.strip_bias_max * 1e3,
                "strip_bias_max_of_sigma": p.assessment.strip_bias_ratio_max,
                "weakest_link_ratio": min((q["constraint_ratio"] for q in p.pairs if q["link"]), default=None),
            }
            for name, p in (("plan", plan), ("paper", paper))
        }
    return doc


def campaign_document(plan: StationPlan) -> dict:
    """The content of ``campaign.json``."""
    return {
        "stations": [
            {"name": s.name, "T_world_scan": s.T_world_scan.tolist(), "height_m": s.height, "mount": s.mount}
            for s in plan.stations
        ],
        "scans": [{"file": f"{s.name}.ply", "T_world_scan_approx": s.T_world_scan.tolist()} for s in plan.stations],
        "collector": plan.collector.to_dict(),
        "scanner": plan.scanner.to_dict(),
        "frame": FRAME,
        "note": "stations: `troughscan simulate --stations` simulates them; scans: the files a scanner writes "
        "at each station, beside this file, for `troughscan run` (approximate pose = the planned pose)",
    }


def write_plan(plan: StationPlan, out_dir, paper: StationPlan | None = None) -> dict:
    """Write ``plan.json``, ``plan.png`` and ``campaign.json`` into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"plan": out / "plan.json", "figure": out / "plan.png", "campaign": out / "campaign.json"}
    write_text_atomic(paths["plan"], json.dumps(plan_document(plan, paper), indent=1))
    write_text_atomic(paths["campaign"], json.dumps(campaign_document(plan), indent=1))
    plan_figure(plan, paths["figure"], paper)
    return paths


def plan_figure(plan: StationPlan, path, paper: StationPlan | None = None) -> Path:
    """Top view and coverage map of ``plan`` (and of ``paper`` beside it) as a PNG."""
    sets = [("plan", plan)] + ([("paper's stations", paper)] if paper is not None else [])
    fig = new_figure(6.5 * len(sets), 10.0)
    for col, (name, p) in enumerate(sets):
        _top_view(fig.add_subplot(2, len(sets), col + 1), p, name)
        _coverage_map(fig.add_subplot(2, len(sets), len(sets) + col + 1), p, name)
    fig.tight_layout()
    return save_png(fig, path)


def _top_view(ax, plan: StationPlan, name: str) -> None:
    c = plan.collector
    (x0, x1), (z0, z1) = c.room_x, c.room_z
    ax.plot([x0, x1, x1, x0, x0], [z0, z0, z1, z1, z0], color="0.3", lw=1)
    for fx0, fx1, fz0, fz1, _ in c.room_features:
        ax.fill([fx0, fx1, fx1, fx0], [fz0, fz0, fz1, fz1], color="0.6")
    half = 0.5 * c.length
    x_rim = float(c.surface_x(0.5 * c.aperture))
    ys = np.linspace(-0.5 * c.aperture, 0.5 * c.aperture, 41)
    ax.fill_between([0.0, x_rim], -half, half, color="#c8d8f0", label="collector")
    for z in c.rib_z:
        ax.plot([float(c.surface_x(ys).min()) - c.rib_depth, x_rim], [z, z], color="#4060a0", lw=0.8)
    rear = plan.elements.rear
    zc, xc = plan.elements.centre[rear, 2], plan.elements.centre[rear, 0]
    for k, s in enumerate(plan.stations):
        o = s.origin
        seen = plan.station_good[k]
        if seen.any():
            z_lo, z_hi = zc[seen].min(), zc[seen].max()
            x_mid = float(np.median(xc[seen]))
            ax.fill([o[0], x_mid, x_mid], [o[2], z_lo, z_hi], color=f"C{k % 10}", alpha=0.12, lw=0)
        marker = "^" if s.mount == "tripod" else "s"
        ax.plot(o[0], o[2], marker, color=f"C{k % 10}", ms=8, mec="k")
        ax.annotate(s.name.replace("scan_", ""), (o[0], o[2]), textcoords="offset points", xytext=(5, 3), fontsize=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    a = plan.assessment
    set_title(
        ax,
        f"{name}: {len(plan)} stations, {plan.seconds / 60:.0f} min\n"
        f"(▲ tripod, ■ scaffold; wedges: rear face within {plan.goals.max_incidence_deg:g}°)",
        fontsize=9,
    )
    ax.text(x0 + 0.2, z1 - 0.3, f"coverage {a.coverage:.1%}", va="top", fontsize=8)


def _coverage_map(ax, plan: StationPlan, name: str) -> None:
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import BoundaryNorm, ListedColormap

    rear = plan.elements.rear
    views = np.minimum(plan.views[rear], 4)
    cmap = ListedColormap(["#d73027", "#fdae61", "#a6d96a", "#66bd63", "#1a9850"])
    norm = BoundaryNorm(np.arange(-0.5, 5.5), cmap.N)
    polys = plan.elements.corners[rear][:, :, [2, 1]]  # the rear face unrolled onto (z, y)
    sc = PolyCollection(polys, array=views, cmap=cmap, norm=norm, linewidths=0, antialiaseds=False)
    ax.add_collection(sc)
    ax.autoscale_view()
    cb = ax.figure.colorbar(sc, ax=ax, ticks=range(5), orientation="horizontal", pad=0.15)
    cb.ax.set_xticklabels(["0", "1", "2", "3", "4+"])
    cb.set_label(f"stations seeing the element within {plan.goals.max_incidence_deg:g}°")
    ax.set_xlabel("z (m)")
    ax.set_ylabel("y (m)")
    a = plan.assessment
    set_title(
        ax,
        f"{name}: rear face seen by ≥ {plan.goals.views}: {a.coverage:.1%} (goal {plan.goals.coverage:.0%}); "
        f"σ ≤ {plan.goals.max_sigma * 1e3:g} mm: {a.sigma_coverage:.1%}",
        fontsize=9,
    )
    ax.set_aspect("equal")
