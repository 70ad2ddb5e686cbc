"""The compare stage's files: ``compare.json``, ``changes.ply`` (the core points with the change,
its LoD95 and significance as scalar fields, for CloudCompare), the maps of change and of
significant change, and the twist θ(z) plot (figures by :mod:`troughscan.io.figures`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..io._atomic import write_text_atomic
from ..io.figure_jobs import FigureJob, write_figures
from ..io.figures import new_figure, set_title, titled
from ..io.ply import write_points_ply
from ..surface.outputs import _draw_map, _finite

__all__ = ["FILES", "change_map_jobs", "save_change_maps", "save_twist_figure", "twist_figure_job", "write_outputs"]

#: The files :func:`write_outputs` writes (key → name).
FILES = {
    "json": "compare.json",
    "ply": "changes.ply",
    "change_map": "compare_change.png",
    "significant_map": "compare_significant.png",
    "twist": "compare_twist.png",
}


def save_change_maps(result, out_dir, *, name: str = "") -> dict[str, Path]:
    """The change map and the significant-change map (mm, ±the 99th percentile of |change|)."""
    paths = write_figures(out_dir, change_map_jobs(result, name=name))
    return dict(zip(("change_map", "significant_map"), paths, strict=True))


def change_map_jobs(result, *, name: str = "") -> list[FigureJob]:
    """The figures of :func:`save_change_maps` as jobs (:mod:`troughscan.io.figure_jobs`), each
    holding its grid of change (mm)."""
    g = result.grid
    change = 1e3 * result.as_map(result.change)
    finite = change[np.isfinite(change)]
    lim = float(np.percentile(np.abs(finite), 99)) if finite.size else 1.0
    lim = max(lim, 0.1)
    jobs = []
    for key, field, title in (
        ("change_map", change, "change B − A along the design normal"),
        (
            "significant_map",
            np.where(result.as_map(result.significant), change, np.nan),
            f"significant change (|change| > LoD95; {100 * np.mean(result.significant[result.valid]):.1f} % "
            "of the core points)"
            if result.valid.any()
            else "significant change",
        ),
    ):
        args = (g.y, g.z, field, "change (mm)", "RdBu_r", -lim, lim, (), titled(name, title), 9)
        jobs.append(FigureJob((FILES[key],), _draw_map, args))
    return jobs


def save_twist_figure(result, path, *, name: str = "", planted=None) -> Path:
    """θ(z) of the strips with 1σ bars and the fitted line (mrad); ``planted``: ``(z, θ)`` (m, rad)
    drawn beside it, shifted by a constant to the fit at z = 0 (a rigid best-fit absorbs a constant
    rotation, not a rate)."""
    path = Path(path)
    job = twist_figure_job(result, name=name, planted=planted, file=path.name)
    return write_figures(path.parent, [job])[0]


def twist_figure_job(result, *, name: str = "", planted=None, file: str = FILES["twist"]) -> FigureJob:
    """The figure of :func:`save_twist_figure` as a job (:mod:`troughscan.io.figure_jobs`)."""
    tw = result.twist
    twist = {k: getattr(tw, k) for k in ("z", "theta", "theta_sigma", "rate", "rate_sigma", "theta0")}
    if planted is not None:
        planted = tuple(np.asarray(v, dtype=float) for v in planted)
    return FigureJob((file,), _draw_twist, (twist, name, planted))


def _draw_twist(tw: dict, name: str, planted):
    """The twist figure of the strips' ``tw`` (z, θ, its σ, the fitted rate with its σ and θ0; m, rad)."""
    fig = new_figure(8.0, 3.6)
    ax = fig.add_subplot(1, 1, 1)
    z, theta = tw["z"], tw["theta"]
    rate, theta0 = tw["rate"], tw["theta0"]
    ax.errorbar(z, 1e3 * theta, yerr=1e3 * tw["theta_sigma"], fmt="o", ms=3, lw=0.8, label="strip θ ± 1σ")
    if np.isfinite(rate) and z.size:
        zz = np.array([z.min(), z.max()])
        ax.plot(
            zz, 1e3 * (theta0 + rate * zz), "-", label=f"fit: {1e3 * rate:.4f} ± {1e3 * tw['rate_sigma']:.4f} mrad/m"
        )
    if planted is not None:
        pz, pt = planted
        shift = theta0 - np.interp(0.0, pz, pt) if np.isfinite(theta0) else 0.0
        ax.plot(pz, 1e3 * (pt + shift), "k--", lw=1.0, label="planted (shifted to the fit at z = 0)")
    ax.set_xlabel("z along the collector (m)")
    ax.set_ylabel("rotation θ about z (mrad)")
    set_title(ax, titled(name, "twist of the strips, B − A"), fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def write_outputs(
    folder, result, *, figures: bool = True, name: str = "", planted_twist=None, writer=None
) -> dict[str, Path]:
    """Write the stage's files into ``folder`` (created); returns ``{key: path}`` (:data:`FILES`).
    ``writer``: a :class:`~troughscan.io.figure_pool.FigureWriter` that renders and writes the
    figures (its pool's workers, at its ``finish``); default here, now."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    if figures and writer is not None:  # rendered while the files below are written
        jobs = [*change_map_jobs(result, name=name), twist_figure_job(result, name=name, planted=planted_twist)]
        keys = ("change_map", "significant_map", "twist")
        figure_paths = dict(zip(keys, writer.add(out, jobs), strict=True))
    paths = {"json": out / FILES["json"], "ply": out / FILES["ply"]}
    write_text_atomic(paths["json"], json.dumps(_finite(result.to_dict()), indent=1, allow_nan=False) + "\n")
    core, _ = result.grid.points_and_normals()
    write_points_ply(
        paths["ply"],
        core,
        {
            "change": result.change,
            "change_mm": 1e3 * result.change,
            "lod95": result.lod95,
            "lod95_mm": 1e3 * result.lod95,
            "significant": result.significant.astype(np.uint8),
            "count_a": result.a.count.astype(np.int32),
            "count_b": result.b.count.astype(np.int32),
        },
        comments=["troughscan compare: core points on the design surface, collector frame (m); change = B - A"],
    )
    if figures and writer is not None:
        paths.update(figure_paths)
    elif figures:
        paths.update(save_change_maps(result, out, name=name))
        paths["twist"] = save_twist_figure(result, out / FILES["twist"], name=name, planted=planted_twist)
    return paths
